"""The compiled (stacked-array) formula used by the penalty agrees with the formula itself (Eq. 5.2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from clsafe.penalty import NeighbourhoodPenalty, NeighbourhoodScorer
from clsafe.penalty._compiled import compile_formula


@dataclass
class FakePart:
    """The structure of clsafe.support.Part, evaluated the slow, obvious way (a reference)."""

    area: tuple | None
    halfspaces: np.ndarray
    clauses: tuple

    def __call__(self, p):
        ok = np.ones(len(p), dtype=bool)
        if self.area is not None:
            x0, y0, x1, y1 = self.area
            ok &= (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)
        for c in self.clauses:
            sat = np.zeros(len(p), dtype=bool)
            for i in c:
                a, b_, b = self.halfspaces[i]
                sat |= a * p[:, 0] + b_ * p[:, 1] <= b
            ok &= sat
        return ok


class FakeFormula:
    def __init__(self, parts):
        self.parts = tuple(parts)

    def __call__(self, p):
        out = np.zeros(len(p), dtype=bool)
        for part in self.parts:
            out |= part(p)
        return out


def unsafe_of(f, xy, d_s):
    """Eq. 4.9's count by the formula itself: how many of each robot's 32 neighbours ``f`` calls unsafe."""
    from clsafe.penalty import neighbourhood

    return 32 - f(neighbourhood(xy, d_s).reshape(-1, 2)).reshape(-1, 32).sum(axis=1)


def random_formula(rng, n_parts=6):
    parts = []
    for j in range(n_parts):
        h = int(rng.integers(1, 7))
        hs = np.column_stack([rng.normal(size=(h, 2)), rng.normal(size=h)])
        clauses = []
        lo = 1 if j == 0 else 0  # the unbounded part gets real clauses, so chi-hat is not trivially True
        for _ in range(int(rng.integers(lo, 5))):  # zero clauses: True in the area
            width = int(rng.integers(lo, h + 1))  # width 0: an empty clause is False
            clauses.append(tuple(int(i) for i in rng.choice(h, size=width, replace=False)))
        if j == 0:
            area = None
        else:
            x0, y0 = rng.uniform(-2, 1, size=2)
            area = (float(x0), float(y0), float(x0 + rng.uniform(0.3, 2)), float(y0 + rng.uniform(0.3, 2)))
        parts.append(FakePart(area, hs, tuple(clauses)))
    return FakeFormula(parts)


@pytest.mark.parametrize("seed", range(8))
def test_compiled_matches_random_formulas(seed):
    rng = np.random.default_rng(seed)
    f = random_formula(rng, n_parts=int(rng.integers(1, 8)))
    c = compile_formula(f)
    assert c is not None
    pts = rng.uniform(-3, 3, size=(20000, 2))
    np.testing.assert_array_equal(c(pts), f(pts))
    assert 0 < f(pts).mean() < 1


def test_compiled_edge_cases():
    hs = np.array([[1.0, 0.0, 0.0]])
    pts = np.random.default_rng(0).uniform(-1, 1, size=(500, 2))
    cases = {
        "no parts (False)": FakeFormula([]),
        "no clauses, no area (True)": FakeFormula([FakePart(None, hs, ())]),
        "empty clause (False)": FakeFormula([FakePart(None, hs, ((),))]),
        "closed box": FakeFormula([FakePart((0.0, 0.0, 0.5, 0.5), hs, ())]),
    }
    box_pts = np.array([[0.0, 0.0], [0.5, 0.5], [0.5, 0.25], [0.5000001, 0.2]])
    for name, f in cases.items():
        c = compile_formula(f)
        assert c is not None, name
        np.testing.assert_array_equal(c(pts), f(pts), err_msg=name)
        np.testing.assert_array_equal(c(box_pts), f(box_pts), err_msg=name)


def test_formula_that_cannot_be_reproduced_is_called_as_it_is():
    class Odd(FakeFormula):  # claims parts but answers something else: open boxes
        def __call__(self, p):
            return super().__call__(p) & (p[:, 0] != 0.0)

    f = Odd([FakePart((0.0, -1.0, 1.0, 1.0), np.zeros((0, 3)), ())])
    s = NeighbourhoodScorer(f, 0.05)
    assert not s.compiled and s.evaluator is f
    assert compile_formula(lambda p: p[:, 0] < 0) is None  # a plain callable has no parts
    assert NeighbourhoodScorer(random_formula(np.random.default_rng(1)), 0.05).compiled


def test_real_formula_compiles_and_wrapper_paths_agree():
    import clsafe.support.formula as support  # the project's own module: a broken import must fail, not skip
    rng = np.random.default_rng(3)
    fake = random_formula(rng, n_parts=5)
    real = support.Formula(tuple(support.Part(p.area, p.halfspaces, p.clauses) for p in fake.parts))
    pts = rng.uniform(-3, 3, size=(20000, 2))
    np.testing.assert_array_equal(real(pts), fake(pts))  # the reference above is the same chi-hat
    fast = NeighbourhoodScorer(real, 0.1)
    slow = NeighbourhoodScorer(real, 0.1, compile=False)
    assert fast.compiled and not slow.compiled
    xy = rng.uniform(-2.5, 2.5, size=(400, 2))
    counts = fast.unsafe_counts(xy)
    np.testing.assert_array_equal(counts, slow.unsafe_counts(xy))
    assert 0 < np.count_nonzero(counts) < len(xy)


@pytest.mark.parametrize("seed", range(4))
def test_neighbourhood_evaluator_matches_the_formula_on_the_points(seed):
    from clsafe.penalty import neighbourhood_offsets

    rng = np.random.default_rng(100 + seed)
    f = random_formula(rng, n_parts=5)
    c = compile_formula(f)
    d_s = float(rng.uniform(0.01, 0.3))
    around = c.around(neighbourhood_offsets(d_s))
    for b in (1, 3, 64):
        xy = rng.uniform(-2.5, 2.5, size=(b, 2))
        np.testing.assert_array_equal(around.unsafe_counts(xy), unsafe_of(f, xy, d_s))
    fast, slow = NeighbourhoodScorer(f, d_s), NeighbourhoodScorer(f, d_s, compile=False)
    xy = rng.uniform(-2.5, 2.5, size=(500, 2))
    np.testing.assert_array_equal(fast.unsafe_counts(xy), slow.unsafe_counts(xy))


def grid_formula(rng, n=4, extent=2.5):
    """Sub-area formula on an n x n grid (Algorithm 4's shape): each area excludes random squares."""
    w = 2 * extent / n
    parts = []
    for i in range(n):
        for j in range(n):
            area = (-extent + i * w, -extent + j * w, -extent + (i + 1) * w, -extent + (j + 1) * w)
            rows, clauses = [], []
            for _ in range(int(rng.integers(0, 4))):
                cx, cy = rng.uniform(area[0], area[2]), rng.uniform(area[1], area[3])
                s = rng.uniform(0.05, 0.4)
                base = len(rows)
                rows += [(1, 0, cx - s), (-1, 0, -(cx + s)), (0, 1, cy - s), (0, -1, -(cy + s))]
                clauses.append(tuple(range(base, base + 4)))
            parts.append(FakePart(area, np.array(rows, dtype=float).reshape(-1, 3), tuple(clauses)))
    return FakeFormula(parts)


@pytest.mark.parametrize("seed", range(4))
def test_pruned_neighbourhood_evaluation_is_exact_on_a_grid_formula(seed):
    from clsafe.penalty import neighbourhood_offsets

    rng = np.random.default_rng(200 + seed)
    f = grid_formula(rng)
    d_s = float(rng.uniform(0.005, 0.2))
    around = compile_formula(f).around(neighbourhood_offsets(d_s))
    # robots anywhere, including outside every area and right on the area borders
    borders = np.array([[x, y] for x in np.linspace(-2.5, 2.5, 5) for y in rng.uniform(-3, 3, size=4)])
    for xy in [rng.uniform(-3.2, 3.2, size=(300, 2)), borders, borders[:, ::-1]]:
        for row in xy:  # one robot per call: the book's n_envs = 1
            assert around.unsafe_count_list([tuple(row)]) == unsafe_of(f, row[None], d_s).tolist()
        for b in (2, 7):  # several robots, one call
            batch = xy[:b]
            np.testing.assert_array_equal(around.unsafe_counts(batch), unsafe_of(f, batch, d_s))
    assert len(around._cell_dense) > 1  # it pruned: different cells use different restricted formulas


@pytest.mark.parametrize("seed", range(6))
def test_cell_lookup_and_restricted_formulas_equal_the_formula_itself(seed):
    """Decided cells (table lookup) and MIXED cells (restricted bitmask formulas) give Formula.__call__'s counts,
    for robots anywhere, including exactly on the grid's cell edges and a rounding step beside them."""
    from clsafe.penalty import neighbourhood_offsets
    from clsafe.penalty._compiled import MIXED, SAFE, UNSAFE

    rng = np.random.default_rng(300 + seed)
    f = grid_formula(rng) if seed % 2 else random_formula(rng, n_parts=5)
    d_s = float(rng.uniform(0.005, 0.1))
    around = compile_formula(f).around(neighbourhood_offsets(d_s))
    ex, ey = around._grid
    edges = np.column_stack([rng.choice(ex, 600), rng.choice(ey, 600)])
    edges += rng.choice([0.0, 1e-16, -1e-16, 1e-13, -1e-13], size=edges.shape)
    xy = np.vstack([rng.uniform(-3.2, 3.2, size=(1500, 2)), edges])
    expected = unsafe_of(f, xy, d_s)
    np.testing.assert_array_equal(around.unsafe_counts(xy), expected)
    pairs = [(float(x), float(y)) for x, y in xy]
    assert around.unsafe_count_list(pairs) == expected.tolist()  # the wrappers' per-step call
    assert NeighbourhoodScorer(f, d_s, compile=False).unsafe_count_list(pairs) == expected.tolist()
    for b in (1, 4):
        for i in range(0, 80, b):
            np.testing.assert_array_equal(around.unsafe_counts(xy[i:i + b]), expected[i:i + b])
    status = around.cell_status(xy)
    assert {SAFE, MIXED} <= set(status)  # both paths were exercised
    decided = np.array(status) != MIXED
    assert np.all(expected[np.array(status) == SAFE] == 0) and np.all(expected[np.array(status) == UNSAFE] == 32)
    assert decided.any()


def test_robots_past_the_extents_of_an_outside_is_safe_formula_are_decided():
    """Far bands (areas 100 wide around the extents) keep small cells at their inner edges."""
    from clsafe.penalty import neighbourhood_offsets
    from clsafe.penalty._compiled import SAFE

    rng = np.random.default_rng(7)
    inner = grid_formula(rng, n=3, extent=1.5)
    m = 100.0
    bands = [(-1.5 - m, -1.5 - m, -1.5, 1.5 + m), (1.5, -1.5 - m, 1.5 + m, 1.5 + m),
             (-1.5, -1.5 - m, 1.5, -1.5), (-1.5, 1.5, 1.5, 1.5 + m)]
    f = FakeFormula(list(inner.parts) + [FakePart(b, np.zeros((0, 3)), ()) for b in bands])
    d_s = 0.0167
    around = compile_formula(f).around(neighbourhood_offsets(d_s))
    xy = np.array([[-1.7, 0.3], [1.8, -1.9], [0.2, 1.65], [-30.0, 40.0]])
    assert around.cell_status(xy) == [SAFE] * 4
    expected = unsafe_of(f, xy, d_s)
    np.testing.assert_array_equal(around.unsafe_counts(xy), expected)


def test_the_evaluator_refuses_more_offsets_than_its_int64_masks_hold():
    """The restricted formulas' bitmasks are int64: 62 offsets at most (the neighbourhood has 32)."""
    rng = np.random.default_rng(11)
    f = grid_formula(rng)
    offsets = rng.uniform(-0.1, 0.1, size=(63, 2))
    around = compile_formula(f).around(offsets[:62])
    xy = rng.uniform(-2.6, 2.6, size=(400, 2))
    expected = 62 - f((xy[:, None, :] + offsets[None, :62, :]).reshape(-1, 2)).reshape(-1, 62).sum(axis=1)
    np.testing.assert_array_equal(around.unsafe_counts(xy), expected)
    with pytest.raises(ValueError, match="at most 62 offsets"):
        compile_formula(f).around(offsets)
