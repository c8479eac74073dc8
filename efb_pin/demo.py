"""``python -m efb_pin.demo --char 4``: the whole study for one character.

Collects the 'A' demonstrations and the target's upper-layer recording by bilateral
control, trains the lower layer, runs it with and without error feedback, prints IoU and
angular error side by side, and saves the pictures and metrics. Later runs reuse the cache.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import EfbPinError


DEMO_FILES = ("without_feedback.png", "with_feedback.png", "metrics.json")
"""What the demo writes into its output folder (written whole, see :func:`run_demo`)."""


def _fresh_dir(path: Path) -> Path:
    """``path`` if it does not exist or is empty, else the first ``path_2``, ``path_3``...

    Only for the default folder: an ``--out`` given by the user is never renamed."""
    if not path.exists() or (path.is_dir() and not any(path.iterdir())):
        return path
    i = 2
    while True:
        cand = path.with_name(f"{path.name}_{i}")
        if not cand.exists() and not cand.with_name(cand.name + ".partial").exists():
            return cand
        i += 1


def check_demo_arguments(a) -> Path:
    """Check every argument of the demo and its output folder before any work; return the
    folder (an ``--out`` given is used as it is: refused if it holds files, unless
    ``--overwrite``; the default one is a fresh ``efb_pin_demo/<char>_<model>_seed<seed>``)."""
    from ._checks import MAX_EPOCHS, MAX_TRIALS, check_int, check_number, check_seed
    from ._io import check_output_dir
    from .operator.characters import check_char
    from .study.tasks import TRIAL_SEED

    check_char(a.char)
    trials = check_int(a.trials, "--trials", 1, MAX_TRIALS)  # the bounds' costs: efb_pin._checks
    check_int(a.epochs, "--epochs", 1, MAX_EPOCHS)
    check_number(a.feedback_gain, "--feedback-gain")
    # the recordings use the seed, the trials seed + 1000 .. seed + 1000 + trials - 1
    check_seed(a.seed, "--seed", offset=TRIAL_SEED + trials - 1)
    from .collect import check_collection_seed
    from .study.store import UPPER_INDEX

    check_collection_seed(a.seed, UPPER_INDEX, "--seed")  # the demonstrations and recordings
    if getattr(a, "meshcat", False) and getattr(a, "html", None):
        from ._io import check_writable

        check_writable(a.html)  # the page is written after the whole study: check it now
    if a.out:
        return check_output_dir(Path(a.out), getattr(a, "overwrite", False), DEMO_FILES, "demo folder")
    out = _fresh_dir(Path("efb_pin_demo") / f"{a.char}_{a.model}_seed{a.seed}")
    return check_output_dir(out, False, DEMO_FILES, "demo folder")


def add_robot_argument(p: argparse.ArgumentParser, help: str | None = None) -> None:
    """``--robot NAME``: which rig's arm writes (the choices are the registered rigs);
    ``help`` replaces the default help text."""
    from .dynamics.model import DEFAULT_RIG, rig_names

    p.add_argument("--robot", default=None, choices=list(rig_names()),
                   help=help or f"the arm and its rig (default {DEFAULT_RIG})")


def add_demo_arguments(p: argparse.ArgumentParser) -> None:
    """The demo's options (``python -m efb_pin.demo`` and ``efb-pin demo``)."""
    from .run_settings import READINGS, RunSettings

    run = RunSettings()  # the defaults
    p.add_argument("--char", default="4", help="character to write autonomously (default 4)")
    p.add_argument("--model", default="mlp", choices=["mlp", "lstm"])
    p.add_argument("--feedback-mode", default=run.reading, choices=list(READINGS))
    p.add_argument("--feedback-gain", type=float, default=run.law.kp)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--trials", type=int, default=5)
    p.add_argument("--epochs", type=int, default=1000, help="training epochs (the paper: 1000)")
    p.add_argument("--meshcat", action="store_true", help="show the arm writing in meshcat")
    p.add_argument("--html", default=None, help="with --meshcat: also save a static HTML file")
    p.add_argument("--out", default=None,
                   help="output folder, written whole; refused if it holds files unless "
                   "--overwrite (default: a fresh efb_pin_demo/<char>_<model>_seed<seed>)")
    p.add_argument("--overwrite", action="store_true", help="replace the --out folder")
    add_robot_argument(p)


