"""The plant's physics checked against independent answers.

Independent answers are: Pinocchio's other algorithms (CRBA, RNEA against ABA), another URDF
library (yourdfpy) for the kinematics, finite differences for the Jacobian, the numbers of
the CRANE-X7 fact sheet, conservation and dissipation of energy, and the closed-form statics
of the whiteboard's contact law.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

from efb_pin.dynamics import (
    CRANE_X7_WRITING_POSE,
    Plant,
    Whiteboard,
    crane_x7_urdf_path,
    load_crane_x7,
    load_robot,
    pen_jacobian,
    pen_position,
    solve_ik,
)
from efb_pin.dynamics.model import RIG_NOMINAL_INERTIA
from efb_pin.errors import InvalidInput, ModelLoadError, SimulationDiverged, UnreachableBoard

N_RANDOM = 20


@pytest.fixture(scope="module")
def board():
    return Whiteboard.horizontal()


def random_states(robot, n, seed):
    """n seeded (q, v, tau) with q uniform within the joint limits."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = rng.uniform(robot.q_min, robot.q_max)
        yield q, rng.normal(0.0, 1.5, robot.nv), rng.normal(0.0, 2.0, robot.nv)


def full_crba(model, data, q):
    """M(q) from CRBA, the upper triangle mirrored (CRBA's contract is the upper triangle)."""
    M = np.array(pin.crba(model, data, q))
    return np.triu(M) + np.triu(M, 1).T


def frame_pose(robot, q, name):
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.asarray(q, float))
    return pin.SE3(data.oMf[robot.model.getFrameId(name)])


def kinetic_energy(robot, data, q, v):
    return 0.5 * float(v @ full_crba(robot.model, data, q) @ v)


# ============================================================================ rigid-body dynamics


def test_aba_equals_crba_inverse_times_tau_minus_bias(robot):
    """ABA(q, v, τ) = M(q)⁻¹ (τ − h(q, v)), M from CRBA (armature in it), h = RNEA(q, v, 0)."""
    model, data = robot.model, robot.model.createData()
    assert np.all(np.asarray(model.armature) > 0)
    for q, v, tau in random_states(robot, N_RANDOM, seed=1):
        a = np.array(pin.aba(model, data, q, v, tau))
        M = full_crba(model, data, q)
        h = np.array(pin.rnea(model, data, q, v, np.zeros(robot.nv)))
        a_ref = np.linalg.solve(M, tau - h)
        assert np.allclose(a, a_ref, rtol=1e-9, atol=1e-9 * np.abs(a_ref).max())


def test_rnea_includes_armature_in_pinocchio_4():
    """Pinocchio 4's RNEA adds armature·a (found by experiment, asserted here).

    RNEA with the calibrated armature minus RNEA with zero armature is exactly armature·a,
    so the inverse of ABA is RNEA itself: RNEA(q, v, ABA(q, v, τ)) = τ with no extra term.
    """
    robot = load_crane_x7()  # own copy: this test changes the model's armature
    model, data = robot.model, robot.model.createData()
    arm = np.array(robot.armature)
    for q, v, a in random_states(robot, 5, seed=2):
        model.armature = arm
        with_arm = np.array(pin.rnea(model, data, q, v, a))
        model.armature = np.zeros(robot.nv)
        without = np.array(pin.rnea(model, data, q, v, a))
        assert np.allclose(with_arm - without, arm * a, rtol=1e-10, atol=1e-12)
    model.armature = arm


def test_rnea_inverts_aba(robot):
    """RNEA(q, v, ABA(q, v, τ)) = τ exactly (armature included by both, see above)."""
    model, data = robot.model, robot.model.createData()
    for q, v, tau in random_states(robot, N_RANDOM, seed=3):
        a = np.array(pin.aba(model, data, q, v, tau))
        tau_back = np.array(pin.rnea(model, data, q, v, a))
        assert np.allclose(tau_back, tau, rtol=0, atol=1e-10)


# ============================================================================ kinematics


