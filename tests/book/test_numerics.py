"""Pinned numerical kernels (clsafe.numerics): what is set, when, and what the store records."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from clsafe import numerics
from clsafe.artifacts import ArtifactStore

ROOT = Path(__file__).resolve().parents[2]


def _python(code: str, **env: str) -> str:
    """Run ``code`` in a fresh interpreter (the kernels are picked once per process) and return its stdout."""
    full = {k: v for k, v in os.environ.items() if k not in ("CLSAFE_NUMERICS", *numerics.pinned_environment())}
    full.update(env)
    full["PYTHONPATH"] = os.pathsep.join([str(ROOT), full.get("PYTHONPATH", "")])
    out = subprocess.run([sys.executable, "-c", code], env=full, capture_output=True, text=True, timeout=300, check=True)
    return out.stdout.strip()


def test_pin_sets_every_variable_and_reports_them():
    env: dict[str, str] = {}
    got = numerics.pin(env)
    assert env == got == numerics.pinned_environment()
    assert env["MKL_CBWR"] == "COMPATIBLE" and env["ATEN_CPU_CAPABILITY"] == "default"


def test_numpy_targets_are_only_named_on_x86():
    assert "NPY_DISABLE_CPU_FEATURES" in numerics.pinned_environment("x86_64")
    assert "NPY_DISABLE_CPU_FEATURES" not in numerics.pinned_environment("aarch64")
    assert set(numerics.pinned_environment("aarch64")) == {"MKL_CBWR", "ATEN_CPU_CAPABILITY", "NUMBA_DISABLE_INTEL_SVML"}


def test_native_mode_sets_nothing_and_warns(monkeypatch):
    monkeypatch.setattr(numerics, "_warned", set())
    env = {"CLSAFE_NUMERICS": "native"}
    with pytest.warns(RuntimeWarning, match="depend on the machine"):
        assert numerics.pin(env) == {}
    assert env == {"CLSAFE_NUMERICS": "native"}


def test_a_user_value_is_overridden_with_a_warning_naming_it(monkeypatch):
    monkeypatch.setattr(numerics, "_warned", set())
    env = {"MKL_CBWR": "AVX2"}
    with pytest.warns(RuntimeWarning, match="MKL_CBWR='AVX2' overridden"):
        numerics.pin(env)
    assert env["MKL_CBWR"] == "COMPATIBLE"


def test_an_unknown_mode_names_the_variable_and_the_choices():
    with pytest.raises(ValueError, match="CLSAFE_NUMERICS='fast'.*'pinned'.*'native'"):
        numerics.mode({"CLSAFE_NUMERICS": "fast"})


def test_importing_clsafe_pins_torch_and_a_spawned_worker_inherits_it():
    code = (
        "import clsafe, torch, json, multiprocessing as mp\n"
        "def child(q):\n"
        "    import torch, os; q.put((torch.backends.cpu.get_cpu_capability(), os.environ.get('MKL_CBWR')))\n"
        "if __name__ == '__main__':\n"
        "    q = mp.get_context('spawn').Queue(); p = mp.get_context('spawn').Process(target=child, args=(q,))\n"
        "    p.start(); kid = q.get(timeout=120); p.join()\n"
        "    print(json.dumps([torch.backends.cpu.get_cpu_capability(), clsafe.numerics.is_pinned(), kid]))\n"
    )
    # -c cannot be re-imported by spawn; write the script to a file in a temp dir
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        script = Path(d) / "pinned_child.py"
        script.write_text(code)
        env = {k: v for k, v in os.environ.items() if k not in ("CLSAFE_NUMERICS", *numerics.pinned_environment())}
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
        out = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=300, check=True)
    cap, pinned, (kid_cap, kid_mkl) = json.loads(out.stdout.strip().splitlines()[-1])
    assert (cap, pinned) == ("DEFAULT", True)
    assert (kid_cap, kid_mkl) == ("DEFAULT", "COMPATIBLE")


def test_torch_used_before_clsafe_is_reported():
    out = _python("import warnings, torch\ntorch.ones(2).sum()\nimport clsafe\n"
                  "with warnings.catch_warnings(record=True) as w:\n"
                  "    warnings.simplefilter('always'); clsafe.numerics.check_torch()\n"
                  "print(clsafe.numerics.is_pinned(), any('before clsafe pinned' in str(x.message) for x in w))")
    assert out.splitlines()[-1] == "False True"


def test_facts_import_nothing_heavy():
    out = _python("import sys, json, clsafe.numerics as n\nf = n.facts()\n"
                  "print(json.dumps([f['mode'], f['pinned'], sorted(f['environment']), 'torch' in sys.modules]))")
    mode, pinned, keys, torch_loaded = json.loads(out)
    assert (mode, pinned, torch_loaded) == ("pinned", True, False)
    assert {"MKL_CBWR", "ATEN_CPU_CAPABILITY", "OPENBLAS_CORETYPE"} <= set(keys)


def test_store_records_the_numerics_and_rebuilds_across_modes(tmp_path, monkeypatch):
    store = ArtifactStore(tmp_path, verbose=False)
    builds = []

    def build(out):
        builds.append(1)
        (out / "x.txt").write_text("x")

    path = store.get_or_build("thing", {"a": 1}, build)
    meta = json.loads((path / "meta.json").read_text())
    assert meta["numerics"]["pinned"] is True and meta["numerics"]["environment"]["MKL_CBWR"] == "COMPATIBLE"
    store.get_or_build("thing", {"a": 1}, build)
    assert len(builds) == 1  # reused under the same numerics
    monkeypatch.setattr(numerics, "is_pinned", lambda: False)
    assert store._stale_reason("thing", {"a": 1}) == "made with pinned numerics, this process runs unpinned ones (clsafe.numerics)"
    store.get_or_build("thing", {"a": 1}, build)
    assert len(builds) == 2


def test_an_artifact_without_numerics_in_its_meta_is_rebuilt(tmp_path):
    store = ArtifactStore(tmp_path, verbose=False)
    path = store.get_or_build("thing", {"a": 2}, lambda out: (out / "x.txt").write_text("x"))
    meta = json.loads((path / "meta.json").read_text())
    del meta["numerics"]  # what every artifact made before the pinning looks like
    (path / "meta.json").write_text(json.dumps(meta))
    assert "made with unpinned numerics" in store._stale_reason("thing", {"a": 2})


# --------------------------------------------------------------------------- the kernel branch
def test_auto_takes_avx2_where_the_cpu_has_avx2_and_fma_and_compatible_elsewhere():
    assert numerics.kernel_branch({}, "x86_64", {"avx", "avx2", "fma"}) == "avx2"
    assert numerics.kernel_branch({}, "x86_64", {"avx", "avx2"}) == "compatible"
    assert numerics.kernel_branch({}, "aarch64", set()) == "compatible"
    assert numerics.kernel_branch({"CLSAFE_KERNELS": "compatible"}, "x86_64", {"avx2", "fma"}) == "compatible"
    assert numerics.kernel_branch({"CLSAFE_NUMERICS": "native"}, "x86_64", {"avx2", "fma"}) == "native"


def test_a_branch_the_cpu_cannot_run_is_refused_naming_the_flag_it_lacks():
    with pytest.raises(ValueError, match="CLSAFE_KERNELS=avx2 needs the CPU flag 'fma', which this CPU lacks"):
        numerics.kernel_branch({"CLSAFE_KERNELS": "avx2"}, "x86_64", {"avx", "avx2"})
    with pytest.raises(ValueError, match="CLSAFE_KERNELS=avx2 needs the CPU flag 'avx2'"):
        numerics.kernel_branch({"CLSAFE_KERNELS": "avx2"}, "x86_64", {"avx", "fma"})
    with pytest.raises(ValueError, match="needs an x86-64 CPU, not aarch64"):
        numerics.kernel_branch({"CLSAFE_KERNELS": "avx2"}, "aarch64", set())
    with pytest.raises(ValueError, match="CLSAFE_KERNELS='sse9' is not a kernel branch.*'avx2'.*'compatible'"):
        numerics.kernel_branch({"CLSAFE_KERNELS": "sse9"}, "x86_64", {"avx2", "fma"})
    # the refusal happens when clsafe pins the kernels, so nothing runs on another path
    with pytest.raises(ValueError, match="kernel branch"):
        numerics.pin({"CLSAFE_KERNELS": "sse9"})


@pytest.mark.skipif(numerics.kernel_branch() != "avx2", reason="needs a CPU with AVX2 and FMA")
def test_the_training_gemm_runs_haswell_kernels_whenever_numpy_was_imported():
    """The pinned GEMM is a private OpenBLAS instance: numpy imported first (its own core unpinned) changes nothing."""
    code = ("import numpy, hashlib, clsafe\n"
            "from clsafe.agents import kernels\n"
            "r = numpy.random.default_rng(0)\n"
            "a = r.standard_normal((300, 64), dtype=numpy.float32)\n"
            "b = r.standard_normal((64, 64), dtype=numpy.float32)\n"
            "print(kernels.openblas_core(), hashlib.sha256(kernels.gemm(a, b).tobytes()).hexdigest()[:16])")
    first = _python(code)
    late = _python(code.replace("import numpy, hashlib, clsafe", "import clsafe, numpy, hashlib"))
    assert first == late and first.startswith("Haswell ")


def test_the_store_rebuilds_an_artifact_of_another_kernel_branch(tmp_path, monkeypatch):
    store = ArtifactStore(tmp_path)
    config = {"stage": "x", "n": 1}
    store.get_or_build("thing", config, lambda d: (d / "f.txt").write_text("1"))
    assert store.is_fresh("thing", config)
    meta_path = store.path("thing", config) / "meta.json"
    meta = json.loads(meta_path.read_text())
    if not meta["numerics"]["pinned"]:
        pytest.skip("the store only compares branches of pinned artifacts")
    meta["numerics"]["kernels"] = "compatible" if meta["numerics"]["kernels"] != "compatible" else "avx2"
    meta_path.write_text(json.dumps(meta))
    assert not store.is_fresh("thing", config)
    assert "kernel branch" in store._stale_reason("thing", config)
    del meta["numerics"]["kernels"]  # an artifact from before the branches: torch's COMPATIBLE path
    meta_path.write_text(json.dumps(meta))
    assert store.is_fresh("thing", config) == (numerics.kernel_branch() == "compatible")
