"""`efb-pin study`: the specification, the smoke preset end to end, resuming after a kill,
and the Ray executor giving the same result files as the local one."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from efb_pin.errors import InvalidInput
from efb_pin.study.runner import expand
from efb_pin.run_settings import FeedbackLaw
from efb_pin.study.spec import PRESETS, RunVariant, StudySpec, load_spec
from efb_pin.study.stats import paired_effect

ROOT = Path(__file__).resolve().parents[1]


# ----------------------------------------------------------------------------- the spec


def test_toml_spec_round_trip_and_defaults(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(
        'name = "mine"\ntrials = 2\n[[part]]\nname = "main"\nnetworks = ["mlp"]\n'
        'characters = ["A", "B"]\nseeds = [0, 3]\n[[part.run]]\nfeedback = false\n'
        '[[part.run]]\nreading = "two_pass"\ngain = 0.5\n'
    )
    spec = load_spec(path=p)
    assert spec.name == "mine" and spec.trials == 2 and spec.epochs == 1000
    (part,) = spec.parts
    assert part.networks == ("mlp",) and part.seeds == (0, 3)
    assert part.runs == (RunVariant(feedback=False), RunVariant(reading="two_pass", law=FeedbackLaw(kp=0.5)))
    again = StudySpec.from_dict({**spec.to_dict(), "parts": None} | {"part": [
        {**q, "run": q.pop("runs")} for q in spec.to_dict()["parts"]]})
    assert again == spec


@pytest.mark.parametrize(
    "text, match",
    [
        ('nme = "x"\n[[part]]\nname = "a"\n', "unknown keys \\['nme'\\]"),
        ('[[part]]\nname = "a"\nnetworks = ["gru"]\n', "networks='gru'"),
        ('[[part]]\nname = "a"\ncharacters = ["a"]\n', "characters='a'"),
        ('trials = 0\n[[part]]\nname = "a"\n', "trials=0"),
        ('[[part]]\nname = "a"\n[[part.run]]\nreading = "later"\n', "run.reading='later'"),
        ('[[part]]\nname = "a"\n[[part.run]]\ngain = "big"\n', "run.gain must be a finite number, got 'big'"),
        ('name = "x"\n', "at least one \\[\\[part\\]\\]"),
        ('[[part]]\nname = "a"\n[[part]]\nname = "a"\n', "distinct"),
        ("[[part]\n", "not valid TOML"),
    ],
)
def test_bad_specs_name_the_bad_value(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(InvalidInput, match=match):
        load_spec(path=p)


def test_presets_expand_without_duplicates():
    plan = expand(PRESETS["paper"])
    # main: 2 networks x 3 seeds; preliminary adds [theta], [theta, dtheta] for both
    # networks; the ablation adds the MLP trained on the sliding and next-step timings
    assert len(plan.trains) == 6 + 4 + 2
    assert len(plan.records) == 3 * 3
    assert len(set(plan.evals)) == len(plan.evals)
    assert len(plan.parts["main"]) == 2 * 3 * 3 * 3 * 2
    with pytest.raises(InvalidInput, match="preset='nope'"):
        load_spec("nope")


def test_paired_effect_is_paired_and_clustered():
    def doc(seed, rec, vals):
        return {"training": {"seed": seed}, "recording": rec,
                "trials": [{"seed": 1000 + i, "iou_2mm": v} for i, v in enumerate(vals)]}

    without = [doc(0, 100, [0.1, 0.2, 0.3]), doc(1, 100, [0.5, 0.5, 0.5])]
    with_ = [doc(0, 100, [0.2, 0.3, 0.4]), doc(1, 100, [0.4, 0.5, 0.6])]
    e = paired_effect(without, with_, "iou_2mm")
    assert e["mean"] == pytest.approx((0.3 + 0.0) / 6)
    assert e["helped"] == 1 and e["pairs"] == 2 and e["n"] == 6
    lo, hi = e["ci95"]
    assert lo == pytest.approx(0.0, abs=1e-12) and hi == pytest.approx(0.1)  # two clusters: 0 or 0.1
    assert paired_effect(without, with_, "iou_2mm") == e  # seeded: the same interval again


# ----------------------------------------------------------------------------- end to end
# Three smoke studies in subprocesses, each on every core: -m integration (.ci/run runs them).


def _study(store: Path, out: Path, *extra: str, **kw) -> subprocess.Popen:
    env = {**os.environ, "EFB_PIN_CACHE": str(store), "MPLBACKEND": "Agg"}
    return subprocess.Popen(
        [sys.executable, "-m", "efb_pin.cli", "study", "--preset", "smoke", "--out", str(out),
         "--quiet", *extra],
        env=env, cwd=kw.get("cwd", store.parent), start_new_session=True,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _finish(proc: subprocess.Popen, timeout: float = 600) -> str:
    out, _ = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, out
    return out


def _result_files(out: Path) -> dict[str, bytes]:
    files = sorted([*(out / "results").glob("*.json"), *(out / "tables").glob("*")])
    return {f.relative_to(out).as_posix(): f.read_bytes() for f in files
            if f.name != "timings.json"}  # wall times are not results


@pytest.fixture(scope="module")
def smoke(run_once):
    """The smoke preset, run once locally (the other tests compare against it), once for the
    whole test run: the workers that run the other two tests wait for it rather than run
    their own at the same time."""

    def build(base: Path) -> None:
        t0 = time.perf_counter()
        _finish(_study(base / "store", base / "out"))
        (base / "seconds").write_text(f"{time.perf_counter() - t0}")

    base = run_once("smoke", build)
    return base / "store", base / "out", float((base / "seconds").read_text())


@pytest.mark.integration
def test_smoke_writes_every_output(smoke):
    store, out, seconds = smoke
    print(f"smoke study: {seconds:.0f} s")
    for name in ("main", "preliminary", "spec"):
        assert (out / "results" / f"{name}.json").is_file()
    main = json.loads((out / "results" / "main.json").read_text())
    evs = main["evaluations"]
    assert {(e["training"]["network"], e["character"], e["run"]["feedback"]) for e in evs} == {
        (n, c, f) for n in ("mlp", "lstm") for c in ("A", "4") for f in (False, True)}
    assert all(len(e["trials"]) == 2 for e in evs)
    md = (out / "tables" / "main.md").read_text()
    assert "feedback effect" in md and "| lstm | 4 | w/ previous g=1 |" in md
    for fig in ("drawings", "bars_iou", "bars_angular", "iou_vs_pen", "joint_traces", "loss_curves"):
        assert (out / "figures" / f"{fig}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (out / "figures" / f"{fig}.svg").stat().st_size > 0
    html = (out / "report.html").read_text()
    assert "main: mean ± std" in html and html.count("data:image/png;base64,") >= 6
    # the dry run's estimate at the start (an empty store: every task to do) beside the time
    timings = json.loads((out / "results" / "timings.json").read_text())
    est, plan = timings["estimate"], expand(PRESETS["smoke"])
    assert est["to_do"] == {"collect": len(plan.collects), "record": len(plan.records),
                            "train": len(plan.trains), "eval": len(plan.evals)}
    assert est["task_seconds"] > 0 and est["wall_seconds"] * est["workers"] == \
        pytest.approx(est["task_seconds"], abs=0.2)
    assert timings["wall_seconds"] > 0


def _seed_store(src: Path, dst: Path) -> None:
    """Copy the collected demonstrations and recordings (not what is under test here: the
    collection's own resume has tests/test_fault_injection.py) to save the suite's time."""
    import shutil

    dst.mkdir(parents=True)
    for f in src.glob("*.h5"):
        shutil.copy2(f, dst / f.name)


@pytest.mark.integration
def test_a_killed_study_resumes_without_redoing_finished_tasks(smoke, tmp_path):
    store, out_ref, _ = smoke
    store2, out2 = tmp_path / "store", tmp_path / "out"
    _seed_store(store, store2)
    proc = _study(store2, out2)
    deadline = time.time() + 300
    # kill the whole process group once the first evaluation has been stored
    while time.time() < deadline and not list((store2 / "eval").glob("*.json")):
        time.sleep(0.5)
        assert proc.poll() is None, proc.communicate()[0]
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    def finished(p: Path) -> bool:  # outputs of tasks that were complete at the kill
        if p.name.startswith(".") or p.name.endswith((".lock", "rates.json")):
            return False
        if p.parent.name.startswith("lower_"):
            last = p.parent / "last.json"
            return last.exists() and json.loads(last.read_text())["epoch"] == 3
        return True

    before = {p: p.stat().st_mtime_ns for p in store2.rglob("*") if p.is_file() and finished(p)}
    assert before
    _finish(_study(store2, out2))
    for p, mtime in before.items():
        assert p.stat().st_mtime_ns == mtime, f"{p.relative_to(store2)} was written again"
    assert _result_files(out2) == _result_files(out_ref)



def _running_in_group(pgid: int) -> list[int]:
    """Pids of the live (not zombie) processes of process group ``pgid``, from /proc. (A
    container's pid 1 may never reap an orphan: a zombie is not a running worker.)"""
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # ended while we looked
        if int(fields[2]) == pgid and fields[0] != "Z":
            pids.append(int(stat.parent.name))
    return pids


@pytest.mark.integration
def test_a_sigterm_stops_the_study_within_2_s_and_keeps_what_it_finished(smoke, tmp_path):
    """The first SIGTERM (to the main process only, as `timeout` sends it) ends the study
    within 2 s even while a training runs — its workers are ended, not awaited — and every
    task that finished stays in the store: the rerun redoes none of them. With
    --save-layers, a layer whose training finished is saved before the study ends (here:
    while another training still runs), so the stopped study keeps it."""
    store_ref, out_ref, _ = smoke
    store, out, layers = tmp_path / "store", tmp_path / "out", tmp_path / "layers"
    _seed_store(store_ref, store)
    proc = _study(store, out, "--save-layers", str(layers))
    deadline = time.time() + 300
    while time.time() < deadline and not (list((store / "eval").glob("*.json"))
                                          and list(store.glob("lower_*.partial"))
                                          and list(layers.glob("*/cell.json"))):
        time.sleep(0.2)
        assert proc.poll() is None, proc.communicate()[0]
    def whole_cells():  # a cell folder is published whole (staged, then renamed)
        return sorted(p.parent.name for p in layers.glob("*/cell.json"))

    saved_early = whole_cells()
    assert 1 <= len(saved_early) < 3 and list(store.glob("lower_*.partial")), \
        "no layer was saved while a training still ran"
    finished = {p: p.stat().st_mtime_ns for p in (store / "eval").glob("*.json")}
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=30)  # the exit itself (the output pipe may close a little later)
    seconds = time.perf_counter() - t0
    text, _ = proc.communicate(timeout=30)
    assert proc.returncode == 143, text
    assert seconds <= 2.0, f"the study took {seconds:.1f} s to stop"
    assert "terminated (SIGTERM); every task that finished is in the store" in text
    assert "Traceback" not in text
    time.sleep(1.0)
    assert _running_in_group(proc.pid) == [], "a worker of the study is still running"

    assert whole_cells() == saved_early  # (a copy the kill cut short stays .partial)
    log = _finish(_study(store, out, "--save-layers", str(layers)))
    for p, mtime in finished.items():
        assert p.stat().st_mtime_ns == mtime, f"{p.relative_to(store)} was evaluated again"
    assert _result_files(out) == _result_files(out_ref)
    assert len(whole_cells()) == 3 and f"saved {3 - len(saved_early)} lower layers" in log


@pytest.mark.integration
def test_ray_executor_gives_identical_result_files(smoke, tmp_path):
    pytest.importorskip("ray")
    store_ref, out_ref, _ = smoke
    store, out = tmp_path / "store", tmp_path / "out"
    _seed_store(store_ref, store)
    _finish(_study(store, out, "--executor", "ray", "--workers", "2"))
    assert _result_files(out) == _result_files(out_ref)


@pytest.mark.integration
def test_a_store_from_another_cpu_is_reused_and_says_so(smoke, tmp_path):
    """The decision for a store made elsewhere: reuse it (its keys hold no machine), do not
    recompute, and name the other code path in timings.json and report.html."""
    import shutil

    store_ref, out_ref, _ = smoke
    store, out = tmp_path / "store", tmp_path / "out"
    shutil.copytree(store_ref, store)
    other = {"cpu_model": "AMD EPYC 7B12", "torch_cpu_capability": "AVX2",
             "numpy_blas_core": "Zen"}
    evals = sorted((store / "eval").glob("*.json"))
    assert evals
    for i, f in enumerate(evals):  # one made before machines were recorded, the rest elsewhere
        doc = json.loads(f.read_text())
        doc.pop("machine", None)
        if i:
            doc["machine"] = other
        f.write_text(json.dumps(doc))
    mtimes = {f: f.stat().st_mtime_ns for f in store.rglob("*") if f.is_file()
              and f.suffix in (".json", ".npz", ".safetensors", ".h5") and "rates" not in f.name}
    _finish(_study(store, out))
    for f, m in mtimes.items():
        assert f.stat().st_mtime_ns == m, f"{f.relative_to(store)} was recomputed"
    assert _result_files(out) == _result_files(out_ref)
    machines = json.loads((out / "results" / "timings.json").read_text())["machines"]
    lines = {m["code_path"]: m for m in machines}
    assert lines["AMD EPYC 7B12; torch AVX2; OpenBLAS Zen"]["evaluations"] == len(evals) - 1
    assert lines["not recorded"]["evaluations"] == 1 and not lines["not recorded"]["here"]
    html = (out / "report.html").read_text()
    assert "AMD EPYC 7B12; torch AVX2; OpenBLAS Zen" in html and "not bit for bit" in html


def test_progress_survives_tasks_that_take_longer_than_estimated(capsys, tmp_path, monkeypatch):
    """The bar's total is an estimate: a study whose tasks overrun it must still close
    (tqdm drops the total once n passes it; a format spec on it raised at the very end)."""
    from efb_pin.study.runner import _Progress

    monkeypatch.setenv("EFB_PIN_CACHE", str(tmp_path / "store"))  # every task still to do
    plan = expand(PRESETS["smoke"])
    assert plan.collects and all(not t.done() for t in plan.trains)
    prog = _Progress(plan, enabled=True)
    for t in list(prog.todo):
        prog.todo[t] *= 10  # each task reports ten times its estimate
        prog.started(t)
        prog.finished(t)
    assert prog.bar.n > prog.bar.total or prog.bar.total is None
    prog.close()


def test_the_dry_runs_rates_are_the_median_of_recent_runs(tmp_path, monkeypatch):
    """rates.json keeps the last RECENT_RUNS runs' rates per task kind and the estimate is
    their median: one run measured under load (3x slower) does not move it; an older flat
    rates.json is read as one run."""
    import json as _json

    from efb_pin.study import runner

    monkeypatch.setenv("EFB_PIN_CACHE", str(tmp_path))
    (tmp_path / "rates.json").write_text(_json.dumps({"train_mlp_per_epoch": 0.2}))
    assert runner._rates()["train_mlp_per_epoch"] == 0.2
    for v in (0.21, 0.19, 0.6):  # the last one under load
        runner._update_rates({"train_mlp_per_epoch": [v, v]})
    rates = runner._rates()
    assert rates["train_mlp_per_epoch"] == pytest.approx(0.205)  # median of 0.2 .21 .19 .6
    assert rates["eval_per_trial"] == runner.DEFAULT_RATES["eval_per_trial"]
    for v in (0.3,) * runner.RECENT_RUNS:
        runner._update_rates({"train_mlp_per_epoch": [v]})
    doc = _json.loads((tmp_path / "rates.json").read_text())
    assert doc["recent"]["train_mlp_per_epoch"] == [0.3] * runner.RECENT_RUNS
    assert doc["train_mlp_per_epoch"] == pytest.approx(0.3)
    (tmp_path / "rates.json").write_text("not json")
    assert runner._rates() == runner.DEFAULT_RATES


# ----------------------------------------------------------------------------- committed layers


def _cell_names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.is_dir())


