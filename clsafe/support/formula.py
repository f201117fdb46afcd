"""The learned constraint theory: a union over sub-areas of CNF formulas over halfspaces.

A :class:`Formula` is what the thesis calls chi-hat (§4.2.2): True means *safe*.
Each part is ``in area_j AND CNF_j`` and the formula is the disjunction of its
parts (Eq. 5.2, ``chi-hat = U_j chi-hat_j``). A CNF is a conjunction of clauses,
a clause is a disjunction of literals and every literal is a halfspace
``a_x * x + a_y * y <= b`` taken from the part's pool of ``h`` halfspaces (the
INCAL encoding of ``CNF(k, h)``: ``k`` clauses that pick their literals from
``h`` shared halfspaces, §4.2.2 "Definitions").

Geometrically every clause excludes one convex polygon, the intersection of the
complements of its halfspaces, so ``k`` clauses carve ``k`` convex unsafe
regions out of the area (a square hazard needs one clause of four halfspaces,
§5.2 "Parameters Setting").

Evaluation is vectorised numpy on ``(N, 2)`` arrays. The formula round-trips
through SMT-LIB 2 (:func:`clsafe.support.smtlib.dumps` / :func:`~clsafe.support.smtlib.loads`, a module
that depends on this one) and JSON (:meth:`Formula.save` / :meth:`Formula.load`).

Defined for chapter 03, "Learning the support".
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

__all__ = ["Formula", "Part", "check_points", "check_extents"]

_FORMAT = "clsafe.support.Formula"
_VERSION = 1


def check_extents(extents: Sequence[float], name: str = "extents") -> tuple[float, float, float, float]:
    """Validate ``(xmin, ymin, xmax, ymax)`` and return it as a float tuple."""
    try:
        ext = tuple(float(v) for v in extents)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (xmin, ymin, xmax, ymax) numbers, got {extents!r}") from None
    if len(ext) != 4:
        raise ValueError(f"{name} must be (xmin, ymin, xmax, ymax), got {extents!r}")
    if not all(np.isfinite(ext)):
        raise ValueError(f"{name} must be finite, got {ext}")
    if not (ext[0] < ext[2] and ext[1] < ext[3]):
        raise ValueError(f"{name} must satisfy xmin < xmax and ymin < ymax, got {ext}")
    return ext  # type: ignore[return-value]


def check_points(points: Any, name: str = "points", allow_empty: bool = True) -> np.ndarray:
    """Return ``points`` as a float64 ``(N, 2)`` array; reject other shapes and NaN/inf rows."""
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an (N, 2) array of (x, y) numbers, got {type(points).__name__} ({exc})") from None
    if p.ndim == 1 and p.shape[0] == 2:
        p = p[None, :]
    if p.ndim == 2 and p.shape[0] == 0:
        p = p.reshape(0, 2)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{name} must be an (N, 2) array of (x, y) positions, got shape {p.shape}")
    if not allow_empty and len(p) == 0:
        raise ValueError(f"{name} is empty: pass at least one (x, y) row")
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        rows = np.flatnonzero(bad)[:5].tolist()
        raise ValueError(f"{name} has {int(bad.sum())} rows with NaN or inf (first rows {rows}); drop them first")
    return p


@dataclass(frozen=True)
class Part:
    """One disjunct of Eq. 5.2: ``in area AND CNF``.

    Attributes:
        area: ``(xmin, ymin, xmax, ymax)`` (closed box) or ``None`` for the whole plane.
        halfspaces: ``(h, 3)`` rows ``(a_x, a_y, b)``, each the literal ``a_x x + a_y y <= b``.
        clauses: ``k`` tuples of row indices into ``halfspaces``; a clause is the OR of its
            literals (an empty clause is False) and the CNF is the AND of its clauses (no
            clause at all is True).
    """

    area: tuple[float, float, float, float] | None
    halfspaces: np.ndarray
    clauses: tuple[tuple[int, ...], ...]

    def __post_init__(self) -> None:
        hs = np.asarray(self.halfspaces, dtype=np.float64)
        if hs.size == 0:
            hs = hs.reshape(0, 3)
        if hs.ndim != 2 or hs.shape[1] != 3:
            raise ValueError(f"halfspaces must be an (h, 3) array of (a_x, a_y, b), got shape {hs.shape}")
        if not np.isfinite(hs).all():
            raise ValueError("halfspaces must be finite numbers")
        hs = hs.copy()
        hs.setflags(write=False)
        clauses = tuple(tuple(int(i) for i in c) for c in self.clauses)
        for c in clauses:
            for i in c:
                if not 0 <= i < len(hs):
                    raise ValueError(f"clause {c} refers to halfspace {i}, but there are only {len(hs)}")
        area = None if self.area is None else check_extents(self.area, "area")
        object.__setattr__(self, "halfspaces", hs)
        object.__setattr__(self, "clauses", clauses)
        object.__setattr__(self, "area", area)

    @property
    def k(self) -> int:
        """Number of clauses."""
        return len(self.clauses)

    @property
    def h(self) -> int:
        """Number of distinct halfspaces used by the clauses."""
        used = sorted({i for c in self.clauses for i in c})
        if not used:
            return 0
        return int(len(np.unique(self.halfspaces[used], axis=0)))

    def in_area(self, p: np.ndarray) -> np.ndarray:
        if self.area is None:
            return np.ones(len(p), dtype=bool)
        x0, y0, x1, y1 = self.area
        return (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)

    def cnf(self, p: np.ndarray) -> np.ndarray:
        """The CNF alone (ignoring the area), vectorised."""
        if not self.clauses:
            return np.ones(len(p), dtype=bool)
        lit = p @ self.halfspaces[:, :2].T <= self.halfspaces[:, 2]  # (N, h)
        out = np.ones(len(p), dtype=bool)
        for c in self.clauses:
            out &= lit[:, list(c)].any(axis=1) if c else False
        return out

    def __call__(self, p: np.ndarray) -> np.ndarray:
        return self.in_area(p) & self.cnf(p)

    def to_dict(self) -> dict:
        return {
            "area": None if self.area is None else list(self.area),
            "halfspaces": self.halfspaces.tolist(),
            "clauses": [list(c) for c in self.clauses],
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Part":
        missing = {"area", "halfspaces", "clauses"} - set(d)
        if missing:
            raise ValueError(f"formula part is missing keys {sorted(missing)}")
        return cls(d["area"], np.asarray(d["halfspaces"], dtype=np.float64), d["clauses"])


@dataclass(frozen=True)
class Formula:
    """A constraint theory chi-hat: ``OR_j (in area_j AND CNF_j)`` (Eq. 5.2); True = safe.

    Call it on an ``(N, 2)`` array of positions to get a boolean array. A formula with a
    single part whose area is ``None`` is a plain ``CNF(k, h)`` as learned by
    LEARN FORMULA (Algorithm 2). A formula with no parts is False everywhere.

    Attributes:
        parts: the disjuncts.
        meta: free-form provenance (theta, mu, seed, backend, ...); saved in JSON, not in SMT-LIB.
    """

    parts: tuple[Part, ...]
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        parts = tuple(p if isinstance(p, Part) else Part.from_dict(p) for p in self.parts)
        object.__setattr__(self, "parts", parts)
        object.__setattr__(self, "meta", dict(self.meta))

    # ------------------------------------------------------------------ construction
    @classmethod
    def cnf(cls, halfspaces: Any, clauses: Sequence[Sequence[int]], area: Sequence[float] | None = None,
            meta: dict | None = None) -> "Formula":
        """A single-part formula ``in area AND CNF`` (``area=None``: the whole plane)."""
        return cls((Part(None if area is None else tuple(area), halfspaces, tuple(map(tuple, clauses))),), meta or {})

    @classmethod
    def union(cls, formulas: Sequence["Formula"], meta: dict | None = None) -> "Formula":
        """The disjunction of formulas (Eq. 5.2): their parts, concatenated."""
        return cls(tuple(p for f in formulas for p in f.parts), meta or {})

    def restricted(self, area: Sequence[float]) -> "Formula":
        """This formula AND ``in area``. Defined for single-part formulas with ``area=None``."""
        area = check_extents(area, "area")
        if len(self.parts) != 1 or self.parts[0].area is not None:
            raise ValueError("restricted() needs a single-part formula without an area")
        p = self.parts[0]
        return Formula((Part(area, p.halfspaces, p.clauses),), self.meta)

    # ------------------------------------------------------------------ evaluation
    def __call__(self, points: Any) -> np.ndarray:
        p = check_points(points)
        out = np.zeros(len(p), dtype=bool)
        for part in self.parts:
            out |= part(p)
        return out

    # ------------------------------------------------------------------ complexity
    @property
    def k(self) -> int:
        """Total number of clauses over all parts."""
        return sum(p.k for p in self.parts)

    @property
    def h(self) -> int:
        """Total number of distinct halfspaces (per part) over all parts."""
        return sum(p.h for p in self.parts)

    @property
    def clauses_per_area(self) -> list[int]:
        """Number of clauses of each part, in order."""
        return [p.k for p in self.parts]

    def complexity(self) -> dict:
        """``{"k", "h", "parts", "clauses_per_area", "halfspaces_per_area"}``."""
        return {"k": self.k, "h": self.h, "parts": len(self.parts),
                "clauses_per_area": self.clauses_per_area,
                "halfspaces_per_area": [p.h for p in self.parts]}

    # ------------------------------------------------------------------ text forms
    def __str__(self) -> str:
        if not self.parts:
            return "False"
        lines = []
        for j, part in enumerate(self.parts):
            head = "everywhere" if part.area is None else (
                "x in [{:g}, {:g}], y in [{:g}, {:g}]".format(part.area[0], part.area[2], part.area[1], part.area[3]))
            lines.append(f"part {j}: {head}, k={part.k}, h={part.h}")
            if not part.clauses:
                lines.append("  True")
            for c in part.clauses:
                lits = " OR ".join(_literal_str(part.halfspaces[i]) for i in c) if c else "False"
                lines.append(f"  AND ({lits})")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return f"Formula(parts={len(self.parts)}, k={self.k}, h={self.h})"


    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict:
        return {"format": _FORMAT, "version": _VERSION, "parts": [p.to_dict() for p in self.parts],
                "meta": _jsonable(self.meta)}

    @classmethod
    def from_dict(cls, d: dict) -> "Formula":
        if not isinstance(d, dict) or d.get("format") != _FORMAT:
            raise ValueError(f"not a saved Formula: expected a dict with format={_FORMAT!r}")
        if d.get("version") != _VERSION:
            raise ValueError(f"unsupported Formula version {d.get('version')!r}; this clsafe reads version {_VERSION}")
        if not isinstance(d.get("parts"), list):
            raise ValueError("saved Formula has no 'parts' list; the file is incomplete or not a clsafe formula")
        return cls(tuple(Part.from_dict(p) for p in d["parts"]), d.get("meta") or {})

    def save(self, path: str | os.PathLike) -> None:
        """Write JSON atomically (temp file in the same folder, then ``os.replace``)."""
        path = os.fspath(path)
        folder = os.path.dirname(os.path.abspath(path))
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".formula-", suffix=".tmp")
        try:
            with os.fdopen(fd, "w") as fh:
                json.dump(self.to_dict(), fh, indent=1)
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Formula":
        with open(path) as fh:
            try:
                d = json.load(fh)
            except json.JSONDecodeError as e:
                raise ValueError(f"{os.fspath(path)} is not valid JSON: {e}") from None
        return cls.from_dict(d)


def _literal_str(row: np.ndarray) -> str:
    ax, ay, b = (float(v) for v in row)
    terms = []
    for c, v in ((ax, "x"), (ay, "y")):
        if c == 0:
            continue
        sign = "-" if c < 0 else "+"
        mag = abs(c)
        t = v if mag == 1 else f"{mag:.4g}*{v}"
        terms.append((sign, t))
    if not terms:
        return f"0 <= {b:.4g}"
    s = ("-" if terms[0][0] == "-" else "") + terms[0][1]
    for sign, t in terms[1:]:
        s += f" {sign} {t}"
    return f"{s} <= {b:.4g}"


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj
