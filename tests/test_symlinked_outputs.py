"""Outputs through symbolic links (issue 23, case 3): the link is followed, the folder or
file it names is replaced whole, the link stays; a link into nowhere is refused first."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from synthetic import make_demo  # noqa: E402

from efb_pin._io import check_output_dir, staged_dir  # noqa: E402
from efb_pin.errors import InvalidInput  # noqa: E402
from efb_pin.recording import load_demonstrations, save_demonstrations  # noqa: E402

NAMES = ("metrics.json", "trials.csv")


def _write(link: Path, text: str) -> None:
    with staged_dir(link, True, NAMES) as tmp:
        (tmp / "metrics.json").write_text(text)


def test_a_symlinked_folder_is_replaced_through_the_link_twice(tmp_path):
    real, link = tmp_path / "real", tmp_path / "r"
    real.mkdir()
    link.symlink_to(real)
    for text in ("first", "second"):  # the second time exchanges with the first
        _write(link, text)
        assert link.is_symlink() and os.readlink(link) == str(real)
        assert (real / "metrics.json").read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r", "real"]  # no .partial, no .old


def test_a_dangling_folder_link_is_written_through_or_refused_first(tmp_path):
    link = tmp_path / "r"
    link.symlink_to(tmp_path / "made")
    _write(link, "x")
    assert (tmp_path / "made" / "metrics.json").read_text() == "x" and link.is_symlink()
    nowhere = tmp_path / "n"
    nowhere.symlink_to(tmp_path / "no" / "such" / "folder")
    with pytest.raises(InvalidInput, match="symbolic link"):
        check_output_dir(nowhere, True, NAMES)


def test_a_symlinked_file_is_replaced_through_the_link(tmp_path):
    real, link = tmp_path / "real.h5", tmp_path / "d.h5"
    save_demonstrations(real, [make_demo(0, T=40)])
    link.symlink_to(real)
    save_demonstrations(link, [make_demo(1, T=40)], overwrite=True)
    assert link.is_symlink()
    (d,) = load_demonstrations(real)
    np.testing.assert_array_equal(d.follower.theta, make_demo(1, T=40).follower.theta)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.h5", "real.h5"]
