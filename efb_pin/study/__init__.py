"""Studies: the paper's whole study (and variations of it) as data, run as a graph of
content-addressed tasks, locally or on Ray, ending in tables, figures and a report.

The package is split by what each module is:

- the study as data and as work: :mod:`.spec` (:class:`StudySpec`, TOML or a preset:
  ``paper``, ``smoke``), :mod:`.tasks` (collect → train → evaluate tasks and their keys),
  :mod:`.runner` (expanding a spec into a :class:`~.runner.Plan`, dry runs, the local and
  Ray executors);
- where the work is kept: :mod:`.store`, the content-addressed store of demonstrations,
  recordings and trained lower layers (``$EFB_PIN_CACHE``);
- what is made of the results: :mod:`.stats` (paired effects with cluster-bootstrap
  intervals), :mod:`.report` (the tables, made from ``results/*.json`` alone, and the
  output folder), :mod:`.plots` (the matplotlib kit every figure is drawn with),
  :mod:`.figures` (the paper's figures), :mod:`.beyond` (the tables and figures of the
  studies beyond the paper: a gain sweep, the whole alphabet, pushes) and :mod:`.html`
  (the self-contained ``report.html``).

The beyond-studies keep their tables and figures together in :mod:`.beyond` rather than
beside the paper's in :mod:`.report` and :mod:`.figures`: each of them finds its own kind
of part in the evaluations, and its table and its figures come from one selection and one
set of paired effects (the alphabet's per-character rows feed both), so splitting them
would compute or select twice; what they share with the paper's report is below them
(:mod:`.stats`, :mod:`.plots`, :func:`~efb_pin.evaluation.metrics.markdown_table`).

Elsewhere: the novelty of a recording is a metric (:mod:`efb_pin.evaluation.novelty`); the
demo's one-character study is the demo's (:mod:`efb_pin.demo_study`); the README's upkeep
is the README tool's (``benchmarks/update_readme.py``).

Here: the store's entry points (light: no torch), and, loaded on first use (they import
torch), the spec, the runner and the report's entry points.
"""

from .store import (
    UPPER_INDEX,
    cache_dir,
    demonstrations,
    lower_layer,
    training_key,
    upper_recording,
)

# The spec and the runner import torch (through the learning package): loaded on first use,
# so that reading the store (``efb-pin run``) stays light.
_LAZY = {
    "PRESETS": "efb_pin.study.spec",
    "Part": "efb_pin.study.spec",
    "RunVariant": "efb_pin.study.spec",
    "StudySpec": "efb_pin.study.spec",
    "load_spec": "efb_pin.study.spec",
    "Plan": "efb_pin.study.runner",
    "dry_run": "efb_pin.study.runner",
    "expand": "efb_pin.study.runner",
    "run": "efb_pin.study.runner",
    "tables_from_results": "efb_pin.study.report",
    "write_study_outputs": "efb_pin.study.report",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'efb_pin.study' has no attribute {name!r}")


__all__ = [
    "PRESETS",
    "UPPER_INDEX",
    "Part",
    "Plan",
    "RunVariant",
    "StudySpec",
    "cache_dir",
    "demonstrations",
    "dry_run",
    "expand",
    "load_spec",
    "lower_layer",
    "run",
    "tables_from_results",
    "training_key",
    "upper_recording",
    "write_study_outputs",
]
