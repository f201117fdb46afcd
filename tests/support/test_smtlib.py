"""The SMT-LIB writer and reader (clsafe.support.smtlib) and Formula evaluation, unit by unit.

Fast, exact checks (no solver) of the text the writer produces, of every form the reader accepts,
and of every malformed input it must refuse with a message naming the problem; and of Eq. 5.2's
evaluation (area AND CNF, OR over parts) on hand-picked points, edges included.
"""

from __future__ import annotations

import numpy as np
import pytest

from clsafe.support import Formula, Part
from clsafe.support.smtlib import dumps as formula_to_smtlib, loads as formula_from_smtlib
from clsafe.support import smtlib

HEAD = "(declare-fun x () Real)(declare-fun y () Real)"


def _read(body: str) -> Formula:
    return formula_from_smtlib(f"{HEAD}(assert {body})")


def _rows(f: Formula) -> list:
    return [p.halfspaces.tolist() for p in f.parts]


# ---------------------------------------------------------------------------- writer
def test_writer_text_is_the_documented_normal_form():
    f = Formula.cnf([[1.0, -0.5, 2.0], [0.0, 1.0, -0.25]], [(0, 1), (1,)], area=(-1.0, -2.0, 1.5, 0.5))
    text = formula_to_smtlib(f)
    assert text == (
        "; clsafe.support.Formula: parts=1 k=2 h=2; true = safe\n(set-logic QF_LRA)\n(declare-fun x () Real)\n(declare-fun y () Real)\n"
        "(assert (and (and (>= x (- 1.0)) (<= x 1.5) (>= y (- 2.0)) (<= y 0.5)) "
        "(or (<= (+ (* 1.0 x) (* (- 0.5) y)) 2.0) (<= (+ (* 0.0 x) (* 1.0 y)) (- 0.25))) "
        "(or (<= (+ (* 0.0 x) (* 1.0 y)) (- 0.25)))))\n(check-sat)\n")
    assert smtlib.dumps(f) == text


@pytest.mark.parametrize("v, text", [
    (0.0, "0.0"), (-0.0, "0.0"), (2.0, "2.0"), (0.5, "0.5"), (-3.25, "(- 3.25)"), (1e20, "100000000000000000000.0"),
    (0.1, "0.1000000000000000055511151231257827021181583404541015625"),
    (-1e-7, "(- 0.0000000999999999999999954748111825886258685613938723690807819366455078125)"),
])
def test_writer_numbers_are_exact_decimals(v, text):
    from fractions import Fraction

    from clsafe.support.smtlib import _num

    assert _num(v) == text
    digits = text.strip("()- ")
    assert Fraction(digits) == Fraction(abs(v))  # the exact rational of the float, nothing rounded


@pytest.mark.parametrize("v", [float("nan"), float("inf"), -float("inf")])
def test_writer_refuses_non_finite_numbers(v):
    from clsafe.support.smtlib import _num

    with pytest.raises(ValueError, match="non-finite"):
        _num(v)


def test_writer_special_formulas():
    assert "(assert false)" in formula_to_smtlib(Formula(()))
    assert "(assert true)" in formula_to_smtlib(Formula((Part(None, np.zeros((0, 3)), ()),)))
    empty_clause = Formula((Part(None, np.array([[1.0, 0.0, 0.0]]), ((),)),))
    assert "(assert (and false true))" in formula_to_smtlib(empty_clause)
    two = Formula.union([Formula.cnf([[1.0, 0.0, 0.0]], [(0,)]), Formula.cnf([[0.0, 1.0, 0.0]], [(0,)])])
    body = formula_to_smtlib(two).split("(assert ", 1)[1]
    assert body.startswith("(or (and (or (<= (+ (* 1.0 x)") and body.count("(and ") == 2


