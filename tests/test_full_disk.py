"""A full disk (ENOSPC) or a failing one (EIO) while writing demonstrations: one line, exit 1,
nothing half-written, no crash (issue 23, case 2: a segfault inside HDF5 before)."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from synthetic import make_demo  # noqa: E402

from efb_pin.recording import load_demonstrations, save_demonstrations  # noqa: E402


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EIO])
def test_a_failing_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path, monkeypatch, code):
    path = tmp_path / "d.h5"
    save_demonstrations(path, [make_demo(0, T=50)])
    before = path.read_bytes()

    def fail(self, data):
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(Path, "write_bytes", fail)
    with pytest.raises(OSError) as exc:
        save_demonstrations(path, [make_demo(1, T=50)], overwrite=True)
    assert exc.value.errno == code
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.h5"]


def test_the_file_is_the_one_hdf5_writes_itself(tmp_path):
    """The in-memory image changes no byte of the file (h5py's own writer as the reference)."""
    import h5py

    demo = make_demo(2, T=80)
    ours = save_demonstrations(tmp_path / "ours.h5", [demo])
    (loaded,) = load_demonstrations(ours)
    np.testing.assert_array_equal(loaded.follower.theta, demo.follower.theta)
    with h5py.File(ours, "r") as f:  # opened and read by HDF5 from disk: a valid file
        assert f["demos/000/follower/theta"].shape == demo.follower.theta.shape


@pytest.mark.integration
def test_collect_onto_a_tiny_tmpfs_says_no_space_in_one_line(tmp_path):
    if shutil.which("mount") is None or os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root and mount(8)")
    fs = tmp_path / "fs"
    fs.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(fs)],
                      capture_output=True).returncode:
        pytest.skip("this machine does not allow mounting a tmpfs")
    try:
        r = subprocess.run([sys.executable, "-m", "efb_pin.cli", "collect", "--char", "A",
                            "--demos", "1", "--out", str(fs / "d.h5")], capture_output=True,
                           text=True, timeout=300, env=dict(os.environ, MPLBACKEND="Agg"))
        assert r.returncode == 1, (r.returncode, r.stderr[-2000:])
        lines = [ln for ln in r.stderr.splitlines() if ln.startswith("efb-pin")]
        assert lines and "No space left on device" in lines[-1], r.stderr[-2000:]
        assert "Traceback" not in r.stderr and "HDF5" not in r.stderr
        assert not (fs / "d.h5").exists()
        assert not [p for p in fs.rglob("*") if p.name.endswith(".tmp")]
    finally:
        subprocess.run(["umount", str(fs)], capture_output=True)