def test_pen_tip_fk_matches_yourdfpy(robot):
    """Pinocchio's pen-tip pose equals yourdfpy's (an independent URDF parser) at 50 poses."""
    urdf = yourdfpy.URDF.load(str(crane_x7_urdf_path()))
    assert list(urdf.actuated_joint_names) == list(robot.joint_names)
    rng = np.random.default_rng(4)
    for _ in range(50):
        q = rng.uniform(robot.q_min, robot.q_max)
        urdf.update_cfg(q)
        T = urdf.get_transform("pen_tip", "world")
        pose = frame_pose(robot, q, "pen_tip")
        assert np.linalg.norm(pose.translation - T[:3, 3]) < 1e-9
        assert np.linalg.norm(pin.log3(pose.rotation.T @ T[:3, :3])) < 1e-9


# Fact sheet §2.2: position and z axis of crane_x7_gripper_base_link in world.
FK_VECTORS = [
    (np.zeros(7), (0.0, 0.0, 0.624), (0.0, 0.0, 1.0)),
    (np.array([0, 1.570795, 0, 0, 0, 0, 0]), (-0.519, 0.0, 0.105), (-1.0, 0.0, 0.0)),
    (np.array([0, -1.570795, 0, 0, 0, 0, 0]), (0.519, 0.0, 0.105), (1.0, 0.0, 0.0)),
    (np.array([0, 0, 0, -1.570795, 0, 0, 0]), (0.269, 0.0, 0.355), (1.0, 0.0, 0.0)),
    (np.array([1.570795, 0, 0, -1.570795, 0, 0, 0]), (0.0, 0.269, 0.355), (0.0, 1.0, 0.0)),
    (np.array([0, 0, 0, 0, 0, 1.570795, 0]), (-0.019, 0.0, 0.605), (-1.0, 0.0, 0.0)),
    (
        np.array([0, 0.3979, 0, -2.1994, 0.0563, 0.4817, 0]),
        (0.1649, -0.0005, 0.2830),
        (0.9685, -0.0261, 0.2477),
    ),
    (
        np.array([0.3, -0.4, 0.5, -1.2, 0.7, 0.9, -0.6]),
        (0.2900, 0.2013, 0.3486),
        (0.8637, -0.0146, 0.5038),
    ),
]


@pytest.mark.parametrize("q, position, z_axis", FK_VECTORS)
def test_flange_fk_matches_fact_sheet(robot, q, position, z_axis):
    pose = frame_pose(robot, q, "crane_x7_gripper_base_link")
    assert np.allclose(pose.translation, position, atol=1e-4)
    assert np.allclose(pose.rotation[:, 2], z_axis, atol=1e-4)


def test_pen_jacobian_matches_finite_differences(robot):
    """Linear rows: central differences of the tip position. Angular rows (world-aligned):
    log3(R(q + ε eᵢ) R(q − ε eᵢ)ᵀ) / 2ε, the world-frame rotation increment."""
    eps = 1e-6
    rng = np.random.default_rng(5)
    for _ in range(10):
        q = rng.uniform(robot.q_min, robot.q_max)
        J = pen_jacobian(robot, q)
        assert J.shape == (6, robot.nv)
        J_fd = np.empty((6, robot.nv))
        for i in range(robot.nv):
            dq = np.zeros(robot.nv)
            dq[i] = eps
            plus, minus = frame_pose(robot, q + dq, "pen_tip"), frame_pose(robot, q - dq, "pen_tip")
            J_fd[:3, i] = (plus.translation - minus.translation) / (2 * eps)
            J_fd[3:, i] = pin.log3(plus.rotation @ minus.rotation.T) / (2 * eps)
        assert np.abs(J - J_fd).max() < 1e-7


def test_zero_pose_heights(robot):
    """All joints zero: flange 0.624 m above the world (fact sheet §2.1), pen tip 0.12 m higher."""
    q = np.zeros(robot.nq)
    flange = frame_pose(robot, q, "crane_x7_gripper_base_link").translation
    assert np.allclose(flange, [0, 0, 0.624], atol=1e-12)
    assert np.allclose(pen_position(robot, q), [0, 0, 0.744], atol=1e-12)