@pytest.mark.parametrize("f", [
    Formula(()),
    Formula((Part(None, np.zeros((0, 3)), ()),)),
    Formula((Part((0.0, 0.0, 1.1, 1.1), np.zeros((0, 3)), ()),)),
    Formula((Part(None, np.zeros((0, 3)), ((),)),)),
    Formula.cnf([[1.0, 2.0, 3.0], [-1.0, 0.5, -2.0], [0.0, -1.0, 0.1]], [(0, 1), (2,), (0, 2)]),
    Formula.union([Formula.cnf([[1.0, 0.0, 0.3]], [(0,)], area=(0.0, 0.0, 1.0, 1.0)),
                   Formula.cnf([[0.0, 1.0, -0.3]], [(0,)], area=(-1.0, -1.0, 0.0, 0.0)),
                   Formula((Part((2.0, 2.0, 3.0, 3.0), np.zeros((0, 3)), ()),))]),
])
def test_round_trip_keeps_parts_areas_rows_and_clauses(f):
    g = formula_from_smtlib(formula_to_smtlib(f))
    assert len(g.parts) == len(f.parts)
    for a, b in zip(f.parts, g.parts):
        assert a.area == b.area and a.clauses == b.clauses
        np.testing.assert_array_equal(a.halfspaces, b.halfspaces)
    pts = np.random.default_rng(0).uniform(-3.5, 3.5, (2000, 2))
    assert np.array_equal(f(pts), g(pts))


# ---------------------------------------------------------------------------- reader: accepted forms
@pytest.mark.parametrize("atom, row", [
    ("(<= x 1.5)", [1.0, 0.0, 1.5]),
    ("(< x 1.5)", [1.0, 0.0, 1.5]),
    ("(>= x 1.5)", [-1.0, 0.0, -1.5]),
    ("(> y 2)", [0.0, -1.0, -2.0]),
    ("(<= 3 x)", [-1.0, 0.0, -3.0]),
    ("(not (<= x 1))", [-1.0, 0.0, -1.0]),
    ("(not (not (>= y 1)))", [0.0, -1.0, -1.0]),
    ("(<= (+ x y 1) 4)", [1.0, 1.0, 3.0]),
    ("(<= (+ x) 4)", [1.0, 0.0, 4.0]),
    ("(<= (- x) 4)", [-1.0, 0.0, 4.0]),
    ("(<= (- x y 2) 0)", [1.0, -1.0, 2.0]),
    ("(<= (- 5 x) 0)", [-1.0, 0.0, -5.0]),
    ("(<= (* 2 x) 1)", [2.0, 0.0, 1.0]),
    ("(<= (* x 2) 1)", [2.0, 0.0, 1.0]),
    ("(<= (* 2 3 y) 1)", [0.0, 6.0, 1.0]),
    ("(<= (* 2 (+ x 1)) 4)", [2.0, 0.0, 2.0]),
    ("(<= (/ x 4) 1)", [0.25, 0.0, 1.0]),
    ("(<= (/ (+ x 2) 2) 1)", [0.5, 0.0, 0.0]),
    ("(<= (/ 1 4) y)", [0.0, -1.0, -0.25]),
    ("(<= x (- 0.5))", [1.0, 0.0, -0.5]),
    ("(<= x (/ 1 3))", [1.0, 0.0, 1 / 3]),
    ("(<= x 1e0)", [1.0, 0.0, 1.0]),  # a lenient reader: any numeral Fraction() reads
])
def test_reader_atoms(atom, row):
    if row is None:  # "1e0" is no SMT-LIB numeral: an unknown symbol
        with pytest.raises(ValueError, match="unknown variable '1e0'|malformed"):
            _read(atom)
        return
    f = _read(atom)
    assert len(f.parts) == 1 and f.parts[0].area is None and f.parts[0].clauses == ((0,),)
    assert f.parts[0].halfspaces.tolist() == [row]


def test_reader_clauses_parts_and_areas():
    f = _read("(and (and (>= x 0) (<= x 2) (>= y (- 1)) (<= y 1)) (or (<= x 1) (>= y 0.5)) (<= y 0.75) true)")
    (p,) = f.parts
    assert p.area == (0.0, -1.0, 2.0, 1.0)
    assert p.halfspaces.tolist() == [[1.0, 0.0, 1.0], [0.0, -1.0, -0.5], [0.0, 1.0, 0.75]]
    assert p.clauses == ((0, 1), (2,))
    # the area's four bounds in any order; a repeated literal is one row
    g = _read("(and (and (<= y 1) (>= x 0) (<= x 2) (>= y (- 1))) (or (<= x 1) (<= x 1)) (or (<= x 1) false))")
    assert g.parts[0].area == (0.0, -1.0, 2.0, 1.0)
    assert g.parts[0].halfspaces.tolist() == [[1.0, 0.0, 1.0]] and g.parts[0].clauses == ((0, 0), (0,))
    # an (or ...) clause holding true is dropped; false alone is the empty clause
    h = _read("(and (or (<= x 1) true) false)")
    assert h.parts[0].clauses == ((),) and h.parts[0].halfspaces.shape == (0, 3)
    # nested conjunctions are flattened
    k = _read("(and (<= x 1) (and (<= y 1) (and (>= x 0))))")
    assert k.parts[0].clauses == ((0,), (1,), (2,)) and k.parts[0].area is None


@pytest.mark.parametrize("first, area", [
    ("(and (>= x 0) (<= x 2) (>= y 0) (<= x 1))", None),          # x1 twice, no y1: not an area
    ("(and (>= x 0) (<= x 2) (>= y 0) (<= (+ x y) 1))", None),    # a slanted bound: not an area
    ("(and (>= x 2) (<= x 0) (>= y 0) (<= y 1))", None),          # x0 > x1: not an area
    ("(and (>= x 0) (<= x 2) (>= y 1) (<= y 1))", None),          # y0 == y1: not an area
    ("(and (>= x 0) (<= x 2) (>= y 0))", None),                    # three bounds
    ("(and (>= (* 2 x) 0) (<= (* 2 x) 4) (>= (* 4 y) 2) (<= (* 4 y) 4))", (0.0, 0.5, 2.0, 1.0)),
])
def test_reader_area_recognition(first, area):
    f = _read(f"(and {first} (<= x 5))")
    assert f.parts[0].area == area
    n_bounds = first.count("(<=") + first.count("(>=")
    # not an area: its bounds are clauses like any other; an area: only the last comparison is a clause
    assert len(f.parts[0].clauses) == (n_bounds + 1 if area is None else 1)


def test_reader_disjunction_of_parts_and_constants():
    f = _read("(or (and (<= x 0)) false (and (>= x 1)) (<= y 0))")
    assert len(f.parts) == 3
    assert f(np.array([[-1.0, 5.0], [0.5, 5.0], [2.0, 5.0], [0.5, -1.0]])).tolist() == [True, False, True, True]
    assert _read("true")(np.zeros((3, 2))).all()
    assert not _read("false")(np.zeros((3, 2))).any()
    assert _read("(or false)").parts == ()
    assert _read("(or true)")(np.zeros((1, 2))).all()


def test_reader_declarations_comments_commands_and_symbols():
    text = ("; a comment (with parens\n(set-info :source |written by hand; (not a comment)|)\n"
            "(set-option :produce-models true)(set-logic LRA)(declare-const x Real)(declare-fun y () Real)\n"
            '(set-info :note "say ""hi"" (no parens)")\n'
            "(push 1)(assert (<= x 1))(check-sat)(get-model)(pop 1)(exit)")
    f = formula_from_smtlib(text)
    assert f.parts[0].halfspaces.tolist() == [[1.0, 0.0, 1.0]]
    # only x declared is fine when y is never used
    g = formula_from_smtlib("(declare-fun x () Real)(assert (<= x 2))")
    assert g(np.array([[1.0, 9.0], [3.0, 0.0]])).tolist() == [True, False]