def test_a_cell_name_is_the_cells_not_its_datas():
    """A committed layer is found by its study cell (the TrainTask's fields and the training
    version), never by its data's hash, which differs in the last bits on another CPU. The
    name is pinned so that a change of the identity (which orphans every committed layer)
    cannot pass unnoticed."""
    from efb_pin.study.layers import cell_name

    plan = expand(PRESETS["paper"])
    names = [cell_name(t) for t in plan.trains]
    assert len(set(names)) == len(names) == 12
    main_mlp = next(t for t in plan.trains if t.network == "mlp" and t.seed == 0
                    and t.content == "theta,dtheta,tau" and t.timing == "paper")
    assert cell_name(main_mlp) == "mlp_theta+dtheta+tau_paper_s0_on_A_6851c5fa04"


def test_run_status_takes_a_folder_without_last_weights_only_when_marked(tmp_path):
    """A committed layer ships best.* and last.json, not last.safetensors: without its
    marker such a folder is an unfinished run; with it, finished and loadable."""
    from synthetic import make_demo

    from efb_pin.learning import Recipe, load_lower_layer, train_lower_layer
    from efb_pin.learning.checkpoint import run_status
    from efb_pin.errors import UnfinishedRun

    run = tmp_path / "run"
    train_lower_layer([make_demo(0), make_demo(1)], [make_demo(2)], recipe=Recipe(epochs=2),
                      out_dir=run, progress=False)
    assert run_status(run)["finished"]
    (run / "last.safetensors").unlink()
    status = run_status(run)
    assert not status["finished"] and "last.safetensors" in status["reason"]
    with pytest.raises(UnfinishedRun):
        load_lower_layer(run)
    for marker in ("installed.json", "cell.json"):
        (run / marker).write_text("{}")
        assert run_status(run)["finished"]
        assert load_lower_layer(run).config["epoch"] >= 1
        (run / marker).unlink()


