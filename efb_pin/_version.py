"""The package's version, and the versions of what produced a result.

Besides the software versions, a result records the machine's *CPU code path*
(:func:`machine_info`): the same code and seeds give bit-identical results on one
machine, but another CPU can take other SIMD kernels (NumPy's dispatch, OpenBLAS's core,
torch's ATen capability, MKL and oneDNN) and round differently. Recording it lets a
reader tell a real change from a change of machine. It is stored beside results, never
hashed into a content key: a store stays valid when it moves to another machine.
"""

from __future__ import annotations

import copy
import ctypes
import functools
import os
import platform
import re

__version__ = "0.1.0"

CODE_PATH_ENV = (
    "ATEN_CPU_CAPABILITY",  # torch: caps the ATen kernels (default, avx2, avx512)
    "DNNL_MAX_CPU_ISA",  # oneDNN (torch's mkldnn): caps its instruction set
    "MKL_ENABLE_INSTRUCTIONS",  # MKL: caps its instruction set
    "MKL_CBWR",  # MKL: conditional bitwise reproducibility (a fixed code path)
    "OPENBLAS_CORETYPE",  # OpenBLAS (NumPy's BLAS): forces a core's kernels
    "NPY_DISABLE_CPU_FEATURES",  # NumPy: switches off dispatched SIMD features
)
"""Environment variables that change which CPU kernels run; recorded when set."""


def software_versions() -> dict:
    """Versions of what produced a result (stored with every recording and result), and
    under ``"machine"`` the CPU code path (:func:`machine_info`)."""
    import numpy as np
    import pinocchio as pin

    return {
        "efb_pin": __version__,
        "pinocchio": pin.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "machine": machine_info(),
    }


def machine_info() -> dict:
    """The CPU code path of this process, as a small JSON-able dict.

    Keys (a probe that fails, or that does not apply here, leaves its key out):

    * ``cpu_model`` — the CPU's model name (``/proc/cpuinfo``, else
      :func:`platform.processor`, else ``"unknown"``); ``arch`` — e.g. ``"x86_64"``;
      ``logical_cpus`` — the machine's logical CPUs (not the ones this process may use);
    * ``torch_cpu_capability`` — the ATen kernels torch dispatches to (``"AVX512"``,
      ``"AVX2"``, ``"DEFAULT"``...); ``torch_blas``, ``torch_lapack`` — its BLAS/LAPACK
      (``"mkl"``...); ``torch_mkl``, ``torch_onednn`` — their versions, or
      ``"unavailable"``;
    * ``numpy_blas`` — NumPy's BLAS, name and version; ``numpy_blas_core`` — for
      OpenBLAS, the core whose kernels it picked at load (``"SkylakeX"``, ``"Haswell"``...);
      ``numpy_simd_baseline``, ``numpy_simd_dispatch`` — the SIMD features NumPy is
      compiled for and the extra ones it dispatches to on this CPU;
    * ``env`` — the variables of :data:`CODE_PATH_ENV` that are set (may be empty).

    Worked out once per process (imports torch if it is not imported yet) and never
    raises; each call returns a fresh copy. The environment is read at that first call:
    the libraries read theirs when loaded, so a later change would not change their path.
    """
    return copy.deepcopy(_machine_info())


@functools.lru_cache(maxsize=None)
def _machine_info() -> dict:
    info: dict = {
        "cpu_model": _probe(_cpu_model) or "unknown",
        "arch": _probe(platform.machine) or "unknown",
        "logical_cpus": _probe(os.cpu_count),
    }
    for probe in (_torch_info, _numpy_info):
        info.update(_probe(probe) or {})
    info["env"] = {k: os.environ[k] for k in CODE_PATH_ENV if k in os.environ}
    return {k: v for k, v in info.items() if v is not None}


def _probe(fn):
    """``fn()``, or None when it fails: a missing probe must never cost a result."""
    try:
        return fn()
    except Exception:  # noqa: BLE001 - any failure of a probe just omits its key
        return None