# ---------------------------------------------------------------------------- reader: refused forms
@pytest.mark.parametrize("text, match", [
    (b"(assert true)", "must be a str, got bytes"),
    ("(assert (<= x 1)", "1 unclosed"),
    ("(assert (and (<= x 1)", "2 unclosed"),
    ("(assert true))", "unexpected '\\)' at character 13"),
    ('(set-info :s "open)', "unterminated string literal at character 13"),
    ("(set-info :s |open)", "unterminated \\|symbol\\| at character 13"),
    ("assert", "expected a command like"),
    ("(assert true) x", "expected a command like"),
    ("(())", "expected a command like"),
    ("(declare-fun x (Real) Real)(assert true)", "unsupported declaration"),
    ("(declare-fun x () Int)(assert true)", "unsupported declaration"),
    ("(declare-fun x ())(assert true)", "unsupported declaration"),
    ("(declare-const x Int)(assert true)", "unsupported declaration"),
    ("(declare-const x)(assert true)", "unsupported declaration"),
    ("(declare-fun z () Real)(assert true)", "unknown variable 'z' declared"),
    ("(declare-const (x) Real)(assert true)", "unknown variable"),
    ("(assert)", "malformed assert"),
    ("(assert true true)", "malformed assert"),
    ("(set-logic QF_NIA)(assert true)", "unsupported logic 'QF_NIA'"),
    ("(define-fun f () Real 1)(assert true)", "unsupported SMT-LIB command 'define-fun'"),
    ("(declare-fun x () Real)", "exactly one \\(assert \\.\\.\\.\\).*found 0"),
    ("(assert true)(assert false)", "found 2"),
])
def test_reader_refuses_malformed_scripts(text, match):
    with pytest.raises(ValueError, match=match):
        formula_from_smtlib(text)


@pytest.mark.parametrize("body, match", [
    ("(<= z 1)", "unknown variable 'z'"),
    ("(<= x -1)", "negative numbers as \\(- 1\\)"),
    ("(<= x true)", "the Boolean 'true'"),
    ("(<= x false)", "the Boolean 'false'"),
    ("(<= (* x y) 1)", "non-linear"),
    ("(<= (/ 1 x) 1)", "division by a variable"),
    ("(<= (/ x 0) 1)", "division by zero"),
    ("(<= (/ x 1 2) 1)", "exactly two arguments"),
    ("(<= (*) 1)", "'\\*' needs two or more"),
    ("(<= (* 2) 1)", "'\\*' needs two or more"),
    ("(<= (+) 1)", "'\\+' needs arguments"),
    ("(<= (-) 1)", "'-' needs arguments"),
    ("(<= () 1)", "malformed term"),
    ("(<= ((x)) 1)", "malformed term"),
    ("(<= (ite x y 1) 1)", "unsupported term"),
    ("(<= (abs x) 1)", "unsupported term"),
    ("(<= (sin x) 1)", "unknown function 'sin'"),
    ("(<= x)", "exactly two arguments"),
    ("(<= x y 1)", "exactly two arguments"),
    ("(= x 1)", "equalities"),
    ("(distinct x 1)", "equalities"),
    ("(not (<= x 1) (<= y 1))", "malformed negation"),
    ("(not (or (<= x 1)))", "only a comparison can be negated"),
    ("(and (or (<= x 1) (and (<= y 1))))", "an 'or' inside a conjunction"),
    ("(and (xor (<= x 1) (<= y 1)))", "unsupported clause"),
    ("(and x)", "unsupported clause"),
    ("(<= x 1" + "0" * 400 + ")", "out of the float64 range"),
    ("(or (<= x 1) (xor a b))", "unsupported"),
    ("(" * 600 + "+ x" + ")" * 600, "nested too deeply|unsupported|malformed"),
])
def test_reader_refuses_malformed_terms(body, match):
    with pytest.raises(ValueError, match=match):
        _read(body)


