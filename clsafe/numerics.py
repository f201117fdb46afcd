"""Pinned numerical kernels: the same agents, datasets and formulas on every machine.

Training is a chaotic loop: a last-bit difference in one matrix product grows into a different
agent. The kernels that torch, MKL and numpy pick at run time depend on the CPU (AVX2, AVX-512,
an AMD or an Intel path), so without pinning every number is one machine's draw. This module is
the one place that decides what is pinned; ``python -m clsafe.book doctor`` prints what is in
effect and checks the golden digests (:mod:`clsafe.doctor`), and every artifact's ``meta.json``
records :func:`facts`.

What is pinned (chosen by measurement; the numbers are in ``experiments/README.md``):

* ``MKL_CBWR=COMPATIBLE`` -- MKL's conditional numerical reproducibility on its SSE2 code path,
  the same on every x86-64 CPU, Intel or AMD (torch's BLAS).
* ``ATEN_CPU_CAPABILITY=default`` -- torch's own CPU kernels without AVX2/AVX-512 dispatch.
* ``NPY_DISABLE_CPU_FEATURES`` -- numpy's AVX-512 dispatch targets (x86-64 only), so that an
  AVX-512 machine runs the same numpy kernels as an AVX2 one.
* ``NUMBA_DISABLE_INTEL_SVML=1`` -- the batched env's numba kernel (``fastmath=False``) calls libm as
  the gym env does, never Intel's SVML, whether or not ``icc_rt`` is installed.
The kernel branch (``CLSAFE_KERNELS``, :func:`kernel_branch`) decides what PPO-Lagrangian's update runs on:
``auto`` (default) takes ``avx2`` where the CPU has AVX2 and FMA and ``compatible`` elsewhere; ``avx2`` on a
CPU without those flags is refused with the flag it lacks. Under ``avx2`` the update's and the rollout's
dense layers run on a private OpenBLAS instance started with its Haswell (AVX2 + FMA) kernels and one
thread, the same code on every CPU with those flags, Intel or AMD (:mod:`clsafe.agents.kernels`); under
``compatible`` they run on torch's MKL ``COMPATIBLE`` path, slower, and not the golden digests' numbers.
MKL's own AVX2 branch is not used: MKL's documentation says that on a non-Intel CPU every ``MKL_CBWR``
branch but ``COMPATIBLE`` runs the ``AUTO`` one, and on the project's AMD EPYC every other branch gave the
same bits as leaving ``MKL_CBWR`` unset (lab notes).

What is not pinned, and why: OpenBLAS (numpy's BLAS) is left as the machine sets it, since no
stage's result goes through it; glibc's libm picks FMA variants by CPU feature, which changes
MuJoCo's trajectories, so :func:`facts` records the CPU features that decide it and the doctor
warns on a CPU without AVX2 and FMA.

Every variable must be in the environment before torch and numpy load their kernels. Importing
:mod:`clsafe` calls :func:`pin`, so a process that imports clsafe first is pinned, and every
process it starts (notebook kernels, worker processes, grid tasks) inherits the variables.

Opt out with ``CLSAFE_NUMERICS=native`` for speed; results then depend on the machine, and a
warning says so.
"""

from __future__ import annotations

import functools
import os
import platform
import sys
import warnings

__all__ = ["MODE_ENV", "KERNELS_ENV", "kernel_branch", "pinned_environment", "pin", "is_pinned", "facts",
           "check_torch"]

#: ``pinned`` (default) or ``native`` (opt out: the machine's fastest kernels, results machine-dependent).
MODE_ENV = "CLSAFE_NUMERICS"
_MODES = ("pinned", "native")

#: The kernel branch: ``auto`` (default), ``avx2`` or ``compatible`` (:func:`kernel_branch`).
KERNELS_ENV = "CLSAFE_KERNELS"
_BRANCHES = ("auto", "avx2", "compatible")
#: The CPU flags the ``avx2`` branch needs: OpenBLAS's Haswell kernels and numpy's X86_V3 loops use both.
AVX2_FLAGS = ("avx2", "fma")

#: numpy's dispatch targets above AVX2 (numpy 2.x names); disabling one the CPU lacks is a no-op.
_NUMPY_ABOVE_AVX2 = "X86_V4 AVX512_ICL AVX512_SPR"

_warned: set[str] = set()


def mode(environ: "os._Environ | dict | None" = None) -> str:
    """The numerics mode in force: ``"pinned"`` or ``"native"`` (from :data:`MODE_ENV`)."""
    env = os.environ if environ is None else environ
    value = env.get(MODE_ENV, "pinned").strip().lower() or "pinned"
    if value not in _MODES:
        raise ValueError(f"{MODE_ENV}={env.get(MODE_ENV)!r} is not a numerics mode; use 'pinned' (the default) or 'native'")
    return value


def _is_x86(machine: str) -> bool:
    return machine.lower() in ("x86_64", "amd64")