def test_link_masses_match_fact_sheet(robot):
    """Pinocchio merges fixed links into their parent body: the base casting (0.388 kg) goes to
    the universe (inertias[0]) and the hand (0.080) + pen (0.012) to the J7 body."""
    masses = [inertia.mass for inertia in robot.model.inertias]
    expected = [0.388, 0.253, 0.136, 0.321, 0.222, 0.207, 0.140, 0.080 + 0.012]
    assert np.allclose(masses, expected, atol=1e-12)
    assert robot.mass() == pytest.approx(1.667 + 0.080 + 0.012, abs=1e-12)
    assert robot.mass() == pytest.approx(1.759, abs=1e-12)


def test_armature_calibration_at_writing_pose(robot):
    """At the writing pose M_ii equals the rig's Jn on J2, J4–J7; J1 and J3's links alone exceed
    their Jn, so they keep the floor armature and see more than Jn."""
    assert np.array_equal(robot.reference_pose, CRANE_X7_WRITING_POSE)
    diag = np.diag(full_crba(robot.model, robot.model.createData(), CRANE_X7_WRITING_POSE))
    exact = [1, 3, 4, 5, 6]
    assert np.allclose(diag[exact], RIG_NOMINAL_INERTIA[exact], rtol=0, atol=1e-9)
    assert np.all(diag[[0, 2]] > RIG_NOMINAL_INERTIA[[0, 2]])
    assert np.allclose(robot.nominal_inertia, diag, rtol=0, atol=1e-12)


# ============================================================================ energy


def energy_run(robot, q0, v0, substeps, friction, seconds=3.0):
    """Free motion under zero torque, no board: energy and kinetic energy per control step."""
    plant = Plant(robot, None, substeps=substeps, q0=q0, v0=v0, friction=friction, quantize=False)
    data = robot.model.createData()
    E, K = [plant.energy()], [kinetic_energy(robot, data, plant.q, plant.v)]
    for _ in range(round(seconds / plant.dt)):
        plant.step(np.zeros(robot.nv))
        E.append(plant.energy())
        K.append(kinetic_energy(robot, data, plant.q, plant.v))
    return np.array(E), np.array(K)


def relative_drift(robot, q0, v0, substeps):
    E, K = energy_run(robot, q0, v0, substeps, friction=False)
    return np.abs(E - E[0]).max() / K.max()


def swing_state(nv, seed):
    """A pose near the arm's hanging equilibrium (J2 at π), with a seeded velocity.

    The plant has neither joint limits nor collisions, so the arm may hang through its base.
    There the free motion stays regular, so runs at two step sizes follow the same path and
    their energy errors differ only by the integrator's order. A fall from upright is
    chaotic: the two runs part within a second and the error ratio scattered from 2 to 8.
    """
    rng = np.random.default_rng(seed)
    q0 = np.zeros(nv)
    q0[1] = math.pi
    return q0 + rng.uniform(-0.5, 0.5, nv), rng.uniform(-1.0, 1.0, nv)


def panda_urdf(tmp_path: Path) -> Path:
    """The Panda of example-robot-data with its two finger joints made fixed.

    The example-robot-data 6 wheel ships the robot files only (no Python loader), under its
    install prefix: find the file through the distribution's file list. ``load_robot`` has no
    joint locking, so the fingers are fixed in a copy of the URDF (their mass stays on the hand).
    """
    try:
        files = importlib.metadata.files("example-robot-data") or []
    except importlib.metadata.PackageNotFoundError:
        files = []
    found = [f for f in files if str(f).endswith("panda_description/urdf/panda.urdf")]
    if not found:
        pytest.skip("example-robot-data's panda.urdf is not installed")
    tree = ET.parse(Path(found[0].locate()))
    for joint in tree.getroot().findall("joint"):
        if "finger" in joint.get("name", ""):
            joint.set("type", "fixed")
            for tag in ("axis", "limit", "mimic", "dynamics"):
                for child in joint.findall(tag):
                    joint.remove(child)
    out = tmp_path / "panda_no_fingers.urdf"
    tree.write(out)
    return out


