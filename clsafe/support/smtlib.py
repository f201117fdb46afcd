"""SMT-LIB 2 (QF_LRA) text for :class:`~clsafe.support.formula.Formula`: ``dumps(formula)`` / ``loads(text)``.

This module depends on the formula, never the other way round (as :mod:`json`'s ``dumps`` /
``loads`` depend on the data types they serialise).

The thesis learns SMT(LRA) formulas (§4.2.2, after INCAL/INCAL+) and hands them to a
solver (MathSAT there, z3 here); this module writes a formula as a self-contained
SMT-LIB 2 script::

    (set-logic QF_LRA)
    (declare-fun x () Real)
    (declare-fun y () Real)
    (assert <chi-hat>)
    (check-sat)

whose single ``assert`` is true exactly where the formula says *safe*, and reads such a
script back. Numbers are written as the *exact* decimal value of the float64 (every float
is a dyadic rational, so its decimal expansion is finite: ``1.1`` is written
``1.100000000000000088817841970012523233890533447265625``). An SMT solver reads that text as
the same rational number numpy computes with, so z3 and numpy agree on every area edge,
and ``loads(dumps(f))`` evaluates bit-for-bit like ``f``. (Files written before
this used the shortest round-tripping decimal, ``repr``, which reads back to the same
float64 but which a solver takes as a slightly different rational; the reader reads both.)

The reader accepts the normal form the writer produces and the obvious hand-written
variants of it:

* the assert is ``(or PART ...)``, a single ``PART``, ``true`` or ``false``;
* a ``PART`` is ``(and ITEM ...)`` where an optional first item
  ``(and (>= x x0) (<= x x1) (>= y y0) (<= y y1))`` is read as the part's area
  (Eq. 5.2) and every other item is a clause ``(or ATOM ...)``, an ``ATOM``, ``true``
  or ``false``;
* an ``ATOM`` is ``(<= L R)``, ``(< L R)``, ``(>= L R)``, ``(> L R)`` or ``(not ATOM)``
  over linear terms ``L, R`` in ``x`` and ``y`` (numbers, ``+``, ``-``, ``*`` by a constant,
  ``/`` by a constant). Strict and non-strict comparisons are both read as the closed
  halfspace: they differ only on a line, a set of measure zero.

Anything else (unknown variables, non-linear terms such as ``(* x y)``, equalities,
deeper nesting, unbalanced parentheses) raises :class:`ValueError` naming the problem.
"""

from __future__ import annotations

from decimal import Decimal
from fractions import Fraction
from typing import Union

import numpy as np

from .formula import Formula, Part

__all__ = ["dumps", "loads"]

VARS = ("x", "y")

# ---------------------------------------------------------------------------------- writer


def _num(v: float) -> str:
    """The exact decimal value of the float64 ``v`` as an SMT-LIB real (``(- d)`` when negative)."""
    v = float(v)
    if not np.isfinite(v):
        raise ValueError(f"cannot write the non-finite number {v!r} to SMT-LIB")
    if v == 0:
        return "0.0"
    s = format(Decimal(abs(v)), "f")  # Decimal(float) is exact: no rounding to the shortest repr
    if "." not in s:
        s += ".0"
    return f"(- {s})" if v < 0 else s


def _literal(row: np.ndarray) -> str:
    ax, ay, b = (float(t) for t in row)
    return f"(<= (+ (* {_num(ax)} x) (* {_num(ay)} y)) {_num(b)})"


def _part(part: Part) -> str:
    items = []
    if part.area is not None:
        x0, y0, x1, y1 = part.area
        items.append(f"(and (>= x {_num(x0)}) (<= x {_num(x1)}) (>= y {_num(y0)}) (<= y {_num(y1)}))")
    for c in part.clauses:
        if not c:
            items.append("false")
        else:
            items.append("(or " + " ".join(_literal(part.halfspaces[i]) for i in c) + ")")
    if not items:
        return "true"
    if len(items) == 1:  # keep the (and AREA/CLAUSE ...) shape, so the reader knows what it holds
        return f"(and {items[0]} true)"
    return "(and " + " ".join(items) + ")"


def dumps(formula: Formula) -> str:
    """SMT-LIB 2 script (QF_LRA, variables ``x`` and ``y``) with one assert equal to ``formula``."""
    if not formula.parts:
        body = "false"
    elif len(formula.parts) == 1:
        body = _part(formula.parts[0])
    else:
        body = "(or " + "\n    ".join(_part(p) for p in formula.parts) + ")"
    return (
        f"; clsafe.support.Formula: parts={len(formula.parts)} k={formula.k} h={formula.h}; true = safe\n"
        "(set-logic QF_LRA)\n"
        "(declare-fun x () Real)\n"
        "(declare-fun y () Real)\n"
        f"(assert {body})\n"
        "(check-sat)\n"
    )


# ---------------------------------------------------------------------------------- reader

SExpr = Union[str, list]


def _tokenize(text: str) -> list[tuple[str, int]]:
    toks: list[tuple[str, int]] = []
    i, n = 0, len(text)
    while i < n:
        ch = text[i]
        if ch.isspace():
            i += 1
        elif ch == ";":
            while i < n and text[i] != "\n":
                i += 1
        elif ch in "()":
            toks.append((ch, i))
            i += 1
        elif ch == '"':
            j = i + 1
            while j < n and not (text[j] == '"' and (j + 1 >= n or text[j + 1] != '"')):
                j += 2 if text[j] == '"' else 1
            if j >= n:
                raise ValueError(f"malformed SMT-LIB: unterminated string literal at character {i}")
            toks.append((text[i:j + 1], i))
            i = j + 1
        elif ch == "|":
            j = text.find("|", i + 1)
            if j < 0:
                raise ValueError(f"malformed SMT-LIB: unterminated |symbol| at character {i}")
            toks.append((text[i + 1:j], i))
            i = j + 1
        else:
            j = i
            while j < n and not text[j].isspace() and text[j] not in '();"|':
                j += 1
            toks.append((text[i:j], i))
            i = j
    return toks


def _parse_sexprs(text: str) -> list[SExpr]:
    toks = _tokenize(text)
    out: list[SExpr] = []
    stack: list[list] = []
    for tok, pos in toks:
        if tok == "(":
            stack.append([])
        elif tok == ")":
            if not stack:
                raise ValueError(f"malformed SMT-LIB: unexpected ')' at character {pos}")
            done = stack.pop()
            (stack[-1] if stack else out).append(done)
        else:
            (stack[-1] if stack else out).append(tok)
    if stack:
        raise ValueError(f"malformed SMT-LIB: {len(stack)} unclosed '(' at end of text")
    return out


def _show(e: SExpr) -> str:
    if isinstance(e, str):
        return e
    s = "(" + " ".join(_show(c) for c in e) + ")"
    return s if len(s) < 120 else s[:117] + "..."


def _is_number(tok: str) -> bool:
    if not tok or not (tok[0].isdigit()):
        return False
    try:
        Fraction(tok)
    except ValueError:
        return False
    return True


def _linear(e: SExpr, declared: set[str]) -> tuple[Fraction, Fraction, Fraction]:
    """(c_x, c_y, c_0) of a linear term."""
    if isinstance(e, str):
        if _is_number(e):
            return Fraction(0), Fraction(0), Fraction(e)
        if e in declared:
            return (Fraction(1), Fraction(0), Fraction(0)) if e == "x" else (Fraction(0), Fraction(1), Fraction(0))
        if e[:1] == "-" and _is_number(e[1:]):
            raise ValueError(f"malformed number {e!r}: SMT-LIB writes negative numbers as (- {e[1:]})")
        if e in ("true", "false"):
            raise ValueError(f"expected a linear term over x and y, got the Boolean {e!r}")
        raise ValueError(f"unknown variable {e!r} in SMT-LIB term: only the declared Real variables x and y are allowed")
    if not e or not isinstance(e[0], str):
        raise ValueError(f"malformed term {_show(e)}")
    op, args = e[0], e[1:]
    terms = [_linear(a, declared) for a in args]
    if op == "+":
        if not terms:
            raise ValueError(f"malformed term {_show(e)}: '+' needs arguments")
        return tuple(sum(t[i] for t in terms) for i in range(3))  # type: ignore[return-value]
    if op == "-":
        if not terms:
            raise ValueError(f"malformed term {_show(e)}: '-' needs arguments")
        if len(terms) == 1:
            return tuple(-v for v in terms[0])  # type: ignore[return-value]
        first = terms[0]
        return tuple(first[i] - sum(t[i] for t in terms[1:]) for i in range(3))  # type: ignore[return-value]
    if op == "*":
        if len(terms) < 2:
            raise ValueError(f"malformed term {_show(e)}: '*' needs two or more arguments")
        acc = terms[0]
        for t in terms[1:]:
            acc_const = acc[0] == 0 and acc[1] == 0
            t_const = t[0] == 0 and t[1] == 0
            if not (acc_const or t_const):
                raise ValueError(f"non-linear term {_show(e)}: QF_LRA allows multiplication by constants only")
            if acc_const:
                acc = (acc[2] * t[0], acc[2] * t[1], acc[2] * t[2])
            else:
                acc = (acc[0] * t[2], acc[1] * t[2], acc[2] * t[2])
        return acc
    if op == "/":
        if len(terms) != 2:
            raise ValueError(f"malformed term {_show(e)}: '/' needs exactly two arguments")
        num, den = terms
        if den[0] != 0 or den[1] != 0:
            raise ValueError(f"non-linear term {_show(e)}: division by a variable")
        if den[2] == 0:
            raise ValueError(f"division by zero in term {_show(e)}")
        return (num[0] / den[2], num[1] / den[2], num[2] / den[2])
    if op in ("ite", "abs", "to_real", "to_int", "div", "mod"):
        raise ValueError(f"unsupported term {_show(e)}: only linear sums of x and y are allowed")
    raise ValueError(f"unknown function {op!r} in term {_show(e)}")


def _atom(e: SExpr, declared: set[str]) -> tuple[float, float, float] | None:
    """An atom as (a_x, a_y, b) meaning a_x x + a_y y <= b, or None if ``e`` is not an atom."""
    if isinstance(e, str) or not e:
        return None
    op = e[0]
    if op == "not":
        if len(e) != 2:
            raise ValueError(f"malformed negation {_show(e)}")
        inner = _atom(e[1], declared)
        if inner is None:
            raise ValueError(f"unsupported negation {_show(e)}: only a comparison can be negated")
        ax, ay, b = inner
        return (-ax, -ay, -b)
    if op in ("=", "distinct"):
        raise ValueError(f"unsupported atom {_show(e)}: equalities are not halfspaces; use <= / >=")
    if op not in ("<=", "<", ">=", ">"):
        return None
    if len(e) != 3:
        raise ValueError(f"comparison {_show(e)} must have exactly two arguments")
    lx, ly, l0 = _linear(e[1], declared)
    rx, ry, r0 = _linear(e[2], declared)
    # L - R (<= | >=) 0
    cx, cy, c0 = lx - rx, ly - ry, l0 - r0
    if op in (">=", ">"):
        cx, cy, c0 = -cx, -cy, -c0
    try:
        return (float(cx), float(cy), float(-c0))
    except OverflowError:
        raise ValueError(f"number out of the float64 range in {_show(e)}") from None


def _clause(e: SExpr, declared: set[str]) -> list[tuple[float, float, float]] | None:
    """A clause as its literals; None for ``true`` (drop the clause)."""
    if e == "true":
        return None
    if e == "false":
        return []
    a = _atom(e, declared)
    if a is not None:
        return [a]
    if isinstance(e, list) and e and e[0] == "or":
        lits = []
        for c in e[1:]:
            if c == "true":
                return None
            if c == "false":
                continue
            a = _atom(c, declared)
            if a is None:
                raise ValueError(f"unsupported clause {_show(e)}: an 'or' inside a conjunction must hold comparisons only")
            lits.append(a)
        return lits
    raise ValueError(f"unsupported clause {_show(e)}: expected (or ATOM ...), an ATOM, true or false")


def _as_area(e: SExpr, declared: set[str]) -> tuple[float, float, float, float] | None:
    if not (isinstance(e, list) and len(e) == 5 and e[0] == "and"):
        return None
    bounds: dict[str, float] = {}
    for c in e[1:]:
        try:
            a = _atom(c, declared)
        except ValueError:
            return None
        if a is None:
            return None
        ax, ay, b = a
        if ax != 0 and ay == 0:
            key = "x1" if ax > 0 else "x0"
            val = b / ax
        elif ay != 0 and ax == 0:
            key = "y1" if ay > 0 else "y0"
            val = b / ay
        else:
            return None
        if key in bounds:
            return None
        bounds[key] = val
    if set(bounds) != {"x0", "x1", "y0", "y1"}:
        return None
    if not (bounds["x0"] < bounds["x1"] and bounds["y0"] < bounds["y1"]):
        return None
    return (bounds["x0"], bounds["y0"], bounds["x1"], bounds["y1"])


