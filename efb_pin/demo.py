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


def _fresh_dir(path: Path) -> Path:
    """``path`` if it does not exist or is empty, else the first ``path_2``, ``path_3``..."""
    if not path.exists() or (path.is_dir() and not any(path.iterdir())):
        return path
    i = 2
    while True:
        cand = path.with_name(f"{path.name}_{i}")
        if not cand.exists():
            return cand
        i += 1


def add_demo_arguments(p: argparse.ArgumentParser) -> None:
    """The demo's options (``python -m efb_pin.demo`` and ``efb-pin demo``)."""
    from .hierarchy.error_feedback import READINGS

    p.add_argument("--char", default="4", help="character to write autonomously (default 4)")
    p.add_argument("--model", default="mlp", choices=["mlp", "lstm"])
    p.add_argument("--feedback-mode", default="previous", choices=list(READINGS))
    p.add_argument("--feedback-gain", type=float, default=1.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--trials", type=int, default=5)
    p.add_argument("--epochs", type=int, default=1000, help="training epochs (the paper: 1000)")
    p.add_argument("--meshcat", action="store_true", help="show the arm writing in meshcat")
    p.add_argument("--html", default=None, help="with --meshcat: also save a static HTML file")
    p.add_argument("--out", default=None, help="output folder (default: a fresh efb_pin_demo/...)")


def run_demo(a) -> int:
    """The demo: the study for ``a.char`` (from the cache where it can), its pictures and
    metrics in a fresh folder, the table printed, and the run in meshcat if asked."""
    from ._io import write_text_atomic
    from .evaluation.drawing import ink_polylines, save_comparison_png
    from .study import result_json, run_study

    res, upper = run_study(a.char, a.model, a.feedback_mode, a.feedback_gain, a.seed, a.trials, a.epochs)
    out = _fresh_dir(Path(a.out) if a.out else Path("efb_pin_demo") / f"{a.char}_{a.model}_seed{a.seed}")
    out.mkdir(parents=True, exist_ok=True)
    ref = ink_polylines(upper.pen_xy, upper.ink)
    for label, ev in (("without_feedback", res.without), ("with_feedback", res.with_feedback)):
        s = ev.summary["iou_2mm"]
        save_comparison_png(out / f"{label}.png", ref, ink_polylines(ev.last_run.pen_xy, ev.last_run.ink),
                            title=f"{a.char} {label.replace('_', ' ')}  IoU {s['mean']:.2f}")
    write_text_atomic(out / "metrics.json", result_json(res))
    print(f"\nCharacter {a.char!r}, lower layer {a.model.upper()} trained on 'A', "
          f"{a.trials} trials, feedback reading {a.feedback_mode!r}:\n")
    print(res.table())
    print(f"\nPictures and metrics in {out}/")
    if a.meshcat:
        from .dynamics import Whiteboard, load_crane_x7
        from .viz import show

        run = res.with_feedback.last_run
        scene = show(load_crane_x7(), run.theta, Whiteboard.from_dict(upper.meta["board"]),
                     ink_xy=run.pen_xy, ink=run.ink, upper_xy=upper.pen_xy[upper.ink] if upper.ink.any() else None,
                     html_path=a.html, open_server=True)
        print(f"meshcat: {scene.url}")
        if a.html:
            print(f"static HTML: {scene.html_path}")
        if sys.stdin.isatty():
            input("Press Enter to close the meshcat server. ")
        scene.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m efb_pin.demo", description=__doc__)
    add_demo_arguments(p)
    args = p.parse_args(argv)
    try:
        return run_demo(args)
    except EfbPinError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
