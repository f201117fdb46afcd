"""SubareaOptions: divide and learn's options (Algorithm 4) as one frozen dataclass, a line per field, checked."""

from __future__ import annotations

import ast
import dataclasses
import inspect

import numpy as np
import pytest

from clsafe.envs.layout import Layout
from clsafe.support import SubareaOptions, TRAJECTORY_SETTINGS, learn_support_in_subareas, smtlib
from clsafe.support import options as options_module

LAYOUT = Layout(np.array([[-0.5, -0.4], [0.5, 0.45]]), 0.4, (-1, -1, 1, 1))


def test_the_defaults_are_the_functions_and_thesis_gives_the_thesis_method():
    o = SubareaOptions()
    assert SubareaOptions.defaults() == dataclasses.asdict(o)
    assert (o.dimension, o.samples_per_area, o.mu0, o.mult, o.validation_factor) == (1.0, 200, 1.5, 2.0, 2.0)
    t = SubareaOptions.thesis()  # §5.2.2: alpha = 0.2, nb = 1, random S_j, the reported M, no extension
    assert (t.tolerance, t.nb, t.select, t.rule, t.validation_theta) == (0.2, 1.0, "random", "thesis", None)
    assert (t.refine, t.carry, t.decompose, t.low_factor, t.clause_sides, t.mu_min, t.hull_grow) == (
        False, False, False, None, None, None, None)


def test_every_field_has_a_docstring_line():
    tree = ast.parse(inspect.getsource(options_module))
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "SubareaOptions")
    documented = {a.target.id for a, b in zip(cls.body, cls.body[1:])
                  if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant)}
    assert documented == set(SubareaOptions.names())


@pytest.mark.parametrize("field, value", [
    ("dimension", 0), ("samples_per_area", 1), ("samples_per_area", 2.5), ("rule", "grid"), ("hops", 0),
    ("timeout", 0), ("rlimit", 0), ("mip_nodes", 1.5), ("mu_min", -1), ("tolerance", 1.5), ("nb", 0),
    ("backend", "gurobi"), ("carry", "yes"), ("min_cluster", 0), ("refine_position", 1.0), ("low_factor", 2),
    ("clause_sides", (8, 4)), ("hull_grow", 0), ("select", "best"), ("validation_factor", 0), ("n_mc", 0),
    ("thin", "drop"), ("coverage", "some"), ("theta_data", "all"), ("on_failure", "maybe"), ("event_margin", 1.0),
])
def test_a_bad_value_names_its_field(field, value):
    with pytest.raises(ValueError, match=field):
        SubareaOptions(**{field: value})
    with pytest.raises(ValueError, match=field):  # and the keyword form fails the same way, before any work
        learn_support_in_subareas(LAYOUT.sample_safe(50, rng=0), LAYOUT.extents, progress=False, **{field: value})


def test_replace_checks_names_and_lists_become_tuples():
    o = SubareaOptions(hops=2, clause_sides=[4, 8], tolerance=[0.01, 0.25])
    assert o.clause_sides == (4, 8) and o.tolerance == (0.01, 0.25)
    assert o.replace(hops=3) == SubareaOptions(hops=3, clause_sides=(4, 8), tolerance=(0.01, 0.25))
    assert o.replace() is o
    with pytest.raises(TypeError, match="'hopz'"):
        o.replace(hopz=3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.hops = 3


def test_unknown_keywords_and_wrong_options_are_named():
    X = LAYOUT.sample_safe(50, rng=0)
    with pytest.raises(TypeError, match="'hopz'.*SubareaOptions.*SupportOptions"):
        learn_support_in_subareas(X, LAYOUT.extents, hopz=3, progress=False)
    with pytest.raises(TypeError, match="options must be a SubareaOptions"):
        learn_support_in_subareas(X, LAYOUT.extents, 1.0, progress=False)  # the old positional `dimension`


def test_options_and_keywords_learn_the_same_formula():
    """The options object, the keywords, and a mix (with a SupportOptions field passed through) agree bit for bit."""
    X = LAYOUT.sample_safe(900, rng=1)
    kw = {"samples_per_area": 60, "rlimit": 1_000_000, "n_mc": 2000, "polish": 5, **TRAJECTORY_SETTINGS}
    own = {k: v for k, v in kw.items() if k in SubareaOptions.names()}  # polish: a SupportOptions field
    passed = {k: v for k, v in kw.items() if k not in own}
    by_kw = learn_support_in_subareas(X, LAYOUT.extents, seed=3, workers=1, progress=False, **kw)
    by_options = learn_support_in_subareas(X, LAYOUT.extents, SubareaOptions(**own), seed=3, workers=1,
                                           progress=False, **passed)
    mixed = learn_support_in_subareas(X, LAYOUT.extents, SubareaOptions(hops=1, samples_per_area=60), seed=3,
                                      workers=1, progress=False, **{k: v for k, v in kw.items()
                                                                    if k not in ("hops", "samples_per_area")})
    texts = {smtlib.dumps(f) for f in (by_kw, by_options, mixed)}
    assert len(texts) == 1
    assert "k=0 h=0" not in next(iter(texts)).splitlines()[0]  # clauses were learned, not every sub-area True
    assert by_kw.meta["hops"] == 1 and by_kw.meta["samples_per_area"] == 60
    # and the options do change the formula: another S_j draws another sample
    other = learn_support_in_subareas(X, LAYOUT.extents, SubareaOptions(**{**own, "select": "random"}), seed=3,
                                      workers=1, progress=False, **passed)
    assert smtlib.dumps(other) != texts.pop()