def _cpu_model() -> str | None:
    """The CPU's model name, e.g. ``"Intel(R) Xeon(R) Gold 6338 CPU @ 2.00GHz"`` (None: unknown)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:  # the first core's line is enough (hundreds of cores follow)
                key, _, value = line.partition(":")
                if key.strip() == "model name" and value.strip():
                    return " ".join(value.split())
    except OSError:  # not Linux
        pass
    name = platform.processor().strip()
    return name if name and name != "unknown" else None


def _torch_info() -> dict:
    """torch's kernels: the ATen capability it dispatches to, its BLAS, MKL and oneDNN."""
    try:
        import torch
    except ImportError:  # torch is needed to train, not to simulate
        return {}
    # each probe in a lambda: an older torch without one of these attributes omits its key
    info = {"torch_cpu_capability": _probe(lambda: torch.backends.cpu.get_cpu_capability())}
    config = _probe(lambda: torch.__config__.show()) or ""
    for key in ("BLAS_INFO", "LAPACK_INFO"):  # "Build settings: BLAS_INFO=mkl, ..."
        m = re.search(rf"\b{key}=([^,\s]+)", config)
        if m:
            info[f"torch_{key.split('_')[0].lower()}"] = m.group(1)
    mkl = re.search(r"Math Kernel Library Version (\S+?)(?:-|\s)", config)
    onednn = re.search(r"MKL-DNN (v\S+)", config)
    info["torch_mkl"] = _available(lambda: torch.backends.mkl.is_available(), mkl)
    info["torch_onednn"] = _available(lambda: torch.backends.mkldnn.is_available(), onednn)
    return info


def _available(is_available, version) -> str | None:
    """A library's version if it is there, ``"unavailable"`` if not (None: unknown)."""
    there = _probe(is_available)
    if there is None:
        return None
    if not there:
        return "unavailable"
    return version.group(1) if version else "available"


def _numpy_info() -> dict:
    """NumPy's kernels: its BLAS (and OpenBLAS's core), its SIMD baseline and dispatch."""
    import numpy as np

    config = np.show_config(mode="dicts")  # returns the dict, prints nothing
    info: dict = {}
    blas = config.get("Build Dependencies", {}).get("blas", {})
    if blas.get("name"):
        info["numpy_blas"] = f"{blas['name']} {blas.get('version', '')}".strip()
        if "openblas" in blas["name"].lower():
            info["numpy_blas_core"] = _probe(_openblas_core)
    simd = config.get("SIMD Extensions", {})
    if "baseline" in simd:  # "found": the dispatch targets this CPU supports, at run time
        info["numpy_simd_baseline"] = list(simd["baseline"])
        info["numpy_simd_dispatch"] = list(simd.get("found", []))
    return info


def _openblas_core() -> str | None:
    """The core OpenBLAS chose at load (a DYNAMIC_ARCH build picks its kernels for the
    CPU it finds, or for ``OPENBLAS_CORETYPE``), asked of the loaded library itself.

    NumPy's build information names the build machine's core, not this one; threadpoolctl
    would know but is not a dependency. The library is found in ``/proc/self/maps``
    (Linux): NumPy's own copy, else the only OpenBLAS loaded.
    """
    with open("/proc/self/maps", encoding="utf-8", errors="replace") as f:
        libs = sorted({line.split(maxsplit=5)[-1].strip() for line in f
                       if "openblas" in line.lower() and "/" in line})
    ours = [p for p in libs if "numpy" in p.lower()]
    if len(ours) != 1:
        ours = libs
    if len(ours) != 1:  # none, or several and none plainly NumPy's: better no answer
        return None
    lib = ctypes.CDLL(ours[0])  # already loaded: this only looks its symbols up
    # the symbol carries the build's prefix and suffix (scipy-openblas: scipy_..._64_)
    for name in ("openblas_get_corename", "openblas_get_corename64_",
                 "scipy_openblas_get_corename64_", "scipy_openblas_get_corename"):
        fn = getattr(lib, name, None)
        if fn is not None:
            fn.restype, fn.argtypes = ctypes.c_char_p, []
            core = fn()
            return core.decode("ascii", "replace").strip() if core else None
    return None


def code_path(machine: dict | None) -> str:
    """One line naming a :func:`machine_info` record's CPU code path, e.g. ``"Intel(R)
    Xeon(R) Processor; torch AVX512; OpenBLAS SkylakeX"`` (``"not recorded"`` for None: a
    result made before machines were recorded). Two results with the same line took the same
    kernels; with different lines they agree within the golden tolerances, not bit for bit."""
    if not machine:
        return "not recorded"
    parts = [str(machine.get("cpu_model") or "unknown CPU")]
    if machine.get("torch_cpu_capability"):
        parts.append(f"torch {machine['torch_cpu_capability']}")
    if machine.get("numpy_blas_core"):
        parts.append(f"OpenBLAS {machine['numpy_blas_core']}")
    env = machine.get("env") or {}
    if env:
        parts.append(" ".join(f"{k}={v}" for k, v in sorted(env.items())))
    return "; ".join(parts)
