"""What produced a result: software versions and the CPU code path (issue 16)."""

from __future__ import annotations

import json

import pytest

import efb_pin._version as version
from efb_pin._version import CODE_PATH_ENV, machine_info, software_versions


@pytest.fixture
def fresh(monkeypatch):
    """machine_info() worked out anew (it is cached per process), and again after the test
    so that no other test sees this one's environment."""
    for name in CODE_PATH_ENV:
        monkeypatch.delenv(name, raising=False)
    version._machine_info.cache_clear()
    yield
    version._machine_info.cache_clear()


def test_machine_info_is_json_and_has_the_probes_every_cpu_has(fresh):
    info = machine_info()
    assert json.loads(json.dumps(info)) == info
    assert isinstance(info["cpu_model"], str) and info["cpu_model"]
    assert isinstance(info["arch"], str) and info["arch"]
    assert isinstance(info["logical_cpus"], int) and info["logical_cpus"] >= 1
    import torch

    assert info["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert info["env"] == {}


def test_machine_info_is_stored_with_the_software_versions(fresh):
    versions = software_versions()
    assert versions["machine"] == machine_info()
    assert {"efb_pin", "pinocchio", "numpy", "python"} <= set(versions)


def test_machine_info_is_worked_out_once_and_handed_out_as_copies(fresh, monkeypatch):
    calls = []
    real = version._cpu_model
    monkeypatch.setattr(version, "_cpu_model", lambda: calls.append(1) or real())
    a = machine_info()
    a["env"]["changed"] = "by a caller"
    b = machine_info()
    assert calls == [1] and b["env"] == {}


def test_code_path_variables_are_recorded(fresh, monkeypatch):
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Haswell")
    monkeypatch.setenv("ATEN_CPU_CAPABILITY", "default")
    env = machine_info()["env"]
    assert env == {"ATEN_CPU_CAPABILITY": "default", "OPENBLAS_CORETYPE": "Haswell"}


def test_a_failing_probe_is_left_out_not_raised(fresh, monkeypatch):
    def broken():
        raise RuntimeError("no such thing on this machine")

    monkeypatch.setattr(version, "_numpy_info", broken)
    monkeypatch.setattr(version, "_cpu_model", broken)
    monkeypatch.setattr(version.os, "cpu_count", broken)
    info = machine_info()
    assert not any(k.startswith("numpy_") for k in info)
    assert info["cpu_model"] == "unknown"
    assert "logical_cpus" not in info
    assert "torch_cpu_capability" in info  # the other probes still answer


def test_torch_probes_that_fail_are_left_out(fresh, monkeypatch):
    import torch

    def broken():
        raise RuntimeError("an older torch")

    monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability", broken)
    monkeypatch.setattr(torch.backends.mkl, "is_available", broken)
    info = machine_info()
    assert "torch_cpu_capability" not in info and "torch_mkl" not in info
    assert "arch" in info


def test_without_torch_the_torch_keys_are_left_out(fresh, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_torch(name, *a, **k):
        if name == "torch" or name.startswith("torch."):
            raise ImportError("No module named 'torch'")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_torch)
    info = machine_info()
    assert not any(k.startswith("torch_") for k in info)
    assert {"cpu_model", "arch", "env"} <= set(info)


def test_the_openblas_core_is_the_running_one():
    """OpenBLAS picks its kernels when it loads (OPENBLAS_CORETYPE forces a core): a fresh
    process with a forced core must record that core, not the build machine's."""
    import os
    import platform
    import subprocess
    import sys

    import numpy as np

    blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
    if "openblas" not in blas.get("name", "").lower() or platform.machine() != "x86_64":
        pytest.skip(f"NumPy's BLAS is {blas.get('name')!r} on {platform.machine()}")
    if version._probe(version._openblas_core) is None:
        pytest.skip("the loaded OpenBLAS cannot be asked here (no /proc/self/maps?)")
    code = "import numpy; from efb_pin._version import _openblas_core; print(_openblas_core())"
    # Nehalem (SSE4.2): a core every x86-64 CPU of the last fifteen years can run
    env = {**os.environ, "OPENBLAS_CORETYPE": "Nehalem"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, timeout=120)
    assert out.stdout.strip() == "Nehalem"


def test_a_checkpoint_stores_the_machine_beside_its_identity(tmp_path):
    """The sidecar may carry the machine (it is shown to a reader), but a run's identity
    and its weights file must not depend on it: the same training on two machines keeps
    one ``run_id``, and equal weights stay byte-identical files."""
    import torch

    from efb_pin.learning.checkpoint import run_identity, save_checkpoint
    from efb_pin.learning.models import make_model

    torch.manual_seed(0)
    net = make_model("mlp", 24)
    side = {"format": "efb_pin.lower_layer", "model": "mlp", "upper": "theta", "epoch": 1}
    here = {**side, "machine": machine_info()}
    there = {**side, "machine": {"cpu_model": "another CPU", "torch_cpu_capability": "AVX2"}}
    assert run_identity(here) == run_identity(there) == run_identity(side)
    save_checkpoint(tmp_path / "here.safetensors", net, here)
    save_checkpoint(tmp_path / "there.safetensors", net, there)
    weights = {(tmp_path / f"{n}.safetensors").read_bytes() for n in ("here", "there")}
    assert len(weights) == 1
    stored = json.loads((tmp_path / "there.json").read_text())
    assert stored["machine"]["cpu_model"] == "another CPU"


def test_code_path_names_what_decides_the_kernels():
    from efb_pin._version import code_path

    assert code_path(None) == "not recorded"
    m = {"cpu_model": "AMD EPYC 7B12", "torch_cpu_capability": "AVX2", "numpy_blas_core": "Zen",
         "env": {"OPENBLAS_CORETYPE": "Zen"}}
    assert code_path(m) == "AMD EPYC 7B12; torch AVX2; OpenBLAS Zen; OPENBLAS_CORETYPE=Zen"


def test_machines_of_a_store_count_and_flag_this_machine():
    from efb_pin._version import code_path, machine_info
    from efb_pin.study.report import machines_of, machines_table

    here = machine_info()
    other = {"cpu_model": "AMD EPYC 7B12", "torch_cpu_capability": "AVX2"}
    rows = machines_of([{"machine": here}, {"machine": here}, {"machine": other}, {}])
    assert rows[0] == {"code_path": code_path(here), "evaluations": 2, "here": True}
    assert {r["code_path"]: r["here"] for r in rows[1:]} == {
        "AMD EPYC 7B12; torch AVX2": False, "not recorded": False}
    assert "AMD EPYC 7B12; torch AVX2 | 1 | no" in machines_table(rows)
