"""Pinned results of LEARN SUPPORT (Algorithm 2) over several option sets.

Each case learns one formula (or none) from small fixed data and hashes what came out: the SMT-LIB
text, the formula's JSON (its ``meta`` included) and the ``stats`` the call filled in. The digests
were taken before ``learn_support``'s options became :class:`~clsafe.support.SupportOptions`; a
refactor of the learner must leave every one of them as it is. The ``sparse-rules`` case and the sub-area
learner's digest were taken when the sparse-data rules (``gap_rule``, ``hull_grow``, ``mu_min``) landed, after a run
with them gave the same formulas as the experiment script that first applied them (the same truth values;
the package reuses a literal that a clause already holds). The budgets are deterministic
(``rlimit`` / ``mip_nodes``) and the wall-clock limit generous, so the digests do not depend on the
machine's load.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from clsafe.envs.layout import Layout
from clsafe.support import learn_support, learn_support_in_subareas, learn_supports_adaptive, smtlib

LAYOUT = Layout(np.array([[-0.5, -0.4], [0.5, 0.45]]), 0.4, (-1, -1, 1, 1))
WALL = 600.0  # only a safety net: every case is bounded by its rlimit / mip_nodes


def _X(n: int = 300, seed: int = 0) -> np.ndarray:
    return LAYOUT.sample_safe(n, rng=seed)


def _cover() -> np.ndarray:
    return _X(300, seed=9)


def _fixed_negatives() -> np.ndarray:
    P = np.random.default_rng(4).uniform(-1, 1, (400, 2))
    return P[~LAYOUT.is_safe(P)][:60]


#: name -> (keyword arguments of learn_support, extra data arguments built at run time)
CASES = {
    "thesis": dict(rlimit=3_000_000, mu=0.8),
    "thesis-no-polish": dict(rlimit=3_000_000, mu=0.8, polish=0, seed=1),
    "schedule": dict(rlimit=3_000_000, k0=1, h0=3, w_k=2.0, w_h=1.5, initial_fraction=0.2, mu=1.2, nb=2.0),
    "encoding": dict(rlimit=8_000_000, mu=0.8, symmetries="hv", negations=True, margin=0.02, seed=2),
    "subarea-like": dict(rlimit=3_000_000, tolerance=(0.01, 0.25), nb=5.0, low_factor=0.5, clause_sides=(4, 8),
                         carry=True, refine=True, refine_position=0.3, mu=1.2),
    "solver-tolerance": dict(rlimit=8_000_000, mu=0.8, solver_tolerance=True, tolerance=(0.05, 0.2), nb=3.0,
                             carry=True),
    "decompose": dict(rlimit=3_000_000, decompose=True, min_cluster=8, tolerance=(0.01, 0.25), nb=5.0,
                      low_factor=0.5, clause_sides=(4, 8), carry=True, refine=True, refine_position=0.3, mu=1.0),
    "decompose-coverage": dict(rlimit=3_000_000, mu=0.8, decompose=True, min_cluster=1, nb=4.0, max_h=6,
                               coverage="cover"),
    "negatives-caps": dict(rlimit=8_000_000, fixed_negatives="fixed", max_k=2, max_h=8, tolerance=0.2, d=0.05),
    "milp": dict(backend="milp", mip_nodes=300, mu=0.8, nb=2.0, seed=5),
    "rlimit-ends-it": dict(rlimit=20_000, mu=0.6, nb=5.0, tolerance=0.0),
    "exhausted": dict(rlimit=3_000_000, max_k=1, max_h=4, tolerance=0.0, mu=0.8, nb=4.0),
    "sparse-rules": dict(rlimit=3_000_000, decompose=True, min_cluster=8, tolerance=(0.01, 0.25), nb=5.0,
                         low_factor=0.5, clause_sides=(4, 8), carry=True, refine=True, refine_position=0.3, mu=1.0,
                         gap_rule=1.0, hull_grow=0.5),
}

#: Per case the status, then the digests of the SMT-LIB text and of the formula JSON (``-``: no formula), both at
#: :data:`DIGITS` significant digits, and the digest of the stats. The stats digests were taken before the options
#: became SupportOptions and Algorithm 2's body was rewritten; the formula digests were re-taken at DIGITS digits
#: (the exact ones had matched those taken then on every case but the two with hull_grow).
PINNED_CASES = """
thesis               found      8dc814ebd010bfec 52829ca63c34b21d ca3aed09238cf23a
thesis-no-polish     found      0f515d135bb2d057 7b99c7007ebdf77d dfe1b168ca334f0a
schedule             found      0c287a1013bad913 e654addc0371bb93 5dbc83e102a6d673
encoding             found      329be36ae31637ab ddc9a4c66ab84686 e73575c150e61014
subarea-like         timeout    -                -                e769f9f43a4375bb
solver-tolerance     found      0dfca7cc295ef7c4 dd5dae362cbd1574 c30610c642febaea
decompose            found      c9f7585be5231d05 e4746a49a8281ee5 b862f34abbd6a52c
decompose-coverage   found      a55e079aae573e34 03c0798866cb0c27 882443f956b57f31
negatives-caps       found      b20211ed0d097c5b 2e5000b96f04e504 a19a72cba07d9853
milp                 found      4c67a779701f14f9 7473d9e43b0b39d3 809a3f1bcf883761
rlimit-ends-it       timeout    -                -                a520faccbcc12aab
exhausted            exhausted  -                -                a99a0778bee422c9
sparse-rules         found      d19c1f7ac2f7b1e1 f04600f17f412fa1 46b1900166fb8079
"""
PINNED_ADAPTIVE = {
    "formulas": [{"smtlib": "34719a4f13973092", "json": "629e67349bccc5e9"},
                 {"smtlib": "47b3d1ed1d6d45d9", "json": "c0c9d998b0638c61"}],
    "thetas": [[0.3539453697236731, 0.3539453697236731], [0.17697268486183654, 0.17697268486183654]],
    "history": "6389fcad50a9cd29",
}
PINNED_SUBAREAS = {"smtlib": "ba953dbfdc5108d3", "json": "cd1264a0c4c96a18"}


def _pinned(name: str) -> dict:
    rows = {line.split()[0]: line.split()[1:] for line in PINNED_CASES.strip().splitlines()}
    status, text, blob, stats = rows[name]
    return {"smtlib": None if text == "-" else text, "json": None if blob == "-" else blob, "stats": stats,
            "status": status}


def _data(value):
    return {"cover": _cover(), "fixed": _fixed_negatives()}.get(value, value) if isinstance(value, str) else value


#: Significant digits the digests keep of every coefficient: the formulas' last bits differed between two CPUs (an
#: AVX-512 and an AVX2 AMD EPYC, the same packages, numpy's AVX-512 loops off on both) in the cases with hull_grow,
#: while their structure and every stats digest stayed the same; a refactor that moves a coefficient by more than
#: one part in 10^10 still changes its digest.
DIGITS = 10


def _rounded(f):
    from clsafe.support import Formula

    d = f.to_dict()
    for part in d["parts"]:
        part["halfspaces"] = [[float(f"{v:.{DIGITS}g}") for v in row] for row in part["halfspaces"]]
    return Formula.from_dict(d)


def _digest_formula(f) -> dict:
    if f is None:
        return {"smtlib": None, "json": None}
    f = _rounded(f)
    text = smtlib.dumps(f)
    blob = json.dumps(f.to_dict(), indent=1)  # as Formula.save writes it: meta's key order included
    return {"smtlib": hashlib.sha256(text.encode()).hexdigest()[:16],
            "json": hashlib.sha256(blob.encode()).hexdigest()[:16]}


def _digest_stats(st: dict) -> str:
    plain = {k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in st.items()}
    return hashlib.sha256(json.dumps(plain, sort_keys=True, default=repr).encode()).hexdigest()[:16]


def run_case(name: str) -> dict:
    kw = {k: (_data(v) if k in ("coverage", "fixed_negatives") else v) for k, v in CASES[name].items()}
    st: dict = {}
    f = learn_support(_X(), LAYOUT.extents, timeout=WALL, stats=st, **kw)
    return {**_digest_formula(f), "stats": _digest_stats(st), "status": st["status"]}


def run_adaptive() -> dict:
    hist: list = []
    got = learn_supports_adaptive(_X(), LAYOUT.extents, hops=3, timeout=WALL, seed=4, history=hist,
                                  rlimit=1_000_000, refine=True, low_factor=0.5)
    out = [_digest_formula(f) for f, _ in got]
    hops = [{k: v for k, v in h.items() if k != "seconds"} for h in hist]
    return {"formulas": out, "thetas": [list(t) for _, t in got], "history": _digest_stats({"h": hops})}


def run_subareas() -> dict:
    X = LAYOUT.sample_safe(1400, rng=3)
    f = learn_support_in_subareas(X, LAYOUT.extents, dimension=1.0, samples_per_area=100, seed=2, workers=1,
                                  hops=2, timeout=WALL, rlimit=400_000, progress=False)
    return _digest_formula(f)


@pytest.mark.parametrize("name", sorted(CASES))
def test_learn_support_gives_the_pinned_formula(name):
    assert run_case(name) == _pinned(name)


def test_learn_supports_adaptive_gives_the_pinned_formulas():
    assert run_adaptive() == PINNED_ADAPTIVE


def test_learn_support_in_subareas_gives_the_pinned_formula():
    assert run_subareas() == PINNED_SUBAREAS


if __name__ == "__main__":  # print the digests (to pin them, before a change)
    import pprint
    import time

    out = {}
    for name in CASES:
        t0 = time.perf_counter()
        out[name] = run_case(name)
        print(name, round(time.perf_counter() - t0, 2), "s", out[name], flush=True)
    for name, fn in (("adaptive", run_adaptive), ("subareas", run_subareas)):
        t0 = time.perf_counter()
        out[name] = fn()
        print(name, round(time.perf_counter() - t0, 2), "s", flush=True)
    pprint.pprint(out, width=120, sort_dicts=False)
