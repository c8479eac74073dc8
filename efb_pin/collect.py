"""Collecting demonstrations: a simulated person writes on the leader, the follower writes
on the board, everything is recorded every 2 ms (the paper's data collection)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._version import software_versions
from .dynamics.kinematics import solve_ik
from .dynamics.model import RobotModel, load_crane_x7
from .dynamics.whiteboard import Whiteboard
from .episode import Recorder, bilateral_episode
from .errors import InvalidInput, UnreachableBoard
from .operator.characters import SUPPORTED_CHARACTERS, _check_char
from .operator.hand import SimulatedOperator
from .operator.plan import Variation, plan_writing
from .presets import CRANE_X7_RIG, ControlGains, OperatorStyle
from .state import LOCKED_JOINT
from .recording import ArmRecord, Demonstration, save_demonstrations


@dataclass(frozen=True)
class CollectionSetup:
    """Everything that shapes a demonstration besides the seed (all immutable presets)."""

    board: Whiteboard = Whiteboard()
    gains: ControlGains = CRANE_X7_RIG
    style: OperatorStyle = OperatorStyle()
    variation_amount: float = 1.0
    substeps: int = 2


def _check_reachable(robot: RobotModel, board: Whiteboard, plan) -> np.ndarray:
    """IK at the start pose and at the corners of the character box (J3 held locked)."""
    start = board.to_world(plan.xyz[0, :2]) + plan.xyz[0, 2] * board.normal
    q0 = solve_ik(robot, start, locked=(LOCKED_JOINT,))
    pts = np.concatenate(plan.strokes)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    q = q0
    for corner in ((lo[0], lo[1]), (lo[0], hi[1]), (hi[0], hi[1]), (hi[0], lo[1])):
        q = solve_ik(robot, board.to_world(np.array(corner)), q0=q, locked=(LOCKED_JOINT,))
    return q0


def record_demonstration(
    char: str,
    seed: int = 0,
    index: int = 0,
    setup: CollectionSetup = CollectionSetup(),
    robot: RobotModel | None = None,
    variation: Variation | None = None,
    recorder: Recorder | None = None,
) -> Demonstration:
    """Record one bilateral demonstration of writing ``char``.

    Args:
        char: The character (see :data:`efb_pin.operator.characters.SUPPORTED_CHARACTERS`).
        seed: Session seed; with ``index`` it seeds the person's variation and the encoders.
        index: Demonstration number within the session.
        setup: Board, gains, operator style, substeps.
        robot: The arm model (default: the CRANE-X7).
        variation: Override the seeded variation (e.g. ``Variation()`` for a nominal one).
        recorder: Where the episode's ticks go (arms ``"leader"`` and ``"follower"``, board
            ``"follower"``), e.g. a :class:`~efb_pin.episode.TimingRecorder` to time the tick;
            default: a plain :class:`~efb_pin.episode.Recorder`.
    """
    char = _check_char(char)
    robot = robot or load_crane_x7()
    var = variation if variation is not None else Variation.draw(
        (seed, index), setup.variation_amount
    )
    plan = plan_writing(char, setup.style, var, dt=setup.gains.dt)
    board = setup.board
    try:
        q0 = _check_reachable(robot, board, plan)
    except UnreachableBoard as exc:
        raise UnreachableBoard(
            f"character {char!r} (height {setup.style.height * var.size:.3f} m at board "
            f"{board.origin.tolist()}) cannot be written with J3 held at 0: {exc}"
        ) from exc
    op = SimulatedOperator(robot, board, plan, setup.style, var)
    rec = recorder if recorder is not None else Recorder(("leader", "follower"), board="follower",
                                                         nv=robot.nv)
    episode = bilateral_episode(robot, board, setup.gains, q0=q0, seed=1000 * seed + index,
                                substeps=setup.substeps, operator=op, recorder=rec)
    T = len(op)
    episode.run(T)

    def arm(name: str) -> ArmRecord:
        keys = ("theta", "omega", "tau", "tau_ref")
        return ArmRecord(*(rec.rows(f"{name}/{key}") for key in keys))

    meta = {
        "operator_style": setup.style.to_dict(),
        "variation": var.to_dict(),
        "gains": setup.gains.to_dict(),
        "board": board.summary(),
        "robot": robot.summary(),
        "substeps": setup.substeps,
        "intended_strokes": [s.tolist() for s in plan.strokes],
        "writing": plan.writing.astype(int).tolist(),
        "versions": software_versions(),
        "sample_timing": "row k: controller state sensed at t = k dt and its command; "
        "board force averaged over the period ending at k dt; pen tip at k dt",
    }
    tip = rec.rows("pen_tip")
    return Demonstration(
        character=char,
        seed=int(seed),
        dt=setup.gains.dt,
        leader=arm("leader"),
        follower=arm("follower"),
        board_force=rec.rows("board_force"),
        pen_tip=tip,
        pen_xy=board.to_board(tip),
        ink=rec.rows("ink"),
        meta=meta | {"index": int(index)},
    )


def collect_demonstrations(
    char: str,
    n_demos: int = 7,
    seed: int = 0,
    out: str | None = None,
    overwrite: bool = False,
    setup: CollectionSetup = CollectionSetup(),
    progress: bool = True,
    first_index: int = 0,
) -> list[Demonstration]:
    """Record ``n_demos`` demonstrations of ``char`` (indices first_index, first_index+1, ...)
    and, if ``out`` is given, save them to that HDF5 file (atomically, never overwriting
    unless asked). Shows a progress bar."""
    from tqdm.auto import tqdm

    from ._io import check_writable

    char = _check_char(char)
    if not isinstance(n_demos, (int, np.integer)) or isinstance(n_demos, bool) or n_demos < 1:
        raise InvalidInput(f"n_demos must be a positive integer, got {n_demos!r}")
    if out is not None:
        check_writable(out, overwrite)  # fail before minutes of simulation, not after
    robot = load_crane_x7()
    demos = []
    for i in tqdm(range(first_index, first_index + n_demos), desc=f"collect {char!r}", disable=not progress):
        demos.append(record_demonstration(char, seed, i, setup, robot))
    if out is not None:
        save_demonstrations(out, demos, overwrite=overwrite, attrs={"character": char, "seed": seed})
    return demos


__all__ = [
    "SUPPORTED_CHARACTERS",
    "CollectionSetup",
    "collect_demonstrations",
    "record_demonstration",
    "software_versions",
]