@pytest.fixture(scope="module")
def panda(tmp_path_factory):
    path = panda_urdf(tmp_path_factory.mktemp("panda"))
    return load_robot(path, pen_frame="panda_hand_tcp", name="panda", armature=0.1)


# Measured drift max|E − E(0)| / max KE over 3 s (seed 0 of swing_state):
#   CRANE-X7: substeps 2 → 6.4e-3, substeps 8 → 1.6e-3 (ratio 3.97)
#   Panda:    substeps 2 → 2.4e-3, substeps 8 → 6.0e-4 (ratio 4.01)
# Over seeds 0–5 the CRANE-X7 ratio stayed in 3.76–4.03. Semi-implicit Euler's energy
# error is O(h): a 4× smaller step gives a 4× smaller error. Bounds: ~2× the measured drift.


@pytest.mark.parametrize("which, bound2", [("crane_x7", 0.013), ("panda", 0.005)])
def test_energy_drift_is_first_order_in_the_step(request, which, bound2):
    robot = request.getfixturevalue("robot" if which == "crane_x7" else "panda")
    q0, v0 = swing_state(robot.nv, seed=0)
    d2 = relative_drift(robot, q0, v0, substeps=2)
    d8 = relative_drift(robot, q0, v0, substeps=8)
    assert d2 < bound2
    assert d8 < bound2 / 4
    assert 3.0 < d2 / d8 < 5.0, f"drift ratio {d2 / d8:.2f} (substeps 2: {d2:.2e}, 8: {d8:.2e})"


def test_energy_decreases_with_friction(robot, tmp_path):
    """With joint friction the energy falls at every control step (float noise aside), both
    for a swing about the hanging pose and for a fall from near the writing pose."""
    panda_f = load_robot(
        panda_urdf(tmp_path), pen_frame="panda_hand_tcp", armature=0.1, viscous=0.5, coulomb=0.5
    )
    rng = np.random.default_rng(6)
    cases = [
        (robot, *swing_state(7, seed=1)),
        (robot, CRANE_X7_WRITING_POSE + rng.uniform(-0.4, 0.4, 7), rng.uniform(-1, 1, 7)),
        (panda_f, *swing_state(7, seed=1)),
    ]
    for rob, q0, v0 in cases:
        E, K = energy_run(rob, q0, v0, substeps=2, friction=True)
        assert np.diff(E).max() <= 1e-10 * max(1.0, np.abs(E).max())
        assert E[-1] < E[0] - 0.1 * K.max()  # and it really dissipates


# ============================================================================ statics


def test_gravity_torque_holds_the_arm_still(robot):
    """τ = g(q) with friction on: 2 s later the true angles have not moved (1e-9 rad). The
    encoders quantise the measurement only, never the state."""
    q0 = CRANE_X7_WRITING_POSE + np.array([0.2, 0.1, -0.2, 0.3, 0.4, -0.2, 0.5])
    for quantize in (True, False):
        plant = Plant(robot, None, q0=q0, friction=True, quantize=quantize)
        for _ in range(1000):
            plant.step(plant.gravity())
        assert np.abs(plant.q - q0).max() < 1e-9
        assert np.abs(plant.v).max() < 1e-9
        if quantize:
            assert np.abs(plant.measure() - q0).max() <= robot.encoder_resolution / 2 + 1e-12


def push_torque(plant, force):
    """τ = g(q) + Jᵀ F: the pen tip pushes with world force F [N] (J from the true state)."""
    J = pen_jacobian(plant.robot, plant.q)[:3]
    return plant.gravity() + J.T @ np.asarray(force, float)


