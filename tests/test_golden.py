"""Golden values: the numbers the stored studies were made with, on any x86-64 CPU.

The content-addressed store keys trained lower layers by ``TRAINING_VERSION`` and evaluations
by ``RUNTIME_VERSION`` (not by source-file hashes, so that moving code does not orphan hours
of training). These tests are what makes that safe: a change of behaviour fails here; if the
change is meant, bump the version it belongs to and regenerate ``tests/golden.json`` with
``python tests/test_golden.py --write``.

What is pinned, and how tightly
-------------------------------
Two kinds of pieces, because two kinds of reproducibility hold:

* **Bit-stable pieces**, pinned to a relative 1e-12 (float64) or 1e-5 (float32): the plant
  under a fixed torque sequence without encoders (Pinocchio's ABA and our integrator, no
  feedback), one hybrid-controller tick (pseudo-derivative, DOB, RFOB, the control law), and
  one forward pass of each network at fixed weights.
* **Closed loops**, pinned by what they mean: a bilateral demonstration (pen path, follower
  angles, board force, ink), a short training of each network (its validation losses and the
  update it made to the weights) and a short autonomous run with error feedback (pen path,
  the command it steered to). A closed loop with 4096-count encoders turns a last-bit
  difference into a whole count (1.53 mrad) sooner or later, so these are never compared bit
  for bit: a sum of a run's angles moves in its 7th digit between CPUs, which at a
  tolerance that admits it would hide real changes.

Tolerances come from the spread across CPU code paths selected on one machine
(``python tests/test_golden.py --measure`` reruns every fingerprint under each of
:data:`CODE_PATHS` in a subprocess and prints the deviations), measured on an Intel Xeon
(AVX-512, AMX) with torch 2.13.0 (MKL 2024.2, oneDNN 3.12), NumPy 2.4 (scipy-openblas
0.3.31, DYNAMIC_ARCH) and Pinocchio 4.1. The largest deviation seen from the native run:

=======================  ===========  ===========  ==========  ==========  =========  =========
deviation from native    avx2         sse4         1 % D       1 % Kp      1 % lr     tolerance
=======================  ===========  ===========  ==========  ==========  =========  =========
plant, relative          0            4e-16        —           —           —          1e-12
controller tick, rel.    0            1e-18        2.4e-6      1.4e-4      —          1e-12
network forward, rel.    5.7e-7       5.3e-7       —           —           —          1e-5
demo pen path, RMS       3e-17 m      7e-13 m      127 µm      148 µm      —          10 µm
demo follower θ, mean    0            0            0.28 mrad   0.34 mrad   —          0.05 mrad
demo board force, RMS    2e-14 N      4e-11 N      0.036 N     0.11 N      —          0.005 N
demo ink, samples        0            0            0           6           —          2
training losses, rel.    6.7e-8       6.7e-8       —           —           5.5e-4     1e-6
training update, rel.    2.8e-6       2.8e-6       —           —           1.0e-2     1e-4
run pen path, RMS        6.3 µm       6.8 µm       42 µm       60 µm       —          20 µm
run command, RMS         4.7e-5       3.7e-5       1.8e-4      1.8e-4      —          1e-4
=======================  ===========  ===========  ==========  ==========  =========  =========

(1 % D: the viscous friction of every joint; 1 % Kp: the position gain of every joint; the
run's figures are the larger of its ``previous`` and ``two_pass`` readings; "training
update" is |Δw − Δw_golden| / |Δw_golden| over a sample of every tensor's change in the
three epochs.) Only NumPy's OpenBLAS
core type moves the closed loops (``OPENBLAS_CORETYPE``); torch's capability alone moves the
float32 pieces in their 7th digit and nothing else. The tolerances in :data:`TOL` sit above
the code-path spread with a margin and well below what a 1 % change of a friction
coefficient, of a controller gain or of the learning rate does;
``test_a_one_percent_change_fails`` checks the second half of that sentence every run.
``.ci/run`` runs the README's whole test command, these tests with it, under the two other code
paths (``python tests/test_golden.py --ci --suite``; ``--ci`` alone: this file only). The whole
command, because a test elsewhere can hold a promise only one code path keeps: until session 12
``tests/test_batched_training.py`` compared the MLP trained in a batch with its alone twin bit
for bit, true with MKL's AVX-512 kernels and false with its AVX2 ones (an AMD Zen 2's).
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

GOLDEN = Path(__file__).with_name("golden.json")

CODE_PATHS: dict[str, dict[str, str]] = {
    "native": {},
    # What an AVX2-only machine (an AMD Zen 2) runs: every library's AVX2 kernels.
    "avx2": {
        "ATEN_CPU_CAPABILITY": "avx2",
        "DNNL_MAX_CPU_ISA": "AVX2",
        "MKL_ENABLE_INSTRUCTIONS": "AVX2",
        "OPENBLAS_CORETYPE": "Zen",
        "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    },
    # The oldest paths each library still has on x86-64.
    "sse4": {
        "ATEN_CPU_CAPABILITY": "default",
        "DNNL_MAX_CPU_ISA": "SSE41",
        "MKL_ENABLE_INSTRUCTIONS": "SSE4_2",
        "OPENBLAS_CORETYPE": "Nehalem",
        "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR",
    },
}
"""CPU code paths selectable on one machine by environment variables (NumPy refuses to
disable a feature that is in its baseline, X86_V2, so SSE4.2 is its floor)."""

TOL = {
    # bit-stable pieces: relative
    "plant_rtol": 1e-12,
    "controller_rtol": 1e-12,
    "forward_rtol": 1e-5,
    # a demonstration
    "demo_pen_rms_m": 10e-6,
    "demo_theta_mean_rad": 0.05e-3,
    "demo_force_rms_n": 5e-3,
    "demo_ink_samples": 2,
    # a short training: losses and the update of the weights, relative
    "val_loss_rtol": 1e-6,
    "update_rel": 1e-4,
    # an autonomous run (both readings)
    "run_pen_rms_m": 20e-6,
    "run_command_rms": 1e-4,
}
"""Tolerances; see the module docstring for the measurements behind each."""

DEMO_EVERY = 10  # demonstration rows kept (of 3118)
RUN_EVERY = 5  # autonomous-run rows kept (of 500)


def _sample(a, n: int = 16) -> list:
    a = np.asarray(a, dtype=np.float64).reshape(-1)
    return a[np.linspace(0, len(a) - 1, n).astype(int)].tolist()


def _rows(a, every: int) -> list:
    return np.asarray(a, dtype=np.float64)[::every].tolist()


# ------------------------------------------------------------------ fingerprints


def plant_fingerprint(robot=None) -> dict:
    """q, v of the arm under a fixed (state-independent) torque for 1 s, no encoders."""
    from efb_pin.dynamics import Plant, load_crane_x7

    robot = robot or load_crane_x7()
    plant = Plant(robot, None, quantize=False, seed=0)
    g0 = plant.gravity()
    q, v = [], []
    for k in range(500):
        t = k * plant.dt
        plant.step(g0 + 0.4 * np.sin(np.arange(7) * 0.7 + 6.0 * t))
        q.append(np.array(plant.q))
        v.append(np.array(plant.v))
    return {"q": _rows(q, 25), "v": _rows(v, 25)}


def controller_fingerprint(robot=None, gains=None) -> dict:
    """Ten ticks of one hybrid controller (sense, then command) on fixed inputs."""
    from efb_pin.control.hybrid import HybridController
    from efb_pin.dynamics import load_crane_x7
    from efb_pin.presets import CRANE_X7_RIG

    robot = robot or load_crane_x7()
    gains = gains or CRANE_X7_RIG
    q0 = np.array(robot.reference_pose)
    ctl = HybridController(robot, gains, q0)
    j = np.arange(7)
    out = []
    for k in range(10):
        theta = q0 + 1e-3 * np.sin(j + 0.3 * k)
        s = ctl.sense(theta)
        tau_ref = ctl.command(q0 + 2e-3 * np.cos(j - 0.2 * k), 0.01 * np.sin(j + k),
                              0.1 * np.cos(j + 0.5 * k))
        out.append(np.concatenate([s.omega, s.tau, tau_ref]))
    return {"omega_tau_tauref": _rows(out, 1)}


def forward_fingerprint() -> dict:
    """One forward pass of each network at seeded weights on a seeded input (float32)."""
    from efb_pin.learning import make_model

    out = {}
    for kind, shape in (("mlp", (64, 54)), ("lstm", (2, 30, 54))):
        torch.manual_seed(3)
        net = make_model(kind, 54).eval()
        x = torch.randn(*shape, generator=torch.Generator().manual_seed(4))
        with torch.no_grad():
            y, _ = net(x)
        out[kind] = _sample(y.numpy(), 64)
    return out


def demonstration_fingerprint(robot=None, gains=None) -> dict:
    """A bilateral demonstration of 'L' (6.2 s): every 10th row of its meaningful signals."""
    from efb_pin.collect import CollectionSetup, record_demonstration
    from efb_pin.presets import CRANE_X7_RIG

    setup = CollectionSetup(gains=gains or CRANE_X7_RIG)
    d = record_demonstration("L", seed=3, index=1, setup=setup, robot=robot)
    return {"length": len(d), "pen_xy": _rows(d.pen_xy, DEMO_EVERY),
            "follower_theta": _rows(d.follower.theta, DEMO_EVERY),
            "board_force": _rows(d.board_force, DEMO_EVERY),
            "ink": d.ink.astype(int).tolist()}


def training_fingerprint(kind: str, lr_scale: float = 1.0) -> dict:
    """Three epochs on synthetic data: the losses and a sample of the weights' update."""
    sys.path.insert(0, str(Path(__file__).parent))
    from synthetic import make_demo

    from efb_pin.learning import Recipe, make_model, train_lower_layer

    demos = [make_demo(i, T=300) for i in range(4)]
    recipe = Recipe(epochs=3, lr=Recipe().lr * lr_scale)
    res = train_lower_layer(demos[:3], demos[3:], kind, "theta,dtheta,tau", recipe,
                            seed=5, progress=False, threads=1)
    torch.manual_seed(5)  # the training's own initialisation (train.py seeds, then builds)
    init = make_model(kind, res.config["d_in"], res.config["d_out"]).state_dict()
    update = {k: _sample((v - init[k]).detach().numpy(), 24)
              for k, v in res.model.state_dict().items()}
    return {"val_loss": res.history["val_loss"], "train_loss": res.history["train_loss"],
            "update": update}


