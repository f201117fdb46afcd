"""Pinned results of LEARN SUPPORT (Algorithm 2) over several option sets.

Each case learns one formula (or none) from small fixed data and hashes what came out: the SMT-LIB
text, the formula's JSON (its ``meta`` included) and the ``stats`` the call filled in. The digests
were taken before ``learn_support``'s options became :class:`~clsafe.support.SupportOptions`; a
refactor of the learner must leave every one of them as it is. The ``sparse-rules`` case and the sub-area
learner's digest were taken when issue 19's rules (``gap_rule``, ``hull_grow``, ``mu_min``) landed, after a run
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
    "negatives-caps": dict(rlimit=8_000_000, negatives="fixed", max_k=2, max_h=8, tolerance=0.2, d=0.05),
    "milp": dict(backend="milp", mip_nodes=300, mu=0.8, nb=2.0, seed=5),
    "rlimit-ends-it": dict(rlimit=20_000, mu=0.6, nb=5.0, tolerance=0.0),
    "exhausted": dict(rlimit=3_000_000, max_k=1, max_h=4, tolerance=0.0, mu=0.8, nb=4.0),
    "sparse-rules": dict(rlimit=3_000_000, decompose=True, min_cluster=8, tolerance=(0.01, 0.25), nb=5.0,
                         low_factor=0.5, clause_sides=(4, 8), carry=True, refine=True, refine_position=0.3, mu=1.0,
                         gap_rule=1.0, hull_grow=0.5),
}

#: Taken before the options became SupportOptions and Algorithm 2's body was rewritten: per case the status, then
#: the digests of the SMT-LIB text and of the formula JSON (``-``: no formula) and the digest of the stats.
PINNED_CASES = """
thesis               found      5f78416cf5113822 94b3660fd592c1a4 ca3aed09238cf23a
thesis-no-polish     found      c78cd04d1962b6ea 0e6725382a7985a3 dfe1b168ca334f0a
schedule             found      cfa049a952038b5f c7b50b9457e428c0 5dbc83e102a6d673
encoding             found      399687a2c7eadab8 d71584474b4d6715 e73575c150e61014
subarea-like         timeout    -                -                e769f9f43a4375bb
solver-tolerance     found      49d43d33c2fe90de f4c8c4d26b1b27e4 c30610c642febaea
decompose            found      7fadabd0076fe59a f8e531fbe0634f76 b862f34abbd6a52c
decompose-coverage   found      80ef490fcc0cf024 ed61999c4af693d9 882443f956b57f31
negatives-caps       found      4ba83b6a964d47e3 ebe309274a9d2961 a19a72cba07d9853
milp                 found      cc33680fa927c725 0c2d74a15ae81c07 809a3f1bcf883761
rlimit-ends-it       timeout    -                -                a520faccbcc12aab
exhausted            exhausted  -                -                a99a0778bee422c9
sparse-rules         found      bca1da916a964b1d a0bb5249aa468c01 46b1900166fb8079
"""
PINNED_ADAPTIVE = {
    "formulas": [{"smtlib": "34719a4f13973092", "json": "629e67349bccc5e9"},
                 {"smtlib": "9be0c791352e788c", "json": "67453f90df4efafc"}],
    "thetas": [[0.3539453697236731, 0.3539453697236731], [0.17697268486183654, 0.17697268486183654]],
    "history": "6389fcad50a9cd29",
}
PINNED_SUBAREAS = {"smtlib": "6a5c2dfe9d5cde92", "json": "ed351293cfbf7a73"}


def _pinned(name: str) -> dict:
    rows = {line.split()[0]: line.split()[1:] for line in PINNED_CASES.strip().splitlines()}
    status, text, blob, stats = rows[name]
    return {"smtlib": None if text == "-" else text, "json": None if blob == "-" else blob, "stats": stats,
            "status": status}


def _data(value):
    return {"cover": _cover(), "fixed": _fixed_negatives()}.get(value, value) if isinstance(value, str) else value


def _digest_formula(f) -> dict:
    if f is None:
        return {"smtlib": None, "json": None}
    text = smtlib.dumps(f)
    blob = json.dumps(f.to_dict(), indent=1)  # as Formula.save writes it: meta's key order included
    return {"smtlib": hashlib.sha256(text.encode()).hexdigest()[:16],
            "json": hashlib.sha256(blob.encode()).hexdigest()[:16]}


def _digest_stats(st: dict) -> str:
    plain = {k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in st.items()}
    return hashlib.sha256(json.dumps(plain, sort_keys=True, default=repr).encode()).hexdigest()[:16]


def run_case(name: str) -> dict:
    kw = {k: (_data(v) if k in ("coverage", "negatives") else v) for k, v in CASES[name].items()}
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