def _part_from(e: SExpr, declared: set[str]) -> Part | None:
    """A part; None for ``false`` (an empty disjunct)."""
    if e == "false":
        return None
    if isinstance(e, list) and e and e[0] == "and":
        items = list(e[1:])
        area = _as_area(items[0], declared) if items else None
        if area is not None:
            items = items[1:]
        flat: list[SExpr] = []
        while items:
            it = items.pop(0)
            if isinstance(it, list) and it and it[0] == "and":
                items = list(it[1:]) + items
            else:
                flat.append(it)
        rows: list[tuple[float, float, float]] = []
        clauses: list[tuple[int, ...]] = []
        for it in flat:
            lits = _clause(it, declared)
            if lits is None:
                continue
            idx = []
            for lit in lits:
                if lit in rows:
                    idx.append(rows.index(lit))
                else:
                    rows.append(lit)
                    idx.append(len(rows) - 1)
            clauses.append(tuple(idx))
        return Part(area, np.asarray(rows, dtype=np.float64).reshape(-1, 3), tuple(clauses))
    lits = _clause(e, declared)
    if lits is None:
        return Part(None, np.zeros((0, 3)), ())
    return Part(None, np.asarray(lits, dtype=np.float64).reshape(-1, 3), (tuple(range(len(lits))),))


def loads(text: str) -> Formula:
    """Read an SMT-LIB 2 script with ``x``, ``y`` declared Real and one ``assert`` (see module doc)."""
    if not isinstance(text, str):
        raise ValueError(f"SMT-LIB text must be a str, got {type(text).__name__}")
    try:
        return _formula_from_smtlib(text)
    except RecursionError:
        raise ValueError("SMT-LIB term nested too deeply to read (hundreds of levels); a learned formula "
                         "is (or (and AREA (or ATOM ...) ...) ...)") from None


def _formula_from_smtlib(text: str) -> Formula:
    cmds = _parse_sexprs(text)
    declared: set[str] = set()
    asserts: list[SExpr] = []
    for c in cmds:
        if not isinstance(c, list) or not c or not isinstance(c[0], str):
            raise ValueError(f"malformed SMT-LIB: expected a command like (assert ...), got {_show(c)!r}")
        head = c[0]
        if head == "declare-fun":
            if len(c) != 4 or c[2] != [] or c[3] != "Real":
                raise ValueError(f"unsupported declaration {_show(c)}: declare x and y as (declare-fun x () Real)")
            name = c[1]
        elif head == "declare-const":
            if len(c) != 3 or c[2] != "Real":
                raise ValueError(f"unsupported declaration {_show(c)}: declare x and y as Real")
            name = c[1]
        elif head == "assert":
            if len(c) != 2:
                raise ValueError(f"malformed assert {_show(c)}: it takes exactly one term")
            asserts.append(c[1])
            continue
        elif head in ("set-logic", "set-info", "set-option", "check-sat", "exit", "get-model", "push", "pop"):
            if head == "set-logic" and len(c) == 2 and c[1] not in ("QF_LRA", "LRA", "QF_LIRA", "ALL"):
                raise ValueError(f"unsupported logic {c[1]!r}: formulas are QF_LRA")
            continue
        else:
            raise ValueError(f"unsupported SMT-LIB command {head!r}")
        if not isinstance(name, str) or name not in VARS:
            raise ValueError(f"unknown variable {name!r} declared: only x and y (the robot position) are allowed")
        declared.add(name)
    if len(asserts) != 1:
        raise ValueError(f"expected exactly one (assert ...) in the SMT-LIB text, found {len(asserts)}")
    body = asserts[0]
    if body == "true":
        return Formula((Part(None, np.zeros((0, 3)), ()),))
    if body == "false":
        return Formula(())
    if isinstance(body, list) and body and body[0] == "or":
        children = body[1:]
        is_parts = any(ch in ("true", "false") or (isinstance(ch, list) and ch and ch[0] == "and") for ch in children)
        if is_parts:
            parts = [_part_from(ch, declared) for ch in children]
            return Formula(tuple(p for p in parts if p is not None))
    p = _part_from(body, declared)
    return Formula(() if p is None else (p,))
