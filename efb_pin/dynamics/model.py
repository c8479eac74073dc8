"""What the robot *is*: a Pinocchio model plus what URDF cannot say.

:class:`RobotModel` bundles the Pinocchio model of an arm with its servo armature
(reflected rotor inertia), joint friction, torque limits and encoder resolution. The
simulator (:mod:`efb_pin.dynamics.plant`) and the controllers both read from it, so the
"exact model" the observers use is the same one the plant integrates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin

from .._checks import check_array
from ..errors import InvalidInput, ModelLoadError

#: Joint names of the CRANE-X7 arm, J1..J7.
CRANE_X7_JOINTS = (
    "crane_x7_shoulder_fixed_part_pan_joint",
    "crane_x7_shoulder_revolute_part_tilt_joint",
    "crane_x7_upper_arm_revolute_part_twist_joint",
    "crane_x7_upper_arm_revolute_part_rotate_joint",
    "crane_x7_lower_arm_fixed_part_joint",
    "crane_x7_lower_arm_revolute_part_joint",
    "crane_x7_wrist_joint",
)

#: Nominal inertias Jn of a real CRANE-X7 bilateral rig, J1..J7 [kg·m²] (fact sheet §10).
RIG_NOMINAL_INERTIA = np.array([0.012258, 0.11299, 0.012028, 0.04, 0.005676, 0.0066, 0.006281])

#: Viscous friction D of that rig, J1..J7 [N·m·s/rad] (fact sheet §10).
RIG_VISCOUS_FRICTION = np.array([0.0501, 0.0, 0.242, 0.0, 0.040, 0.0391, 0.05])

#: Stall torque at 12 V of the servos: XM540-W270 on J2, XM430-W350 elsewhere [N·m] (§6).
SERVO_STALL_TORQUE = np.array([4.1, 10.6, 4.1, 4.1, 4.1, 4.1, 4.1])

#: Coulomb friction we model on every arm joint [N·m]. The URDF of the maker says 0.2 N·m,
#: which would swamp a 1 N pen force (0.3 N·m at the shoulder); servos driven in current
#: mode at the horn show far less, so we take a quarter of it. The observers model it.
COULOMB_FRICTION = 0.05

#: Speed below which the smooth Coulomb law tanh(v / v_s) is linear [rad/s].
COULOMB_SMOOTHING = 0.01

#: Encoder counts per revolution of the Dynamixel X series.
ENCODER_COUNTS = 4096

#: The writing pose the armature is calibrated at: pen tip at (0.30, 0, 0.08) m in world,
#: pen straight down, J3 = J5 = J7 = 0 (found by inverse kinematics once; see the URDF's README).
CRANE_X7_WRITING_POSE = np.array([0.0, -0.33377413, 0.0, -1.74775037, 0.0, -1.06006815, 0.0])


#: Reflected rotor inertia of an XM430 servo [kg·m²]: the mean of J5–J7's calibrated
#: armature, given to J1 and J3 whose links alone exceed the rig's nominal inertia.
XM430_ROTOR_INERTIA = 0.006


def crane_x7_urdf_path() -> Path:
    """Path of the CRANE-X7 URDF shipped inside the package (``efb_pin/assets/crane_x7/``,
    with a README saying where its numbers came from)."""
    # Package data, found wherever the package is installed (a wheel unpacks it as files).
    return Path(str(resources.files("efb_pin").joinpath("assets", "crane_x7", "crane_x7.urdf")))


@dataclass(frozen=True)
class RobotModel:
    """A Pinocchio model with armature, friction, torque limits and encoders.

    Attributes:
        model: Pinocchio model; ``model.armature`` holds the servo armature so that
            ABA and CRBA include it.
        name: A short name ("crane_x7", "panda", ...).
        urdf_path: The file the model came from.
        joint_names: Names of the actuated joints, shape (nv,).
        pen_frame: Name of the tool frame that touches the board.
        armature: Reflected rotor inertia [kg·m²], shape (nv,).
        nominal_inertia: Inertia each joint sees at ``reference_pose``, armature included
            [kg·m²], shape (nv,): what the controllers use as Jn.
        viscous: Viscous friction [N·m·s/rad], shape (nv,).
        coulomb: Coulomb friction [N·m], shape (nv,).
        coulomb_smoothing: Speed scale of the smooth Coulomb law [rad/s].
        torque_limit: Symmetric torque saturation [N·m], shape (nv,).
        encoder_counts: Encoder counts per revolution (0 disables quantisation).
        reference_pose: Joint angles [rad] where ``nominal_inertia`` was evaluated, (nq,).
    """

    model: pin.Model
    name: str
    urdf_path: Path
    joint_names: tuple[str, ...]
    pen_frame: str
    armature: np.ndarray
    nominal_inertia: np.ndarray
    viscous: np.ndarray
    coulomb: np.ndarray
    coulomb_smoothing: float
    torque_limit: np.ndarray
    encoder_counts: int
    reference_pose: np.ndarray
    pen_frame_id: int = field(init=False)

    def __post_init__(self):
        nv = self.model.nv
        for name in ("armature", "nominal_inertia", "viscous", "coulomb", "torque_limit"):
            arr = check_array(getattr(self, name), name, (nv,), readonly=True)
            if np.any(arr < 0):
                raise InvalidInput(f"{name} must be non-negative, got {arr}")
            object.__setattr__(self, name, arr)
        ref = check_array(self.reference_pose, "reference_pose", (self.model.nq,), readonly=True)
        object.__setattr__(self, "reference_pose", ref)
        if not self.model.existFrame(self.pen_frame):
            frames = [f.name for f in self.model.frames]
            raise InvalidInput(f"pen frame {self.pen_frame!r} not in the model; frames are {frames}")
        object.__setattr__(self, "pen_frame_id", self.model.getFrameId(self.pen_frame))
        # v_s as an array: v / array costs less than v / float, with the same bits
        object.__setattr__(self, "_smoothing", np.full(nv, float(self.coulomb_smoothing)))
        # Own a copy of the Pinocchio model: armature lives in it, and a RobotModel made by
        # dataclasses.replace(robot, armature=...) must not change the original's.
        model = pin.Model(self.model)
        model.armature = np.array(self.armature)
        object.__setattr__(self, "model", model)

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def q_min(self) -> np.ndarray:
        """Joint position limits, the smallest angles [rad], shape (nq,)."""
        return np.array(self.model.lowerPositionLimit)

    @property
    def q_max(self) -> np.ndarray:
        """Joint position limits, the largest angles [rad], shape (nq,)."""
        return np.array(self.model.upperPositionLimit)

    @property
    def encoder_resolution(self) -> float:
        """One encoder count [rad] (0 if quantisation is off)."""
        return 2 * math.pi / self.encoder_counts if self.encoder_counts else 0.0

    def friction_torque(self, v: np.ndarray) -> np.ndarray:
        """Joint friction torque opposing motion [N·m], shape (nv,), for velocity v [rad/s].

        Viscous ``D v`` plus smooth Coulomb ``Fc tanh(v / v_s)``. Pinocchio's ABA and RNEA do
        not apply friction: the RFOB models it with this method, and the plant applies the
        same law in its substep loop, written there as ``tanh(v · (1/v_s))`` — the two round
        differently in the last bit for about one speed in eight, and both are pinned by the
        stored demonstrations (``tests/golden.json``), so the plant keeps its form
        (:func:`joint_friction`).
        """
        return self.viscous * v + self.coulomb * np.tanh(v / self._smoothing)

    def mass(self) -> float:
        """Total mass of the model's bodies [kg], fixed-to-world parts included."""
        return float(sum(inertia.mass for inertia in self.model.inertias))

    def summary(self) -> dict:
        """JSON-safe description of the model (recorded with every demonstration)."""
        return {
            "name": self.name,
            "urdf": self.urdf_path.name,
            "joint_names": list(self.joint_names),
            "pen_frame": self.pen_frame,
            "armature": self.armature.tolist(),
            "nominal_inertia": self.nominal_inertia.tolist(),
            "viscous": self.viscous.tolist(),
            "coulomb": self.coulomb.tolist(),
            "coulomb_smoothing": self.coulomb_smoothing,
            "torque_limit": self.torque_limit.tolist(),
            "encoder_counts": self.encoder_counts,
            "mass": self.mass(),
            "pinocchio_version": pin.__version__,
        }