def run_fingerprint(robot=None, gains=None) -> dict:
    """1 s of autonomous writing of 'A' by an untrained MLP with error feedback."""
    from efb_pin.collect import record_demonstration
    from efb_pin.hierarchy.runtime import run_autonomous
    from efb_pin.run_settings import RunSettings
    from efb_pin.learning import LowerLayer, Recipe, fit_normalizer, make_model
    from efb_pin.recording import ArmRecord

    demo = record_demonstration("A", seed=0, index=0)
    T = 500

    def arm(a):
        return ArmRecord(a.theta[:T], a.omega[:T], a.tau[:T], a.tau_ref[:T])

    upper = dataclasses.replace(demo, leader=arm(demo.leader), follower=arm(demo.follower),
                                board_force=demo.board_force[:T], pen_tip=demo.pen_tip[:T],
                                pen_xy=demo.pen_xy[:T], ink=demo.ink[:T])
    torch.manual_seed(0)
    lower = LowerLayer(make_model("mlp", 36), fit_normalizer([demo]), "theta,dtheta,tau",
                       {"recipe": Recipe().to_dict()})
    out = {}
    for mode in ("previous", "two_pass"):
        run = run_autonomous(lower, upper, RunSettings(reading=mode), seed=7,
                             robot=robot, gains=gains)
        out[mode] = {"length": len(run.theta), "pen_xy": _rows(run.pen_xy, RUN_EVERY),
                     "command": _rows(run.command, RUN_EVERY)}
    return out