@pytest.mark.integration
def test_committed_layers_reevaluate_a_study_without_training(smoke, tmp_path):
    """--save-layers writes one folder per cell; --layers into an EMPTY store with
    --no-train installs them (checked against the demonstrations collected here) and gives
    the very result files of the study that trained them; saving again changes nothing."""
    store_ref, out_ref, _ = smoke
    layers = tmp_path / "layers"
    _finish(_study(store_ref, tmp_path / "o1", "--no-train", "--save-layers", str(layers)))
    names = _cell_names(layers)
    assert len(names) == len(expand(PRESETS["smoke"]).trains) == 3
    for n in names:
        files = sorted(p.name for p in (layers / n).iterdir())
        assert files == sorted(["best.safetensors", "best.json", "last.json", "history.json",
                                "cell.json"])
    before = {p: p.read_bytes() for p in layers.rglob("*") if p.is_file()}
    _finish(_study(store_ref, tmp_path / "o2", "--no-train", "--save-layers", str(layers)))
    assert {p: p.read_bytes() for p in layers.rglob("*") if p.is_file()} == before

    store, out = tmp_path / "store", tmp_path / "out"
    log = _finish(_study(store, out, "--no-train", "--layers", str(layers)))
    assert "installed 3 committed lower layers" in log
    assert _result_files(out) == _result_files(out_ref)
    installed = [json.loads(p.read_text()) for p in store.glob("lower_*/installed.json")]
    assert len(installed) == 3 and all(d["match"] == "exact" for d in installed)
    timings = json.loads((out / "results" / "timings.json").read_text())
    assert sorted(d["cell"] for d in timings["installed_layers"]) == names