@pytest.mark.parametrize("F", [1.0, 2.0, 4.0])
def test_pressing_obeys_the_spring_law(robot, board, F):
    """At rest the board's force equals the push and the depth is F/k (the damper is idle)."""
    assert np.allclose(pen_position(robot, CRANE_X7_WRITING_POSE), board.origin, atol=1e-6)
    plant = Plant(robot, board)
    for _ in range(750):  # 1.5 s
        plant.step(push_torque(plant, (0.0, 0.0, -F)))
    assert plant.normal_force == pytest.approx(F, rel=1e-3)
    assert abs(board.penetration(plant.pen_position) - F / board.stiffness) < 1e-6
    assert abs(board.penetration(pen_position(robot, plant.q)) - F / board.stiffness) < 1e-6
    assert np.linalg.norm(plant.contact_force[:2]) < 1e-3 * F


def test_pressed_pen_comes_to_rest_at_default_substeps(robot, board):
    """The sticking pen is a damper of slope μ f_n/ε; with ε = 5 mm/s it stays within the
    explicit substeps' stability limit (h μ f_n/(ε m_t) < 2 for f_n < 7.6 N), so it rests."""
    plant = Plant(robot, board)
    speeds = []
    for _ in range(750):
        plant.step(push_torque(plant, (0.0, 0.0, -2.0)))
        speeds.append(np.linalg.norm(plant.pen_velocity()))
    assert max(speeds[-100:]) < 1e-5  # passes at substeps=8: there it is ~1e-14 m/s


# ============================================================================ sliding


def smoothstep(s):
    s = min(max(s, 0.0), 1.0)
    return s * s * (3 - 2 * s)


def press_and_slide(
    robot, board, substeps=2, q0=None, seconds=1.0, Fn=2.0, speed=0.05, lift_at=None
):
    """Press (F_n ramped up over 0.2 s), then slide along +x at ``speed`` (ramped from 0.3 s).

    The driver knows the model: τ = g(q) + friction(v) + Jᵀ F, with the tangential push a
    velocity servo plus μ F_n. ``lift_at``: time to pull the pen up instead. Returns the plant
    and per-step rows (t, pen xyz, contact force xyz, normal force, tip velocity xyz).
    """
    plant = Plant(robot, board, substeps=substeps, q0=q0)
    kv = 20.0  # N·s/m
    rows = []
    for _ in range(round(seconds / plant.dt)):
        t = plant.t
        J = pen_jacobian(robot, plant.q)[:3]
        w = J @ plant.v
        fn = Fn * smoothstep(t / 0.2)
        ramp = smoothstep((t - 0.3) / 0.2)
        F = np.array([board.friction * fn * ramp + kv * (speed * ramp - w[0]), -kv * w[1], -fn])
        if lift_at is not None and t >= lift_at:
            F = np.array([-kv * w[0], -kv * w[1], 1.0])
        plant.step(plant.gravity() + robot.friction_torque(plant.v) + J.T @ F)
        rows.append(
            (plant.t, *plant.pen_position, *plant.contact_force, plant.normal_force, *(J @ plant.v))
        )
    return plant, np.array(rows)


def test_sliding_friction_ratio_and_ink_trace(robot, board):
    start = np.array([0.28, 0.0, board.origin[2] + 0.003])  # 3 mm above the board
    q0 = solve_ik(robot, start, q0=CRANE_X7_WRITING_POSE)
    plant, rows = press_and_slide(robot, board, q0=q0, seconds=1.2, lift_at=1.0)
    pen, force, fn, w = rows[:, 1:4], rows[:, 4:7], rows[:, 7], rows[:, 8:11]
    tangential = np.hypot(w[:, 0], w[:, 1])
    sliding = (tangential > 5 * board.friction_smoothing) & (fn > 0.5)
    assert sliding.sum() > 200
    # smooth Coulomb: |F_t| / F_n = μ v / sqrt(v² + ε²) → μ for v ≫ ε (0.98 μ at v = 5 ε)
    ratio = np.hypot(force[sliding, 0], force[sliding, 1]) / fn[sliding]
    v = tangential[sliding]
    expected = board.friction * v / np.sqrt(v**2 + board.friction_smoothing**2)
    assert np.allclose(ratio, expected, rtol=2e-2)
    assert np.all(ratio > 0.97 * board.friction)
    assert np.all(force[sliding, 0] < 0)  # opposes the +x motion

    xy, ink = plant.ink_trace()
    assert xy.shape == (len(rows), 2) and ink.shape == (len(rows),)
    assert np.array_equal(ink, fn > board.ink_threshold)
    assert not ink[:5].any()  # in the air at first
    assert ink[300:490].all()  # pressed while sliding
    assert not ink[-20:].any()  # lifted again
    assert np.allclose(xy, board.to_board(pen), atol=1e-12)
    true_xy = board.to_board(pen_position(robot, plant.q))
    assert np.linalg.norm(xy[-1] - true_xy) < 1e-6  # the linearised tip update vs FK
    assert pen[490, 0] - pen[300, 0] > 0.006  # it did slide along world +x (≈ 1 cm)
    moved_world = np.linalg.norm(pen[490, :2] - pen[300, :2])
    assert np.linalg.norm(xy[490] - xy[300]) == pytest.approx(moved_world)


