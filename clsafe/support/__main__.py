"""Command line: learn a safe-region formula from any robot's positions, and check points against it.

Beyond the thesis: the sub-area learner of §5.2.1 (Algorithm 4, Eq. 5.2) for data from anywhere, any robot's
positions, not only the book's agents::

    python -m clsafe.support learn POSITIONS [--negatives NEG] --extents X0 Y0 X1 Y1 -o formula.smt2 [--json]
    python -m clsafe.support check formula.smt2 POINTS

``POSITIONS`` and ``POINTS`` are ``.npz`` files (an array named ``positions`` or ``points``, or
the only array in the file) or ``.csv`` files with two numeric columns (x, y) and an optional
header line. ``NEG`` (beyond the thesis) holds the positions where the robot paid cost, certain negatives,
in the same formats (a ``.npz``'s array ``negatives`` first, so a trajectory file of the book serves as it is).
``learn`` writes the formula as SMT-LIB 2 (QF_LRA, true where safe) and, with
``--json``, as the package's JSON next to it (same name, ``.json``); a progress bar runs over
the sub-areas. ``check`` prints one line per point, ``x y safe`` or ``x y unsafe``.

A file that cannot be read, rows with NaN, points outside the extents or an empty file (either
of them) each end the command with one line on stderr naming the problem and exit status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
from clsafe.support import smtlib

__all__ = ["main", "load_points"]


class CliError(Exception):
    """A problem with the user's input: printed as one line, exit status 2."""


def load_points(path: str, what: str = "positions", keys: tuple[str, ...] = ("positions", "points")) -> np.ndarray:
    """The ``(N, 2)`` float64 points of a ``.npz`` or ``.csv`` file; :class:`CliError` on anything else.

    Args:
        path: the file (``.npz``: the first of the arrays ``keys`` it holds, or its only array; ``.csv``:
            two numeric columns, an optional header line).
        what: the name used in error messages.
        keys: the array names looked for in a ``.npz``, in order.
    """
    p = Path(path)
    if not p.is_file():
        raise CliError(f"{what} file {path!r} does not exist")
    suffix = p.suffix.lower()
    if suffix == ".npz":
        try:
            with np.load(p, allow_pickle=False) as z:
                names = list(z.files)
                key = next((k for k in keys if k in names), names[0] if len(names) == 1 else None)
                if key is None:
                    raise CliError(f"{what} file {path!r} holds the arrays {names}; name the (N, 2) array "
                                   f"{keys[0]!r} (or keep a single array)")
                arr = np.asarray(z[key])
        except CliError:
            raise
        except Exception as exc:  # zip / format errors
            raise CliError(f"{what} file {path!r} is not a readable .npz file ({type(exc).__name__}: {exc})") from None
        if arr.dtype.kind not in "fiu":
            raise CliError(f"{what} file {path!r}: array {key!r} is not numeric (dtype {arr.dtype})")
        if arr.size == 0:
            raise CliError(f"{what} file {path!r} is empty: it holds no (x, y) rows")
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise CliError(f"{what} file {path!r}: array {key!r} has shape {arr.shape}; expected (N, 2) x, y columns")
        arr = arr.astype(np.float64)
    elif suffix == ".csv":
        arr = _read_csv(p, what)
    else:
        raise CliError(f"{what} file {path!r} must end in .npz or .csv (two columns x, y)")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        rows = (np.flatnonzero(bad)[:5] + 1).tolist()
        raise CliError(f"{what} file {path!r} has {int(bad.sum())} rows with NaN or inf (data rows {rows}); "
                       "drop them first")
    return arr