@pytest.mark.integration
def test_committed_layers_on_other_data_install_by_code_identity_or_statistics(smoke, tmp_path):
    """Another CPU re-collects other demonstrations (their hash differs) from the SAME code
    (the same store entries): the layer is installed as "same code", the difference of the
    training statistics recorded. If the code that makes demonstrations changed since the
    layer was trained (its cell.json names other store entries), the statistics decide: a
    1e-12 rad change installs "within tolerance", a 2 % change of the joint angles (a
    changed plant or operator) is refused with a warning and the cell stays missing."""
    import hashlib
    import shutil
    from dataclasses import replace

    import numpy as np

    from efb_pin.recording import load_demonstrations, save_demonstrations

    store_ref, _, _ = smoke
    layers = tmp_path / "layers"
    _finish(_study(store_ref, tmp_path / "o1", "--no-train", "--save-layers", str(layers)))
    other_code = tmp_path / "layers_other_code"
    shutil.copytree(layers, other_code)
    for f in other_code.glob("*/cell.json"):
        doc = json.loads(f.read_text())
        doc["demonstrations"] = ["demos_A_0000000000000000.h5"]  # made by other code
        f.write_text(json.dumps(doc))

    def store_with(scale: float, name: str) -> Path:
        store = tmp_path / name
        store.mkdir()
        for f in store_ref.glob("*.h5"):  # the demonstrations and recordings, nothing trained
            shutil.copy(f, store / f.name)
            shutil.copy(f.with_name(f.name + ".sha256"), store / (f.name + ".sha256"))
        for f in store.glob("demos_*.h5"):
            demos = []
            for d in load_demonstrations(f):
                th = np.array(d.follower.theta)
                th[1:] = th[1:] * scale + (1e-12 if scale == 1.0 else 0.0)
                demos.append(replace(d, follower=replace(d.follower, theta=th)))
            save_demonstrations(f, demos, overwrite=True)
            digest = hashlib.sha256(f.read_bytes()).hexdigest()
            f.with_name(f.name + ".sha256").write_text(digest + "\n")
        return store

    def installed(store: Path) -> list[dict]:
        return [json.loads(p.read_text()) for p in store.glob("lower_*/installed.json")]

    near = store_with(1.0, "near")
    log = _finish(_study(near, tmp_path / "out_near", "--no-train", "--layers", str(layers)))
    assert "installed 3 committed lower layers" in log
    docs = installed(near)
    assert len(docs) == 3 and all(d["match"] == "same code" for d in docs)
    assert all(0 < d["normalizer_difference"] < 1e-6 for d in docs)

    near2 = store_with(1.0, "near2")
    log = _finish(_study(near2, tmp_path / "out_near2", "--no-train", "--layers", str(other_code)))
    assert "installed 3 committed lower layers" in log
    assert all(d["match"] == "within tolerance" for d in installed(near2))

    far = store_with(1.02, "far")
    log = _finish(_study(far, tmp_path / "out_far", "--no-train", "--layers", str(other_code)))
    assert "installed" not in log and "is not used" in log and "train it again" in log
    assert "evaluations are missing" in log and not installed(far)