def test_substeps_agree_on_pen_position(robot, board):
    """1 s press-and-slide at substeps 2, 8 and 16: the pen paths agree within 50 µm.

    Measured: |p₂ − p₈| max = (39.7, 9.5, 16.1) µm in x, y, z; |p₈ − p₁₆| = (4.3, 0.002,
    0.58) µm. x is a lag in the speed servo's start; y and z come mostly from the stick chatter at
    substeps=2 (see the xfail above). The error shrinks with h: the 8–16 gap is ≥ 5× smaller.
    """
    paths = {ss: press_and_slide(robot, board, substeps=ss)[1][:, 1:4] for ss in (2, 8, 16)}
    d28 = np.abs(paths[2] - paths[8]).max()
    d816 = np.abs(paths[8] - paths[16]).max()
    assert d28 < 50e-6, f"substeps 2 vs 8: {d28 * 1e6:.1f} um"
    assert d816 < d28 / 5, f"8 vs 16: {d816 * 1e6:.1f} um, 2 vs 8: {d28 * 1e6:.1f} um"


# ============================================================================ encoders


def test_encoders_quantise_to_half_a_count(robot):
    res = robot.encoder_resolution
    assert res == pytest.approx(2 * math.pi / 4096)
    plant = Plant(robot, seed=7)
    base = CRANE_X7_WRITING_POSE
    sweep = 0.123 + np.linspace(0.0, 2 * math.pi, 16384, endpoint=False)  # one turn, 4 per count
    readings = np.empty((len(sweep), robot.nq))
    for i, s in enumerate(sweep):
        plant.reset(base + s)
        readings[i] = plant.measure()
    truth = base + sweep[:, None]
    assert np.abs(readings - truth).max() <= res / 2 + 1e-12
    counts = (readings - plant.encoder_offset) / res
    assert np.allclose(counts, np.rint(counts), atol=1e-6)  # on the count grid
    for j in range(robot.nq):
        assert len(np.unique(np.rint(counts[:, j]).astype(np.int64) % 4096)) == 4096
        assert len(np.unique(np.round(readings[:, j], 12))) <= 4097  # both ends of a half-open turn


def test_encoders_deterministic_per_seed(robot):
    q = CRANE_X7_WRITING_POSE + 0.01
    a, b, c = (Plant(robot, q0=q, seed=s) for s in (3, 3, 4))
    assert np.array_equal(a.encoder_offset, b.encoder_offset)
    assert np.array_equal(a.measure(), b.measure())
    assert not np.allclose(a.encoder_offset, c.encoder_offset)
    assert np.all((a.encoder_offset >= 0) & (a.encoder_offset < robot.encoder_resolution))


# ============================================================================ divergence


def check_diverged(exc_info, plant):
    exc = exc_info.value
    assert exc.step == plant.k
    assert f"step {exc.step}" in str(exc)
    assert np.all(np.isfinite(plant.q)) and np.all(np.isfinite(plant.v))


def test_huge_torque_diverges_with_step_number(robot):
    unlimited = dataclasses.replace(robot, torque_limit=np.full(robot.nv, 1e9))
    plant = Plant(unlimited)
    for _ in range(3):
        plant.step(plant.gravity())
    with pytest.raises(SimulationDiverged, match="joint speed") as exc_info:
        for _ in range(10):
            plant.step(np.full(robot.nv, 1e4))
    check_diverged(exc_info, plant)