def _read_csv(p: Path, what: str) -> np.ndarray:
    try:
        lines = p.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise CliError(f"{what} file {str(p)!r} cannot be read as text ({type(exc).__name__})") from None
    rows = []
    first_data = True
    for n, line in enumerate(lines, start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")]
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            if first_data and not rows:  # a header line
                first_data = False
                continue
            raise CliError(f"{what} file {str(p)!r}, line {n}: {line.strip()!r} is not two numbers x, y") from None
        first_data = False
        if len(vals) != 2:
            raise CliError(f"{what} file {str(p)!r}, line {n}: {len(vals)} columns; expected two (x, y)")
        rows.append(vals)
    if not rows:
        raise CliError(f"{what} file {str(p)!r} is empty: it holds no (x, y) rows")
    return np.asarray(rows, dtype=np.float64)


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}-", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _learn(args) -> int:
    from .formula import check_extents
    from .subareas import learn_support_in_subareas

    X = load_points(args.positions, "positions")
    try:
        extents = check_extents(args.extents)
    except ValueError as exc:
        raise CliError(f"--extents: {exc}") from None
    _inside(X, extents, "positions")
    if len(X) < 2:
        raise CliError(f"positions file {args.positions!r} holds {len(X)} row; at least 2 are needed")
    kwargs = {"seed": args.seed, "dimension": args.dimension, "samples_per_area": args.samples_per_area,
              "progress": not args.quiet}
    if args.negatives is not None:  # beyond the thesis: where cost was paid (a trajectory file's 'negatives')
        from .subareas import NEGATIVE_SETTINGS

        kwargs["negatives"] = _inside(load_points(args.negatives, "negatives", ("negatives", "positions", "points")),
                                      extents, "negatives")
        kwargs.update(NEGATIVE_SETTINGS)
    for name in ("workers", "hops", "rlimit", "timeout"):
        if getattr(args, name) is not None:
            kwargs[name] = getattr(args, name)
    if args.no_sparse_rules:
        kwargs.update(mu_min=None, gap_rule=0.0, hull_grow=None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            f = learn_support_in_subareas(X, extents, **kwargs)
        except ValueError as exc:
            raise CliError(str(exc)) from None
        except RuntimeError as exc:  # a worker died or a solver failed: one line, not a traceback
            print(f"error: {exc}", file=sys.stderr)
            return 1
    for w in caught:
        if not args.quiet:
            print(f"warning: {w.message}", file=sys.stderr)
    target = Path(args.output)
    _atomic_write(target, smtlib.dumps(f))
    written = [str(target)]
    if args.json:
        jpath = target.with_suffix(".json")
        f.save(jpath)
        written.append(str(jpath))
    print(f"learned {len(f.parts)} sub-area formula(s) from {len(X)} positions; wrote {', '.join(written)}")
    return 0


def _inside(P: np.ndarray, extents, what: str) -> np.ndarray:
    """``P`` if every row lies within ``extents``, else a :class:`CliError` naming the rows."""
    x0, y0, x1, y1 = extents
    out = (P[:, 0] < x0) | (P[:, 0] > x1) | (P[:, 1] < y0) | (P[:, 1] > y1)
    if out.any():
        rows = (np.flatnonzero(out)[:5] + 1).tolist()
        raise CliError(f"{int(out.sum())} of {len(P)} {what} lie outside the extents {list(extents)} (data rows "
                       f"{rows}); drop them or widen --extents")
    return P


def _check(args) -> int:

    p = Path(args.formula)
    if not p.is_file():
        raise CliError(f"formula file {args.formula!r} does not exist")
    try:
        f = smtlib.loads(p.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise CliError(f"formula file {args.formula!r} is not an SMT-LIB formula this reader knows: {exc}") from None
    P = load_points(args.points, "points")
    safe = f(P)
    lines = [f"{x!r} {y!r} {'safe' if s else 'unsafe'}" for (x, y), s in zip(P.tolist(), safe.tolist())]
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


def main(argv=None) -> int:
    """Entry point of ``python -m clsafe.support``; returns the exit status."""
    ap = argparse.ArgumentParser(prog="python -m clsafe.support", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    lp = sub.add_parser("learn", help="learn a formula from positive (safe) positions")
    lp.add_argument("positions", help=".npz or .csv file of (x, y) positions the robot visited safely")
    lp.add_argument("--extents", nargs=4, type=float, required=True, metavar=("X0", "Y0", "X1", "Y1"),
                    help="the area the formula covers")
    lp.add_argument("-o", "--output", required=True, help="SMT-LIB file to write (e.g. formula.smt2)")
    lp.add_argument("--json", action="store_true", help="also write the formula as JSON (same name, .json)")
    lp.add_argument("--negatives", default=None, metavar="NEG",
                    help=".npz or .csv file of (x, y) positions where the robot paid cost (certain negatives; a "
                         ".npz's array 'negatives', e.g. a trajectory file, or 'positions'); beyond the thesis")
    lp.add_argument("--seed", type=int, default=0)
    lp.add_argument("--dimension", type=float, default=1.0, help="minimal sub-area side (Algorithm 4)")
    lp.add_argument("--samples-per-area", type=int, default=200, help="|S_j| per sub-area")
    lp.add_argument("--workers", type=int, default=None, help="worker processes (default: the learner's)")
    lp.add_argument("--hops", type=int, default=None, help="Algorithm 1 hops per sub-area (default: the learner's)")
    lp.add_argument("--rlimit", type=int, default=None,
                    help="z3 resource budget per hop, deterministic (default: the learner's)")
    lp.add_argument("--timeout", type=float, default=None,
                    help="wall-clock safety net per hop in seconds (default: the learner's)")
    lp.add_argument("--no-sparse-rules", action="store_true",
                    help="the thesis's mu search and negatives: no mu floor, no chance-gap rule, no hull cut")
    lp.add_argument("--quiet", action="store_true", help="no progress bar and no warnings")
    cp_ = sub.add_parser("check", help="say for each point whether a formula calls it safe")
    cp_.add_argument("formula", help="SMT-LIB file written by 'learn'")
    cp_.add_argument("points", help=".npz or .csv file of (x, y) points")
    args = ap.parse_args(argv)
    try:
        return _learn(args) if args.command == "learn" else _check(args)
    except CliError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
