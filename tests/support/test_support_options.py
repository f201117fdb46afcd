"""SupportOptions: LEARN SUPPORT's options as one frozen dataclass (the thesis's defaults, a line per field, checks)."""

from __future__ import annotations

import ast
import dataclasses
import inspect

import numpy as np
import pytest

from clsafe.envs.layout import Layout
from clsafe.support import SupportOptions, learn_support, learn_supports_adaptive, smtlib
from clsafe.support import options as options_module


def test_the_defaults_are_the_thesis_parameters_setting():
    """§5.2 "Parameters Setting": mu0 = 1.5, alpha = 0.2, nb = 1, k0 = 1, h0 = 4, w_k = 3, w_h = 1, |D| = |X| / 10."""
    o = SupportOptions()
    thesis = (1.5, 0.2, 1.0, 1, 4, 3.0, 1.0, 0.1)
    assert (o.mu, o.tolerance, o.nb, o.k0, o.h0, o.w_k, o.w_h, o.initial_fraction) == thesis
    assert (o.backend, o.decompose, o.refine, o.carry, o.low_factor, o.clause_sides) == ("z3", False, False, False,
                                                                                        None, None)
    assert SupportOptions.defaults() == dataclasses.asdict(o)


def test_every_field_has_a_docstring_line():
    tree = ast.parse(inspect.getsource(options_module))
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "SupportOptions")
    documented = set()
    for a, b in zip(cls.body, cls.body[1:]):
        if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant):
            documented.add(a.target.id)
    assert documented == set(SupportOptions.names())


@pytest.mark.parametrize("field, value", [
    ("mu", 0), ("mu", float("nan")), ("timeout", 0), ("timeout", "soon"), ("tolerance", 1.0), ("tolerance", (0.1,)),
    ("tolerance", (0.1, 1.5)), ("nb", -1), ("backend", "gurobi"), ("seed", -1), ("seed", 1.5), ("k0", 0), ("h0", 0),
    ("w_k", 0), ("w_h", -1), ("initial_fraction", 0), ("initial_fraction", 1.5), ("rlimit", 0), ("rlimit", True),
    ("mip_nodes", 1.5), ("max_k", 0), ("max_h", 0), ("margin", 0), ("symmetries", "x"), ("polish", -1),
    ("refine_position", 1.0), ("low_factor", 1.0), ("clause_sides", (8, 4)), ("clause_sides", 4),
    ("carry", "yes"), ("decompose", 1), ("min_cluster", 0),
])
def test_a_bad_value_names_its_field(field, value):
    with pytest.raises(ValueError, match=field):
        SupportOptions(**{field: value})


def test_options_are_frozen_and_replace_checks_names_and_values():
    o = SupportOptions(mu=1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.mu = 2.0
    assert o.replace(seed=3) == SupportOptions(mu=1.0, seed=3) and o.replace() is o
    with pytest.raises(TypeError, match="'muu'"):
        o.replace(muu=1.0)
    with pytest.raises(ValueError, match="nb"):
        o.replace(nb=0)
    # lists (e.g. from JSON settings) become tuples, numbers their Python types
    p = SupportOptions(tolerance=[0.01, 0.25], clause_sides=[4, 8], seed=np.int64(2), mu=np.float64(1.25))
    assert p.tolerance == (0.01, 0.25) and p.clause_sides == (4, 8)
    assert type(p.seed) is int and type(p.mu) is float


def test_learn_support_takes_options_and_keyword_overrides_alike():
    lay = Layout(np.array([[-0.5, -0.4], [0.5, 0.45]]), 0.4, (-1, -1, 1, 1))
    X = lay.sample_safe(200, rng=1)
    kw = dict(mu=0.8, nb=2.0, seed=2, rlimit=2_000_000, timeout=600.0, polish=0)
    by_keywords = learn_support(X, lay.extents, **kw)
    by_options = learn_support(X, lay.extents, SupportOptions(**kw))
    mixed = learn_support(X, lay.extents, SupportOptions(mu=0.8, nb=2.0, rlimit=2_000_000, timeout=600.0, polish=0),
                          seed=2)
    assert by_keywords is not None
    assert smtlib.dumps(by_keywords) == smtlib.dumps(by_options) == smtlib.dumps(mixed)
    assert by_keywords.meta == by_options.meta == mixed.meta


def test_learn_support_refuses_what_is_not_an_option():
    X = np.random.default_rng(0).uniform(0, 1, (20, 2))
    with pytest.raises(TypeError, match="not options of learn_support"):
        learn_support(X, (0, 0, 1, 1), muu=1.0)
    with pytest.raises(TypeError, match="options must be a SupportOptions"):
        learn_support(X, (0, 0, 1, 1), 1.5)  # the old positional mu


def test_the_adaptive_search_passes_options_on_to_every_hop():
    lay = Layout(np.array([[-0.5, -0.4], [0.5, 0.45]]), 0.4, (-1, -1, 1, 1))
    X = lay.sample_safe(200, rng=1)
    kw = dict(hops=2, timeout=600.0, seed=1)
    by_keywords = learn_supports_adaptive(X, lay.extents, polish=0, rlimit=1_000_000, **kw)
    by_options = learn_supports_adaptive(X, lay.extents, options=SupportOptions(polish=0, rlimit=1_000_000), **kw)
    assert [smtlib.dumps(f) for f, _ in by_keywords] == [smtlib.dumps(f) for f, _ in by_options]
    assert [t for _, t in by_keywords] == [t for _, t in by_options]