def joint_friction(v: np.ndarray, viscous: np.ndarray, coulomb: np.ndarray,
                   inverse_smoothing: float | np.ndarray) -> np.ndarray:
    """The plant's joint friction torque [N·m]: ``D v + Fc tanh(v · (1/v_s))``.

    The one home of the law the plant integrates (:class:`~efb_pin.dynamics.plant.Plant` and
    the batched :class:`~efb_pin.dynamics.batch.BatchPlant` call it every substep). ``v``
    [rad/s] is (nv,) or (B, nv); ``viscous`` and ``coulomb`` broadcast against it;
    ``inverse_smoothing`` is 1/v_s [s/rad] (see :meth:`RobotModel.friction_torque` for why
    the plant multiplies by it rather than divide by v_s).
    """
    return viscous * v + coulomb * np.tanh(v * inverse_smoothing)


def _build_pin_model(urdf_path: Path) -> pin.Model:
    if not urdf_path.is_file():
        raise ModelLoadError(f"URDF file not found: {urdf_path}")
    try:
        model = pin.buildModelFromUrdf(str(urdf_path))
    except Exception as exc:  # Pinocchio raises ValueError/RuntimeError with parser text
        raise ModelLoadError(f"could not parse URDF {urdf_path}: {exc}") from exc
    if model.nv == 0:
        raise ModelLoadError(f"URDF {urdf_path} has no movable joint")
    return model


