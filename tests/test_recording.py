"""Demonstration records and their HDF5 store."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from efb_pin.errors import FileExistsRefused, InvalidInput
from efb_pin.recording import (
    ArmRecord,
    Demonstration,
    load_attrs,
    load_demonstrations,
    save_demonstrations,
)


def make_demo(seed: int = 0, T: int = 600, character: str = "A") -> Demonstration:
    """A small synthetic demonstration: smooth sinusoids on every joint, 2 ms samples."""
    rng = np.random.default_rng(seed)
    t = np.arange(T)[:, None] * 0.002
    w = 2 * np.pi * np.linspace(0.8, 2.0, 7)[None, :]
    ph = rng.uniform(0, 2 * np.pi, (1, 7))
    amp = rng.uniform(0.2, 0.5, (1, 7))
    theta = amp * np.sin(w * t + ph)
    omega = amp * w * np.cos(w * t + ph)
    tau = 0.3 * np.sin(w * t + ph + 0.5)

    def arm(scale: float) -> ArmRecord:
        return ArmRecord(
            theta=scale * theta, omega=scale * omega, tau=scale * tau, tau_ref=-scale * tau
        )

    return Demonstration(
        character=character,
        seed=seed,
        dt=0.002,
        leader=arm(1.02),
        follower=arm(1.0),
        board_force=rng.normal(size=(T, 3)),
        pen_tip=rng.normal(size=(T, 3)),
        pen_xy=rng.normal(size=(T, 2)),
        ink=rng.random(T) > 0.5,
        meta={"kp": [1.0, 2.0], "note": "synthetic", "variation": {"speed": 1.1}},
    )


def assert_same_demo(a: Demonstration, b: Demonstration) -> None:
    assert (a.character, a.seed, a.dt, a.meta) == (b.character, b.seed, b.dt, b.meta)
    for arm in ("leader", "follower"):
        for name in ("theta", "omega", "tau", "tau_ref"):
            x, y = getattr(getattr(a, arm), name), getattr(getattr(b, arm), name)
            assert x.dtype == y.dtype and np.array_equal(x, y)
    for name in ("board_force", "pen_tip", "pen_xy", "ink"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and np.array_equal(x, y)


def test_round_trip_is_exact(tmp_path):
    demos = [make_demo(0), make_demo(1, T=321, character="B")]
    path = tmp_path / "demos.h5"
    save_demonstrations(path, demos, attrs={"operator": "sim", "gains": {"kp": [1, 2]}, "n": 3})
    back = load_demonstrations(path)
    assert len(back) == 2
    for a, b in zip(demos, back):
        assert_same_demo(a, b)
    assert back[1].ink.dtype == bool and len(back[1]) == 321
    attrs = load_attrs(path)
    assert attrs["format"] == "efb_pin.demonstrations" and attrs["schema_version"] == 1
    assert attrs["operator"] == "sim" and attrs["gains"] == {"kp": [1, 2]} and attrs["n"] == 3
    with h5py.File(path, "r") as f:
        assert sorted(f["demos"]) == ["000", "001"]
        assert f["demos/000/leader/theta"].shape == (600, 7)


def test_refuses_overwrite(tmp_path):
    path = tmp_path / "demos.h5"
    save_demonstrations(path, [make_demo(0)])
    with pytest.raises(FileExistsRefused):
        save_demonstrations(path, [make_demo(1)])
    assert load_demonstrations(path)[0].seed == 0
    save_demonstrations(path, [make_demo(1)], overwrite=True)
    assert load_demonstrations(path)[0].seed == 1


def test_failed_write_leaves_old_file(tmp_path):
    path = tmp_path / "demos.h5"
    save_demonstrations(path, [make_demo(0)])
    bad = make_demo(2)
    object.__setattr__(bad, "meta", {"not_json": object()})  # fails while the file is being written
    with pytest.raises(InvalidInput, match="meta"):
        save_demonstrations(path, [make_demo(1), bad], overwrite=True)
    back = load_demonstrations(path)
    assert len(back) == 1
    assert_same_demo(back[0], make_demo(0))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demos.h5"]  # no temp file left


def test_bad_files_name_the_path(tmp_path):
    missing = tmp_path / "nope.h5"
    with pytest.raises(InvalidInput, match="does not exist"):
        load_demonstrations(missing)
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"this is not hdf5" * 100)
    with pytest.raises(InvalidInput, match="not an HDF5") as e:
        load_demonstrations(junk)
    assert str(junk) in str(e.value)
    good = tmp_path / "good.h5"
    save_demonstrations(good, [make_demo(0, T=3000)])
    data = good.read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InvalidInput) as e:
        load_demonstrations(cut)
    assert str(cut) in str(e.value)
    for name, fmt, version, match in (
        ("other.h5", "someone.else", 1, "someone.else"),
        ("newer.h5", "efb_pin.demonstrations", 2, "schema_version=2"),
    ):
        path = tmp_path / name
        with h5py.File(path, "w") as f:
            f.attrs["format"] = fmt
            f.attrs["schema_version"] = version
        with pytest.raises(InvalidInput, match=match) as e:
            load_demonstrations(path)
        assert str(path) in str(e.value)


def test_validation_and_read_only():
    d = make_demo(0, T=50)
    assert len(d) == 50 and d.time.shape == (50,) and d.time[-1] == pytest.approx(49 * 0.002)
    with pytest.raises(ValueError):
        d.follower.theta[0, 0] = 1.0
    good = d.follower
    with pytest.raises(InvalidInput, match=r"omega must have shape \(50, 7\), got \(50, 6\)"):
        ArmRecord(good.theta, good.omega[:, :6], good.tau, good.tau_ref)
    nan = good.tau.copy()
    nan[3, 2] = np.nan
    with pytest.raises(InvalidInput, match=r"tau contains a non-finite value at index \[3, 2\]"):
        ArmRecord(good.theta, good.omega, nan, good.tau_ref)
    kwargs = {
        "character": "A",
        "seed": 0,
        "dt": 0.002,
        "leader": d.leader,
        "follower": d.follower,
        "board_force": d.board_force,
        "pen_tip": d.pen_tip,
        "pen_xy": d.pen_xy,
        "ink": d.ink,
    }
    with pytest.raises(InvalidInput, match="ink must be a bool"):
        Demonstration(**{**kwargs, "ink": d.ink.astype(float)})
    with pytest.raises(InvalidInput, match="pen_xy must have shape"):
        Demonstration(**{**kwargs, "pen_xy": d.pen_tip})
    with pytest.raises(InvalidInput, match="dt must be a positive"):
        Demonstration(**{**kwargs, "dt": 0.0})
    short = make_demo(1, T=40).leader
    with pytest.raises(InvalidInput, match="leader has T=40"):
        Demonstration(**{**kwargs, "leader": short})
    with pytest.raises(InvalidInput, match="reserved"):
        save_demonstrations("unused.h5", [d], attrs={"format": "x"})
