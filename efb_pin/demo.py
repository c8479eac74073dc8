"""``python -m efb_pin.demo --char 4``: the whole study for one character.

Collects the 'A' demonstrations and the target's upper-layer recording by bilateral
control, trains the lower layer, runs it with and without error feedback, prints IoU and
angular error side by side, and saves the pictures and metrics. Later runs reuse the cache.
"""

from __future__ import annotations

import argparse
import sys

from .cli import add_demo_arguments, run_demo
from .errors import EfbPinError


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