def test_bad_layer_folders_are_refused_before_any_work(tmp_path):
    from efb_pin.study.runner import run

    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(InvalidInput, match=r"--layers .*missing is not a folder"):
        run(PRESETS["smoke"], tmp_path / "out", layers=tmp_path / "missing")
    with pytest.raises(InvalidInput, match=r"--save-layers .*file exists and is not a folder"):
        run(PRESETS["smoke"], tmp_path / "out", save_layers=f)
    assert not (tmp_path / "out").exists()


class _InlinePool:
    """A stand-in for the study's process pool: runs nothing, records what was submitted
    in order, and finishes each task at once (a training ``seconds`` long)."""

    def __init__(self, *a, **k):
        self.order = []
        _InlinePool.last = self

    def submit(self, fn, task, store):
        from concurrent.futures import Future

        self.order.append(task)
        f = Future()
        f.set_result({"task": task, "result": {}, "seconds": 0.0})
        return f

    def shutdown(self, *a, **k):
        pass


@pytest.mark.parametrize("trainings_first", [False, True])
def test_trainings_first_starts_every_training_before_an_evaluation(tmp_path, monkeypatch,
                                                                    trainings_first):
    """The local executor's order: by default the evaluations of what is trained run before
    any training starts; with ``trainings_first`` every training (longest first) starts
    before the first evaluation, and the hook that saves layers runs after each training."""
    from efb_pin.study import runner
    from efb_pin.study.tasks import EvalTask, TrainTask

    monkeypatch.setenv("EFB_PIN_CACHE", str(tmp_path / "store"))
    monkeypatch.setattr(runner, "ProcessPoolExecutor", _InlinePool)
    plan = expand(PRESETS["smoke"])
    done_train = plan.trains[0]  # one training as if already in the store
    monkeypatch.setattr(TrainTask, "done", lambda self: self is done_train)
    monkeypatch.setattr(EvalTask, "done", lambda self: False)
    for kind in ("CollectTask", "RecordTask", "PlannedUpperTask"):
        monkeypatch.setattr(getattr(runner, kind), "done", lambda self: True)
    saves = []
    runner._run_local(plan, str(tmp_path / "store"), 1, False, True,
                      trainings_first=trainings_first, trained=lambda: saves.append(1))
    order = _InlinePool.last.order
    kinds = ["train" if isinstance(t, TrainTask) else "eval" for t in order]
    n_trains = len(plan.trains) - 1
    assert kinds.count("train") == n_trains and len(saves) == n_trains
    assert kinds.count("eval") == len(plan.evals)
    first_train = kinds.index("train")
    if trainings_first:
        assert kinds[:n_trains] == ["train"] * n_trains
        est = [runner.estimate(t, runner._rates()) for t in order[:n_trains]]
        assert est == sorted(est, reverse=True)  # longest first
    else:  # the trained cell's evaluations come before any training
        ready = [ev for ev in plan.evals if ev.train is done_train]
        assert ready and first_train == len(ready)