def test_saturated_huge_torque_stays_finite(robot):
    """With the servo limits a huge command is clipped: no divergence in 20 ms."""
    plant = Plant(robot)
    for _ in range(10):
        plant.step(np.full(robot.nv, 1e6))
    assert np.array_equal(plant.tau_applied, robot.torque_limit)
    assert np.all(np.isfinite(plant.q))


def test_nan_torque_diverges(robot):
    plant = Plant(robot)
    for _ in range(5):
        plant.step(plant.gravity())
    q_before = plant.q
    torque = plant.gravity()
    torque[3] = np.nan
    with pytest.raises(SimulationDiverged, match="non-finite torque") as exc_info:
        plant.step(torque)
    check_diverged(exc_info, plant)
    assert np.array_equal(plant.q, q_before)


def test_pen_driven_deep_into_a_soft_board_diverges(robot):
    soft = Whiteboard.horizontal(stiffness=1.0, damping=0.1)
    plant = Plant(robot, soft)
    with pytest.raises(SimulationDiverged, match="deep") as exc_info:
        for _ in range(500):
            plant.step(push_torque(plant, (0.0, 0.0, -10.0)))
    check_diverged(exc_info, plant)


# ============================================================================ bad input


def test_missing_urdf(tmp_path):
    missing = tmp_path / "no_such_robot.urdf"
    with pytest.raises(ModelLoadError, match="no_such_robot.urdf"):
        load_crane_x7(missing)
    with pytest.raises(ModelLoadError, match="no_such_robot.urdf"):
        load_robot(missing, pen_frame="tip")


def test_malformed_urdf(tmp_path):
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='broken'><link name='a'><joint name='j'")
    with pytest.raises(ModelLoadError, match="broken.urdf"):
        load_crane_x7(broken)
    with pytest.raises(ModelLoadError):
        load_robot(broken, pen_frame="a")


def test_wrong_shaped_torque(robot):
    plant = Plant(robot)
    with pytest.raises(InvalidInput, match=r"\(7,\).*\(6,\)"):
        plant.step(np.zeros(6))


def test_unreachable_board(robot):
    with pytest.raises(UnreachableBoard):
        solve_ik(robot, np.array([2.0, 0.0, 0.08]))


@pytest.mark.parametrize(
    "kwargs",
    [{"normal": np.zeros(3)}, {"stiffness": -1.0}, {"stiffness": 0.0}, {"axis_x": [0, 0, 2.0]}],
)
def test_bad_whiteboard(kwargs):
    with pytest.raises(InvalidInput):
        Whiteboard(**kwargs)


def test_contact_force_is_the_board_law_in_world_axes():
    """The world-frame wrapper and the board-axes law (what the plant uses) are one law:
    f_n = k δ − c v_n, friction −μ f_n v_t / sqrt(|v_t|² + ε²), checked by hand."""
    board = Whiteboard()
    p = board.origin + 0.001 * board.axis_x - 0.002 * board.normal  # 2 mm deep
    v = 0.03 * board.axis_x + 0.04 * board.axis_y - 0.01 * board.normal
    F, fn = board.contact_force(p, v)
    fn_hand = board.stiffness * 0.002 + board.damping * 0.01
    assert fn == pytest.approx(fn_hand)
    g = board.friction * fn_hand / np.sqrt(0.03**2 + 0.04**2 + board.friction_smoothing**2)
    F_hand = fn_hand * board.normal - g * (0.03 * board.axis_x + 0.04 * board.axis_y)
    assert np.allclose(F, F_hand, rtol=1e-12, atol=1e-12)
    assert board.contact_law(-1e-4, 0.0, 0.0, 0.0) == (0.0, 0.0, 0.0)  # above the surface
    assert board.contact_law(1e-3, 0.0, 0.0, 1.0)[2] == 0.0  # the wall never pulls