def fingerprints() -> dict:
    from efb_pin.hierarchy.runtime import RUNTIME_VERSION
    from efb_pin.learning.train import TRAINING_VERSION

    return {"training_version": TRAINING_VERSION, "runtime_version": RUNTIME_VERSION,
            "plant": plant_fingerprint(), "controller": controller_fingerprint(),
            "forward": forward_fingerprint(), "demonstration": demonstration_fingerprint(),
            "training_mlp": training_fingerprint("mlp"),
            "training_lstm": training_fingerprint("lstm"), "run": run_fingerprint()}


# ------------------------------------------------------------------ what a deviation means


def _rel(got, want) -> float:
    """Largest |got − want| over the largest |want| (one scale for the whole array)."""
    got, want = np.asarray(got, float), np.asarray(want, float)
    if got.shape != want.shape:
        return np.inf
    return float(np.max(np.abs(got - want)) / max(np.max(np.abs(want)), 1e-300))


def _rms_distance(got, want) -> float:
    """RMS over rows of the Euclidean distance between two (N, d) arrays (inf if N differs)."""
    got, want = np.asarray(got, float), np.asarray(want, float)
    if got.shape != want.shape:
        return np.inf
    return float(np.sqrt(np.mean(np.sum((got - want) ** 2, axis=-1))))


