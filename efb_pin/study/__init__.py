"""Studies: the paper's whole study (and variations of it) as data, run as a graph of
content-addressed tasks, locally or on Ray, ending in tables, figures and a report.

- :mod:`.cache` — the content-addressed store of demonstrations, recordings and trained
  lower layers (``$EFB_PIN_CACHE``), and the one-character study the demo runs.
- :mod:`.spec` — :class:`StudySpec` (TOML or a preset: ``paper``, ``smoke``).
- :mod:`.tasks` — collect → train → evaluate tasks and their keys.
- :mod:`.runner` — expanding a spec, dry runs, the local and Ray executors.
- :mod:`.stats`, :mod:`.report` — paired effects with bootstrap intervals; tables, figures,
  ``report.html``.
"""

from .cache import (
    UPPER_INDEX,
    StudyResult,
    cache_dir,
    demonstrations,
    lower_layer,
    result_json,
    run_study,
    training_key,
    upper_recording,
)

__all__ = [
    "UPPER_INDEX",
    "StudyResult",
    "cache_dir",
    "demonstrations",
    "lower_layer",
    "result_json",
    "run_study",
    "training_key",
    "upper_recording",
]