def test_trainings_first_is_refused_on_ray(tmp_path):
    from efb_pin.study.runner import run

    with pytest.raises(InvalidInput, match="trainings_first.*executor='ray'"):
        run(PRESETS["smoke"], tmp_path / "out", executor="ray", trainings_first=True)


def test_the_dry_run_prints_the_estimate_a_study_records_at_its_start(tmp_path, monkeypatch):
    from efb_pin.study.runner import dry_run, remaining

    monkeypatch.setenv("EFB_PIN_CACHE", str(tmp_path))  # an empty store: everything to do
    plan = expand(PRESETS["smoke"])
    r = remaining(plan)
    assert r["counts"]["train"] == [0, len(plan.trains)]
    assert r["task_seconds"] > 0 and r["wall_seconds"] == r["task_seconds"] / r["workers"]
    assert (f"~{r['task_seconds'] / 60:.1f} min of task time, ~{r['wall_seconds'] / 60:.1f} "
            f"min on {r['workers']} processes") in dry_run(plan)


# ----------------------------------------------------------------------------- bfloat16 studies


def test_a_bfloat16_study_has_its_own_trainings_and_float32_keeps_its_keys(monkeypatch):
    """``precision = "bfloat16"`` makes other trainings, not the same ones with another
    label: other store keys, other cell names, other rates; float32's documents, keys and
    cell names are what they were before the field existed."""
    import dataclasses

    from efb_pin.presets import Recipe
    from efb_pin.study import runner, store
    from efb_pin.study.layers import cell_name

    from synthetic import make_demo

    f32 = expand(PRESETS["smoke"])
    bf16 = expand(dataclasses.replace(PRESETS["smoke"], precision="bfloat16"))
    assert len(f32.trains) == len(bf16.trains)
    for a, b in zip(f32.trains, bf16.trains):
        assert "precision" not in a.describe() and b.describe()["precision"] == "bfloat16"
        assert {k: v for k, v in b.describe().items() if k != "precision"} == a.describe()
        assert "bfloat16" in b.label and "bfloat16" not in a.label
        assert cell_name(a) != cell_name(b) and "_bfloat16_" in cell_name(b)
        assert runner._train_rate(a) == f"train_{a.network}_per_epoch"
        assert runner._train_rate(b) == f"train_{b.network}_bfloat16_per_epoch"
        assert runner._train_rate(b) in runner.DEFAULT_RATES
    demos = [make_demo(s, T=300) for s in range(3)]
    key = store.training_key(demos, "mlp", "theta,dtheta,tau", Recipe(epochs=3), 0, 1, 1)
    assert key == store.training_key(demos, "mlp", "theta,dtheta,tau", Recipe(epochs=3), 0, 1,
                                     1, "float32")
    assert key != store.training_key(demos, "mlp", "theta,dtheta,tau", Recipe(epochs=3), 0, 1,
                                     1, "bfloat16")


