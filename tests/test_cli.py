"""The efb-pin command line, end to end on a tiny case: collect, train, run."""

import json

import pytest

from efb_pin.cli import main
from efb_pin.recording import load_demonstrations


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("cli")


def test_collect_train_run(workdir, capsys):
    data = workdir / "one.h5"
    assert main(["collect", "--char", "1", "--demos", "2", "--seed", "0", "--out", str(data)]) == 0
    demos = load_demonstrations(data)
    assert [d.character for d in demos] == ["1", "1"]
    assert demos[0].meta["index"] == 0 and demos[1].meta["index"] == 1

    # never overwritten without --overwrite
    assert main(["collect", "--char", "1", "--demos", "1", "--out", str(data)]) == 2
    assert "exists" in capsys.readouterr().err

    run_dir = workdir / "run"
    args = ["train", "--data", str(data), "--model", "mlp", "--upper", "theta", "--epochs", "2",
            "--n-train", "1", "--n-val", "1", "--out", str(run_dir)]
    assert main(args) == 0
    for name in ("best.safetensors", "best.json", "last.safetensors", "last.json", "loss.png"):
        assert (run_dir / name).exists(), name

    out = workdir / "res"
    args = ["run", "--checkpoint", str(run_dir), "--char", "1", "--trials", "1",
            "--upper-data", str(data), "--out", str(out)]
    assert main(args) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["settings"]["feedback"] is True
    assert metrics["settings"]["feedback_mode"] == "previous"
    assert metrics["summary"]["n_trials"] == 1
    assert 0.0 <= metrics["summary"]["iou_2mm"]["mean"] <= 1.0
    assert (out / "trials.csv").read_text().splitlines()[0].startswith("seed,iou_2mm")
    assert (out / "drawing.png").stat().st_size > 1000

    # the same output folder again: refused, the first results stay
    assert main(args + ["--no-feedback"]) == 2
    assert json.loads((out / "metrics.json").read_text())["settings"]["feedback"] is True
