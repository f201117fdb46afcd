"""Golden digests: a short training run, its test episodes, their dataset and a formula give the
digests pinned in clsafe.doctor.GOLDEN. A machine whose numerical kernels differ fails here."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from clsafe import doctor, numerics

ROOT = Path(__file__).resolve().parents[2]


def _doctor_json(**env: str) -> dict:
    full = {k: v for k, v in os.environ.items() if k not in ("CLSAFE_NUMERICS", *numerics.pinned_environment())}
    full.update(env)
    full["PYTHONPATH"] = os.pathsep.join([str(ROOT), full.get("PYTHONPATH", "")])
    out = subprocess.run([sys.executable, "-m", "clsafe.book", "doctor", "--json"], env=full, cwd=ROOT,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode in (0, 1), out.stderr[-2000:]
    return json.loads(out.stdout)


@pytest.fixture(scope="module")
def pinned_report():
    return _doctor_json()


def test_golden_digests_match_on_this_machine(pinned_report):
    got = {k: g["got"] for k, g in pinned_report["golden"].items()}
    assert got == doctor.golden(pinned_report["golden_branch"]), (
        "this machine's pinned numerics give other digests than clsafe.doctor.GOLDEN; "
        "`python -m clsafe.book doctor` shows the CPU and kernels in use")
    assert pinned_report["numerics"]["pinned"] is True
    assert pinned_report["kernels"]["torch_cpu_capability"] == "DEFAULT"


def test_the_compatible_branch_has_golden_digests_of_its_own(pinned_report):
    """Both kernel branches the doctor allows are pinned: each gives its own digests (torch's path, or OpenBLAS's)."""
    compatible = _doctor_json(CLSAFE_KERNELS="compatible")
    assert compatible["golden_branch"] == "compatible"
    assert compatible["kernels"]["training_gemm"].startswith("torch")
    assert {k: g["got"] for k, g in compatible["golden"].items()} == doctor.GOLDEN_BY_BRANCH["compatible"]
    if pinned_report["golden_branch"] == "avx2":
        assert compatible["golden"]["agent_weights"]["got"] != pinned_report["golden"]["agent_weights"]["got"]
        assert compatible["golden"]["formula"]["got"] == pinned_report["golden"]["formula"]["got"]


def test_doctor_reports_what_decides_reproducibility(pinned_report):
    assert pinned_report["versions"]["torch"].startswith("2.13.0")
    assert pinned_report["numerics"]["environment"]["MKL_CBWR"] == "COMPATIBLE"
    assert pinned_report["numerics"]["cpu"]["machine"]
    assert all(g["match"] for g in pinned_report["golden"].values())


@pytest.mark.skipif("avx2" not in numerics.facts()["cpu"]["flags"],
                    reason="without AVX2 torch's native kernels are its default ones, so the digests cannot differ")
def test_the_digests_see_the_kernels():
    """Native kernels (AVX2 on this CPU) give another agent: the digests are sensitive to what they pin."""
    native = _doctor_json(CLSAFE_NUMERICS="native")
    assert native["numerics"]["pinned"] is False
    assert native["golden"]["agent_weights"]["got"] != doctor.GOLDEN["agent_weights"]
    assert native["golden"]["test_episodes"]["got"] != doctor.GOLDEN["test_episodes"]