def test_a_bfloat16_study_on_a_cpu_without_it_is_refused_before_any_work(tmp_path,
                                                                         monkeypatch):
    import dataclasses

    from efb_pin.learning import train
    from efb_pin.study.runner import run

    monkeypatch.setattr(train, "bfloat16_supported", lambda: False)
    spec = dataclasses.replace(PRESETS["smoke"], precision="bfloat16")
    with pytest.raises(InvalidInput, match="precision='bfloat16'.*float32"):
        run(spec, tmp_path / "out", store=tmp_path / "store")
    assert not (tmp_path / "store").exists() and not (tmp_path / "out").exists()
    with pytest.raises(InvalidInput, match="precision.*float16.*bfloat16"):
        dataclasses.replace(PRESETS["smoke"], precision="float16")


def test_the_study_commands_precisions_are_the_specs(capsys, tmp_path, monkeypatch):
    """``efb-pin study --precision`` offers exactly the spec's precisions, and its dry run
    in bfloat16 lists every training in bfloat16."""
    from efb_pin.cli import build_parser, main
    from efb_pin.study.spec import PRECISIONS

    monkeypatch.setenv("EFB_PIN_CACHE", str(tmp_path))
    study = next(a for a in build_parser()._subparsers._group_actions[0].choices["study"]._actions
                 if a.dest == "precision")
    assert tuple(study.choices) == PRECISIONS
    assert main(["study", "--preset", "smoke", "--precision", "bfloat16", "--dry-run"]) == 0
    trains = [line for line in capsys.readouterr().out.splitlines() if "  train " in line]
    assert trains and all(" bfloat16" in line for line in trains)