# ---------------------------------------------------------------------------- Formula evaluation (Eq. 5.2)
def test_part_evaluation_area_and_cnf_by_hand():
    # in [0, 2] x [0, 1] AND (x <= 1 OR y >= 0.5) AND (y <= 0.75)
    part = Part((0.0, 0.0, 2.0, 1.0), np.array([[1.0, 0.0, 1.0], [0.0, -1.0, -0.5], [0.0, 1.0, 0.75]]), ((0, 1), (2,)))
    pts = np.array([[0.5, 0.25], [1.5, 0.25], [1.5, 0.6], [1.5, 0.9], [0.0, 0.0], [2.0, 0.75], [2.0001, 0.5],
                    [0.5, -0.0001], [1.0, 0.75], [-1.0, 0.5]])
    assert part.in_area(pts).tolist() == [True, True, True, True, True, True, False, False, True, False]
    assert part.cnf(pts).tolist() == [True, False, True, False, True, True, True, True, True, True]
    expected = [True, False, True, False, True, True, False, False, True, False]
    assert part(pts).tolist() == expected
    assert Formula((part,))(pts).tolist() == expected
    assert (part.k, part.h) == (2, 3)


def test_formula_evaluation_or_over_parts_and_the_empty_cases():
    a = Part((0.0, 0.0, 1.0, 1.0), np.zeros((0, 3)), ())
    b = Part(None, np.array([[1.0, 1.0, -3.0]]), ((0,),))  # x + y <= -3
    f = Formula((a, b))
    pts = np.array([[0.5, 0.5], [-2.0, -2.0], [2.0, 2.0], [1.0, 0.0], [-1.5, -1.5]])
    assert f(pts).tolist() == [True, True, False, True, True]
    assert Formula(())(pts).tolist() == [False] * 5
    assert Formula((Part(None, np.zeros((0, 3)), ()),))(pts).all()
    assert not Formula((Part(None, np.zeros((0, 3)), ((),)),))(pts).any()  # an empty clause is False
    assert f(np.zeros((0, 2))).shape == (0,)
    assert f([0.5, 0.5]).tolist() == [True]  # one (x, y) pair
    with pytest.raises(ValueError, match="points"):
        f(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN|finite"):
        f(np.array([[np.nan, 0.0]]))


def test_area_edges_are_inside_on_all_four_sides():
    part = Part((0.0, 0.0, 2.0, 1.0), np.zeros((0, 3)), ())
    edges = np.array([[0.0, 0.5], [2.0, 0.5], [1.0, 0.0], [1.0, 1.0], [0.0, 0.0], [2.0, 1.0]])
    assert part.in_area(edges).all() and part(edges).all()
    outside = np.nextafter(edges, edges + np.array([[-1, 0], [1, 0], [0, -1], [0, 1], [-1, -1], [1, 1]]))
    assert not part.in_area(outside).any()


@pytest.mark.parametrize("atom, row", [
    ("(<= (* y 2) 1)", [0.0, 2.0, 1.0]),
    ("(<= (* (+ x y 1) 2) 4)", [2.0, 2.0, 2.0]),
    ("(<= (/ y 4) 1)", [0.0, 0.25, 1.0]),
    ("(<= (/ (+ x y 2) 4) 1)", [0.25, 0.25, 0.5]),
    ("(not (<= y 1))", [0.0, -1.0, -1.0]),
    ("(not (<= (+ x y) 1))", [-1.0, -1.0, -1.0]),
])
def test_reader_terms_in_y_and_constants(atom, row):
    assert _read(atom).parts[0].halfspaces.tolist() == [row]


@pytest.mark.parametrize("body, match", [
    ("(<= z2 1)", r"^unknown variable 'z2' in SMT-LIB term"),
    ("(<= (* x x) 1)", r"^non-linear term \(\* x x\)"),
    ("(<= (to_real x) 1)", r"^unsupported term \(to_real x\)"),
    ("(<= (to_int x) 1)", r"^unsupported term \(to_int x\)"),
    ("(<= (div x 2) 1)", r"^unsupported term \(div x 2\)"),
    ("(<= (mod x 2) 1)", r"^unsupported term \(mod x 2\)"),
])
def test_reader_refusals_name_the_term(body, match):
    with pytest.raises(ValueError, match=match):
        _read(body)