def deviations(got: dict, want: dict) -> dict:
    """Every pinned quantity's deviation from the golden one, named like :data:`TOL`."""
    d = {"plant_rtol": max(_rel(got["plant"][k], want["plant"][k]) for k in ("q", "v")),
         "controller_rtol": _rel(got["controller"]["omega_tau_tauref"],
                                 want["controller"]["omega_tau_tauref"]),
         "forward_rtol": max(_rel(got["forward"][k], want["forward"][k]) for k in ("mlp", "lstm"))}
    gd, wd = got["demonstration"], want["demonstration"]
    same = gd["length"] == wd["length"]
    d["demo_pen_rms_m"] = _rms_distance(gd["pen_xy"], wd["pen_xy"])
    d["demo_theta_mean_rad"] = (float(np.mean(np.abs(np.subtract(gd["follower_theta"],
                                                                  wd["follower_theta"]))))
                                if same else np.inf)
    d["demo_force_rms_n"] = _rms_distance(gd["board_force"], wd["board_force"])
    d["demo_ink_samples"] = (int(np.sum(np.array(gd["ink"]) != np.array(wd["ink"])))
                             if same else np.inf)
    val, upd = [], []
    for kind in ("mlp", "lstm"):
        g, w = got[f"training_{kind}"], want[f"training_{kind}"]
        val.append(_rel(g["val_loss"], w["val_loss"]))
        val.append(_rel(g["train_loss"], w["train_loss"]))
        for k in w["update"]:
            gu, wu = np.asarray(g["update"].get(k, []), float), np.asarray(w["update"][k], float)
            upd.append(np.inf if gu.shape != wu.shape
                       else float(np.linalg.norm(gu - wu) / max(np.linalg.norm(wu), 1e-300)))
    d["val_loss_rtol"], d["update_rel"] = max(val), max(upd)
    pen, cmd = [], []
    for mode in ("previous", "two_pass"):
        g, w = got["run"][mode], want["run"][mode]
        pen.append(_rms_distance(g["pen_xy"], w["pen_xy"]))
        cmd.append(float(np.sqrt(np.mean(np.subtract(g["command"], w["command"]) ** 2)))
                   if g["length"] == w["length"] else np.inf)
    d["run_pen_rms_m"], d["run_command_rms"] = max(pen), max(cmd)
    return d


def _check(dev: dict, keys) -> None:
    bad = {k: (dev[k], TOL[k]) for k in keys if not dev[k] <= TOL[k]}
    assert not bad, "beyond the golden tolerances (deviation, tolerance): " + ", ".join(
        f"{k}={v:.3g} > {t:.3g}" for k, (v, t) in bad.items())


# ------------------------------------------------------------------ tests


@pytest.fixture(scope="module")
def golden() -> dict:
    return json.loads(GOLDEN.read_text())


def _dev(golden: dict, **got) -> dict:
    """Deviations of the pieces in ``got``; the others are compared with themselves (0)."""
    return deviations({**golden, **got}, golden)


def test_versions_are_the_golden_ones(golden):
    from efb_pin.hierarchy.runtime import RUNTIME_VERSION
    from efb_pin.learning.train import TRAINING_VERSION

    assert (golden["training_version"], golden["runtime_version"]) == (
        TRAINING_VERSION, RUNTIME_VERSION)


def test_bit_stable_pieces_are_unchanged(golden):
    dev = _dev(golden, plant=plant_fingerprint(), controller=controller_fingerprint(),
               forward=forward_fingerprint())
    _check(dev, ("plant_rtol", "controller_rtol", "forward_rtol"))