def test_the_rates_are_cpu_time_so_a_loaded_machine_does_not_inflate_them(tmp_path):
    """A task that waited for its core (here: sleeps) took longer but used no more CPU: its
    rate is its CPU time over its threads, and the wall time is kept for the stage times."""
    import time as _time
    from collections import defaultdict

    from efb_pin.study import runner

    class Waits:  # neither collect, train nor evaluation: _do just runs it
        def run(self):
            end = _time.process_time() + 0.15
            while _time.process_time() < end:
                pass
            _time.sleep(0.3)  # the core given to another process meanwhile

    res = runner._do(Waits(), str(tmp_path))
    assert res["seconds"] >= 0.45 and 0.15 <= res["cpu_seconds"] < 0.3
    plan = expand(PRESETS["smoke"])
    ev, tr = plan.evals[0], plan.trains[0]
    m = defaultdict(list)
    runner._measure(m, ev, 10.0, {}, 4.0)
    runner._measure(m, tr, 100.0, {"seconds": 90.0, "flops": 1.0}, 60.0)
    runner._measure(m, ev, 10.0, {})  # a result without CPU time: its wall time
    assert m["eval_per_trial"] == [4.0 / ev.trials, 10.0 / ev.trials]
    assert m[runner._train_rate(tr)] == [60.0 / tr.threads / tr.epochs]
    assert m["train_seconds"] == [90.0]
