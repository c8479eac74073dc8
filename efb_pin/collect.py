"""Collecting demonstrations: a simulated person writes on the leader, the follower writes
on the board, everything is recorded every 2 ms (the paper's data collection)."""

from __future__ import annotations

import platform
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .characters import SUPPORTED_CHARACTERS, _check_char
from .control.bilateral import BilateralController
from .control.operator import OperatorStyle, SimulatedOperator, Variation, plan_writing
from .control.presets import CRANE_X7_RIG, ControlGains
from .dynamics.kinematics import solve_ik
from .dynamics.model import RobotModel, load_crane_x7
from .dynamics.whiteboard import Whiteboard
from .errors import InvalidInput, UnreachableBoard
from .recording import ArmRecord, Demonstration, save_demonstrations


def software_versions() -> dict:
    """Versions of what produced a result (stored with every recording and result)."""
    import efb_pin

    return {
        "efb_pin": efb_pin.__version__,
        "pinocchio": pin.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


@dataclass(frozen=True)
class CollectionSetup:
    """Everything that shapes a demonstration besides the seed (all immutable presets)."""

    board: Whiteboard = Whiteboard()
    gains: ControlGains = CRANE_X7_RIG
    style: OperatorStyle = OperatorStyle()
    variation_amount: float = 1.0
    substeps: int = 2


def _check_reachable(robot: RobotModel, board: Whiteboard, plan) -> np.ndarray:
    """IK at the start pose and at the corners of the character box (J3 locked at 0)."""
    start = board.to_world(plan.xyz[0, :2]) + plan.xyz[0, 2] * board.normal
    q0 = solve_ik(robot, start, locked=(2,))
    pts = np.concatenate(plan.strokes)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    q = q0
    for corner in ((lo[0], lo[1]), (lo[0], hi[1]), (hi[0], hi[1]), (hi[0], lo[1])):
        q = solve_ik(robot, board.to_world(np.array(corner)), q0=q, locked=(2,))
    return q0


def record_demonstration(
    char: str,
    seed: int = 0,
    index: int = 0,
    setup: CollectionSetup = CollectionSetup(),
    robot: RobotModel | None = None,
    variation: Variation | None = None,
) -> Demonstration:
    """Record one bilateral demonstration of writing ``char``.

    Args:
        char: The character (see :data:`efb_pin.characters.SUPPORTED_CHARACTERS`).
        seed: Session seed; with ``index`` it seeds the person's variation and the encoders.
        index: Demonstration number within the session.
        setup: Board, gains, operator style, substeps.
        robot: The arm model (default: the CRANE-X7).
        variation: Override the seeded variation (e.g. ``Variation()`` for a nominal one).
    """
    char = _check_char(char)
    robot = robot or load_crane_x7()
    var = variation if variation is not None else Variation.draw((seed, index), setup.variation_amount)
    plan = plan_writing(char, setup.style, var, dt=setup.gains.dt)
    board = setup.board
    try:
        q0 = _check_reachable(robot, board, plan)
    except UnreachableBoard as exc:
        raise UnreachableBoard(
            f"character {char!r} (height {setup.style.height * var.size:.3f} m at board "
            f"{board.origin.tolist()}) cannot be written with J3 held at 0: {exc}"
        ) from exc
    bc = BilateralController(
        robot, board, setup.gains, q0=q0, seed=1000 * seed + index, substeps=setup.substeps
    )
    op = SimulatedOperator(robot, board, plan, setup.style, var)
    T = len(op)
    nv = robot.nv
    rec = {k: np.empty((T, nv)) for k in ("lt", "lw", "lf", "lr", "ft", "fw", "ff", "fr")}
    force = np.empty((T, 3))
    tip = np.empty((T, 3))
    ink = np.empty(T, dtype=bool)
    leader, follower = bc.leader, bc.follower
    for k in range(T):
        force[k] = follower.contact_force
        tip[k] = follower.pen_position
        ink[k] = follower.inking
        tau_h = op.torque(k, leader._q, leader._v, follower.pen_position)
        bc.step(tau_h)
        sl, sf = bc.leader_state, bc.follower_state
        rec["lt"][k], rec["lw"][k], rec["lf"][k] = sl.theta, sl.omega, sl.tau
        rec["ft"][k], rec["fw"][k], rec["ff"][k] = sf.theta, sf.omega, sf.tau
        rec["lr"][k] = bc.leader_ctrl.tau_ref
        rec["fr"][k] = bc.follower_ctrl.tau_ref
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
    return Demonstration(
        character=char,
        seed=int(seed),
        dt=setup.gains.dt,
        leader=ArmRecord(rec["lt"], rec["lw"], rec["lf"], rec["lr"]),
        follower=ArmRecord(rec["ft"], rec["fw"], rec["ff"], rec["fr"]),
        board_force=force,
        pen_tip=tip,
        pen_xy=board.to_board(tip),
        ink=ink,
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
    "CollectionSetup",
    "SUPPORTED_CHARACTERS",
    "collect_demonstrations",
    "record_demonstration",
    "software_versions",
]