def test_demonstration_is_unchanged(golden):
    dev = _dev(golden, demonstration=demonstration_fingerprint())
    _check(dev, ("demo_pen_rms_m", "demo_theta_mean_rad", "demo_force_rms_n", "demo_ink_samples"))


def test_training_is_unchanged(golden):
    dev = _dev(golden, training_mlp=training_fingerprint("mlp"),
               training_lstm=training_fingerprint("lstm"))
    _check(dev, ("val_loss_rtol", "update_rel"))


def test_autonomous_run_is_unchanged(golden):
    _check(_dev(golden, run=run_fingerprint()), ("run_pen_rms_m", "run_command_rms"))


def _one_percent(what: str):
    """The robot, gains and learning-rate scale with one coefficient changed by 1 %."""
    from efb_pin.dynamics import load_crane_x7
    from efb_pin.presets import CRANE_X7_RIG

    robot, gains, lr = load_crane_x7(), CRANE_X7_RIG, 1.0
    if what == "friction":  # the viscous coefficient D of every joint
        robot = dataclasses.replace(robot, viscous=robot.viscous * 1.01)
    elif what == "gain":  # the position gain Kp of every joint
        gains = dataclasses.replace(CRANE_X7_RIG, kp=np.asarray(CRANE_X7_RIG.kp) * 1.01)
    else:
        lr = 1.01
    return robot, gains, lr


@pytest.mark.parametrize("what", ["friction", "gain", "lr"])
def test_a_one_percent_change_fails(golden, what):
    """The tolerances are not so wide that a real change of behaviour passes."""
    robot, gains, lr = _one_percent(what)
    if what == "lr":
        dev = _dev(golden, training_mlp=training_fingerprint("mlp", lr),
                   training_lstm=training_fingerprint("lstm", lr))
        keys = ("val_loss_rtol", "update_rel")
    else:
        dev = _dev(golden, demonstration=demonstration_fingerprint(robot, gains),
                   run=run_fingerprint(robot, gains),
                   controller=controller_fingerprint(robot, gains))
        keys = ("demo_pen_rms_m", "demo_theta_mean_rad", "demo_force_rms_n", "run_pen_rms_m")
        if what == "gain":
            keys += ("controller_rtol",)
    for k in keys:  # each closed-loop test on its own must catch it
        assert dev[k] > TOL[k], f"a 1 % change of {what} passes the golden check {k}: {dev[k]:.3g}"


# ------------------------------------------------------------------ command line


def _measure() -> None:
    """Rerun every fingerprint under each code path; print the deviations from golden.json."""
    golden = json.loads(GOLDEN.read_text())
    rows = {}
    for name, env in CODE_PATHS.items():
        out = subprocess.run([sys.executable, __file__, "--print"], check=True, text=True,
                             capture_output=True, env={**os.environ, **env}).stdout
        rows[name] = deviations(json.loads(out.splitlines()[-1]), golden)
    print(json.dumps({"tolerance": TOL, **rows}, indent=1))


def _ci(suite: bool = False) -> int:
    """Run this file's tests (``suite``: the README's whole test command, ``python -m
    pytest``, of which they are a part) under every selected code path but the native one
    (the native run is the README's test command itself); exit status 1 if any fails."""
    what = "the README's test command" if suite else "golden tests"
    args = ([] if suite else ["-p", "no:xdist", "-q", __file__])
    failed = []
    for name, env in CODE_PATHS.items():
        if not env:
            continue
        print(f"{what} under the {name} code path: "
              + " ".join(f"{k}={v!r}" for k, v in env.items()), flush=True)
        r = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *args],
                           env={**os.environ, **env}, cwd=Path(__file__).parents[1])
        if r.returncode:
            failed.append(name)
    print(f"{what}: " + (f"FAILED under {', '.join(failed)}" if failed
                         else f"passed under {', '.join(n for n in CODE_PATHS if n != 'native')}"))
    return 1 if failed else 0


if __name__ == "__main__":
    if "--ci" in sys.argv:
        sys.exit(_ci(suite="--suite" in sys.argv))
    if "--write" in sys.argv:
        GOLDEN.write_text(json.dumps(fingerprints(), indent=1) + "\n")
        print(f"wrote {GOLDEN}")
    elif "--print" in sys.argv:
        print(json.dumps(fingerprints()))
    elif "--measure" in sys.argv:
        _measure()