def run_demo(a) -> int:
    """The demo: the study for ``a.char`` (from the cache where it can), its pictures and
    metrics in a fresh folder, the table printed, and the run in meshcat if asked.

    Every argument and the output folder are checked first (:func:`check_demo_arguments`);
    the folder is built aside and renamed into place whole; ``metrics.json`` is strict JSON.
    """
    import json

    from ._io import json_text, staged_dir, write_text_atomic
    from .evaluation.drawing import ink_polylines, save_comparison_png
    from .evaluation.trials import diverged_text
    from .demo_study import result_json, run_study

    out = check_demo_arguments(a)
    a._hint = lambda a: f"nothing was written to {out}"
    res, upper = run_study(a.char, a.model, a.feedback_mode, a.feedback_gain, a.seed, a.trials,
                           a.epochs, robot=getattr(a, "robot", None))
    ref = ink_polylines(upper.pen_xy, upper.ink)
    # result_json may hold bare Infinity/NaN (a trial without ink): re-written strictly
    metrics = json_text(json.loads(result_json(res)))
    with staged_dir(out, getattr(a, "overwrite", False), DEMO_FILES, "demo folder") as tmp:
        for label, ev in (("without_feedback", res.without), ("with_feedback", res.with_feedback)):
            s = ev.summary["iou_2mm"]
            iou = "—" if s["mean"] is None else f"{s['mean']:.2f}"
            save_comparison_png(tmp / f"{label}.png", ref, ink_polylines(ev.last_run.pen_xy, ev.last_run.ink),
                                title=f"{a.char} {label.replace('_', ' ')}  IoU {iou}")
        write_text_atomic(tmp / "metrics.json", metrics)
    print(f"\nCharacter {a.char!r}, lower layer {a.model.upper()} trained on 'A', "
          f"{a.trials} trials, feedback reading {a.feedback_mode!r}:\n")
    print(res.table())
    print(f"\nw/o feedback: {diverged_text(res.without.summary)}; "
          f"w/ feedback: {diverged_text(res.with_feedback.summary)}")
    print(f"\nPictures and metrics in {out}/")
    if a.meshcat:
        from .dynamics import Whiteboard
        from .dynamics.model import rig_of_meta
        from .viz import show

        run = res.with_feedback.last_run
        scene = show(rig_of_meta(upper.meta).load(), run.theta, Whiteboard.from_dict(upper.meta["board"]),
                     ink_xy=run.pen_xy, ink=run.ink, upper_xy=upper.pen_xy[upper.ink] if upper.ink.any() else None,
                     html_path=a.html, open_server=True)
        print(f"meshcat: {scene.url}")
        if a.html:
            print(f"static HTML: {scene.html_path}")
        if sys.stdin.isatty():
            input("Press Enter to close the meshcat server. ")
        scene.close()
    return 0


def main(argv: list[str] | None = None, *, program: bool = False) -> int:
    """``python -m efb_pin.demo``; ``program``: this call is the whole process (signals stay
    harmless until it has exited, :func:`efb_pin._stop.stop_on_signals`)."""
    p = argparse.ArgumentParser(prog="python -m efb_pin.demo", description=__doc__)
    add_demo_arguments(p)
    args = p.parse_args(argv)
    from ._stop import stop_on_signals

    try:
        # the first Ctrl-C stops at a safe point, a second at once
        with stop_on_signals(until_exit=program):
            return run_demo(args)
    except KeyboardInterrupt:
        print("\ninterrupted; nothing was written to the demo folder", file=sys.stderr)
        return 130
    except EfbPinError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main(program=True))