def kernel_branch(environ: "os._Environ | dict | None" = None, machine: str | None = None,
                  flags: "set[str] | None" = None) -> str:
    """The kernel branch in force: ``"avx2"``, ``"compatible"`` or ``"native"`` (``CLSAFE_NUMERICS=native``).

    Args:
        environ: where to read :data:`KERNELS_ENV` and :data:`MODE_ENV` (default ``os.environ``).
        machine: ``platform.machine()`` to decide for (default: this one); ``avx2`` is x86-64 only.
        flags: the CPU's flags (default: this CPU's, from ``/proc/cpuinfo``).

    Raises:
        ValueError: for an unknown branch, or ``avx2`` on a CPU that lacks one of :data:`AVX2_FLAGS`
            (the message names the flag).
    """
    env = os.environ if environ is None else environ
    if mode(env) == "native":
        return "native"
    want = env.get(KERNELS_ENV, "auto").strip().lower() or "auto"
    if want not in _BRANCHES:
        raise ValueError(f"{KERNELS_ENV}={env.get(KERNELS_ENV)!r} is not a kernel branch; use 'auto' (the default), "
                         f"'avx2' or 'compatible'")
    machine = platform.machine() if machine is None else machine
    have = set(_cpu()["flags"]) if flags is None else set(flags)
    missing = [f for f in AVX2_FLAGS if f not in have] if _is_x86(machine) else ["x86-64"]
    if want == "avx2" and missing:
        what = (f"the CPU flag '{missing[0]}', which this CPU lacks" if _is_x86(machine)
                else f"an x86-64 CPU, not {machine}")
        raise ValueError(f"{KERNELS_ENV}=avx2 needs {what}; use {KERNELS_ENV}=compatible (or auto, which picks it)")
    if want == "compatible" or missing:
        return "compatible"
    return "avx2"


def pinned_environment(machine: str | None = None, environ: "os._Environ | dict | None" = None,
                       flags: "set[str] | None" = None) -> dict[str, str]:
    """The environment variables that pin the kernels on this architecture and kernel branch.

    Args:
        machine: ``platform.machine()`` to pin for (default: this one); numpy's x86 targets are
            only named on x86-64.
        environ: where the kernel branch is read (:func:`kernel_branch`; default ``os.environ``).
        flags: the CPU's flags (default: this CPU's).
    """
    machine = platform.machine() if machine is None else machine
    env = {"MKL_CBWR": "COMPATIBLE", "ATEN_CPU_CAPABILITY": "default", "NUMBA_DISABLE_INTEL_SVML": "1"}
    if _is_x86(machine):
        env["NPY_DISABLE_CPU_FEATURES"] = _NUMPY_ABOVE_AVX2
    kernel_branch(environ, machine, flags)  # a branch this CPU cannot run is refused here, at import
    return env


def pin(environ: "os._Environ | dict | None" = None) -> dict[str, str]:
    """Put :func:`pinned_environment` into ``environ`` (default ``os.environ``); return what was set.

    In ``native`` mode nothing is set and a warning says that results depend on the machine.
    A variable the user set to another value is overridden, with a warning naming it.

    Args:
        environ: the mapping to update; ``os.environ`` so that child processes inherit it.
    """
    env = os.environ if environ is None else environ
    if mode(env) == "native":
        _warn_once("native", f"{MODE_ENV}=native: torch, MKL and numpy use this CPU's fastest kernels, so trained "
                             "agents, datasets and formulas depend on the machine (unset it to pin them)")
        return {}
    want = pinned_environment(environ=env)
    for key, value in want.items():
        old = env.get(key)
        if old is not None and old != value:
            _warn_once(key, f"{key}={old!r} overridden by clsafe's pinned numerics ({key}={value!r}); "
                            f"set {MODE_ENV}=native to keep yours (results then depend on the machine)")
        env[key] = value
    return want


def is_pinned() -> bool:
    """True when the pinned variables are in force in this process (and torch, if loaded, obeys them)."""
    if mode() != "pinned":
        return False
    if any(os.environ.get(k) != v for k, v in pinned_environment().items()):
        return False
    torch = sys.modules.get("torch")
    return torch is None or torch.backends.cpu.get_cpu_capability() == "DEFAULT"


def check_torch() -> None:
    """Warn when torch picked its kernels before the pinning (it was used before clsafe was imported).

    Called where agents are trained and tested; the fix is to import clsafe before torch.
    """
    if mode() != "pinned" or "torch" not in sys.modules:
        return
    cap = sys.modules["torch"].backends.cpu.get_cpu_capability()
    if cap != "DEFAULT":
        _warn_once("torch", f"torch already runs its {cap} kernels, picked before clsafe pinned them: results depend on "
                            "this CPU. Import clsafe before torch (or start Python with the variables that "
                            "`python -m clsafe.book doctor` prints)")


def _cpu() -> dict:
    info = _cpu_info()
    return {**info, "flags": list(info["flags"])}


@functools.lru_cache(maxsize=1)
def _cpu_info() -> dict:
    info: dict = {"machine": platform.machine(), "model": platform.processor() or "unknown", "flags": []}
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                key, _, value = line.partition(":")
                key = key.strip()
                if key == "model name":
                    info["model"] = value.strip()
                elif key == "flags":
                    have = set(value.split())
                    info["flags"] = sorted(have & {"avx", "avx2", "fma", "avx512f", "avx512bw", "avx512vl"})
                    break
    except OSError:
        pass
    return info


def facts() -> dict:
    """What decides reproducibility in this process, without importing anything heavy.

    Recorded in every artifact's ``meta.json`` and printed by ``python -m clsafe.book doctor``:
    the mode, whether the pinning is in force, the pinned variables' values, the CPU and the
    features that pick glibc's libm variants, glibc's version and OpenBLAS's core type.
    """
    keys = ("MKL_CBWR", "ATEN_CPU_CAPABILITY", "NPY_DISABLE_CPU_FEATURES", "NUMBA_DISABLE_INTEL_SVML", "OPENBLAS_CORETYPE")
    out = {
        "mode": mode(),
        "pinned": is_pinned(),
        "environment": {k: os.environ.get(k) for k in keys},
        "cpu": _cpu(),
        "kernels": kernel_branch(),
        "libc": "-".join(platform.libc_ver()) or "unknown",
    }
    torch = sys.modules.get("torch")
    if torch is not None:
        out["torch_cpu_capability"] = torch.backends.cpu.get_cpu_capability()
    return out


def _warn_once(key: str, message: str) -> None:
    if key not in _warned:
        _warned.add(key)
        warnings.warn(message, RuntimeWarning, stacklevel=3)