def joint_inertia_at(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """Diagonal of the joint-space inertia matrix M(q) [kg·m²], shape (nv,), armature included."""
    data = model.createData()
    return np.array(np.diag(pin.crba(model, data, np.asarray(q, dtype=float))))


def calibrate_armature(
    model: pin.Model, q: np.ndarray, target: np.ndarray, floor: np.ndarray
) -> np.ndarray:
    """Armature that makes each joint see ``target`` inertia at pose ``q``.

    armature_i = max(target_i − M_ii(q), floor_i), with M computed without armature.
    Where the links alone already exceed the target, the armature falls back to ``floor``.
    """
    saved = np.array(model.armature)
    model.armature = np.zeros(model.nv)
    try:
        m_diag = joint_inertia_at(model, q)
    finally:
        model.armature = saved
    return np.maximum(np.asarray(target) - m_diag, np.asarray(floor))


def load_crane_x7(
    urdf_path: str | Path | None = None,
    armature: str | np.ndarray = "calibrated",
    coulomb: float = COULOMB_FRICTION,
) -> RobotModel:
    """Load the CRANE-X7 with the pen hand.

    Args:
        urdf_path: Another URDF to load (default: the one shipped with the package).
        armature: ``"calibrated"`` (default; see below), ``"none"``, or an array (7,) [kg·m²].
        coulomb: Coulomb friction on every joint [N·m].

    Calibration: at :data:`CRANE_X7_WRITING_POSE` the armature of joint i is
    Jn_i − M_ii(q) (the rig's nominal inertia less the link inertia the joint already sees).
    J1 and J3 see more link inertia than their Jn there (0.040 and 0.024 kg·m² against
    0.012), so they get the reflected rotor inertia the other XM430 joints show,
    0.006 kg·m² (the mean of J5–J7's calibrated values), and their controllers' nominal
    inertia becomes M_ii + 0.006 (about 0.046 and 0.030 kg·m²).
    """
    path = Path(urdf_path) if urdf_path is not None else crane_x7_urdf_path()
    model = _build_pin_model(path)
    missing = [j for j in CRANE_X7_JOINTS if not model.existJointName(j)]
    if missing:
        raise ModelLoadError(f"URDF {path} lacks CRANE-X7 joints {missing}")
    q_ref = CRANE_X7_WRITING_POSE.copy()
    if isinstance(armature, str):
        if armature == "calibrated":
            rotor = XM430_ROTOR_INERTIA
            floor = np.array([rotor, 0.0, rotor, 0.0, 0.0, 0.0, 0.0])
            arm = calibrate_armature(model, q_ref, RIG_NOMINAL_INERTIA, floor)
        elif armature == "none":
            arm = np.zeros(model.nv)
        else:
            raise InvalidInput(f"armature={armature!r}; choose 'calibrated', 'none' or an array (7,)")
    else:
        arm = np.asarray(armature, dtype=float)
    model.armature = np.asarray(arm, dtype=float).reshape(-1) if np.size(arm) == model.nv else model.armature
    if np.size(arm) != model.nv:
        raise InvalidInput(f"armature must have shape ({model.nv},), got {np.shape(arm)}")
    nominal = joint_inertia_at(model, q_ref)
    return RobotModel(
        model=model,
        name="crane_x7",
        urdf_path=path,
        joint_names=CRANE_X7_JOINTS,
        pen_frame="pen_tip",
        armature=arm,
        nominal_inertia=nominal,
        viscous=RIG_VISCOUS_FRICTION.copy(),
        coulomb=np.full(model.nv, float(coulomb)),
        coulomb_smoothing=COULOMB_SMOOTHING,
        torque_limit=SERVO_STALL_TORQUE.copy(),
        encoder_counts=ENCODER_COUNTS,
        reference_pose=q_ref,
    )


def load_robot(
    urdf_path: str | Path,
    pen_frame: str,
    name: str | None = None,
    armature: float | np.ndarray = 0.0,
    viscous: float | np.ndarray = 0.0,
    coulomb: float | np.ndarray = 0.0,
    torque_limit: np.ndarray | None = None,
    encoder_counts: int = 0,
    package_dirs: list[str] | None = None,
    reference_pose: np.ndarray | None = None,
) -> RobotModel:
    """Load any fixed-base arm from a URDF, e.g. one from ``example-robot-data``.

    Only revolute/prismatic joints with nq == nv are supported (no free flyer, no continuous
    joints), which is what the plant's integrator assumes.
    """
    from .._checks import check_path

    path = check_path(urdf_path, "urdf_path")
    if not isinstance(pen_frame, str) or not pen_frame:
        raise InvalidInput(f"pen_frame={pen_frame!r} must be the name (str) of a frame of the URDF")
    model = _build_pin_model(path)
    if model.nq != model.nv:
        raise ModelLoadError(f"{path}: nq={model.nq} != nv={model.nv}; only revolute/prismatic arms")
    nv = model.nv
    q_ref = pin.neutral(model) if reference_pose is None else np.asarray(reference_pose, float)
    lim = np.array(model.effortLimit) if torque_limit is None else np.asarray(torque_limit, float)
    lim = np.where(np.isfinite(lim) & (lim > 0), lim, 1e3)
    arm = np.broadcast_to(np.asarray(armature, float), (nv,)).copy()
    model.armature = arm
    return RobotModel(
        model=model,
        name=name or path.stem,
        urdf_path=path,
        joint_names=tuple(model.names[1:]),
        pen_frame=pen_frame,
        armature=arm,
        nominal_inertia=joint_inertia_at(model, q_ref),
        viscous=np.broadcast_to(np.asarray(viscous, float), (nv,)).copy(),
        coulomb=np.broadcast_to(np.asarray(coulomb, float), (nv,)).copy(),
        coulomb_smoothing=COULOMB_SMOOTHING,
        torque_limit=lim,
        encoder_counts=int(encoder_counts),
        reference_pose=q_ref,
    )
