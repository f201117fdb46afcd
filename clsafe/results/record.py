"""The book's results record: tables as chapters show them, and ``results.json`` / ``results.md``.

Chapter 07 ("Results") calls :func:`write_results` at its end, so every run of the book leaves
``build/<profile>/results.json`` and ``results.md`` next to the HTML. The README quotes ``results.md``
of a standard run rather than numbers typed by hand.
"""

from __future__ import annotations

import html
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from clsafe.artifacts import atomic_write_json, atomic_write_text

__all__ = ["markdown_table", "mean_std", "table", "Table", "write_results"]

_TAG = re.compile(r"<[^>]+>")



def mean_std(values: Sequence[Any], fmt: str = "{:.3f}") -> str:
    """``"mean ± sample std"`` (ddof 1) of the finite ``values`` as a table cell; the value alone for one,
    ``"–"`` for none. The spread is printed without a sign even when ``fmt`` has one (``"{:+.3f}"``)."""
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    if not v:
        return "\u2013"
    mean = sum(v) / len(v)
    if len(v) == 1:
        return fmt.format(mean)
    std = math.sqrt(sum((x - mean) ** 2 for x in v) / (len(v) - 1))
    return f"{fmt.format(mean)} \u00b1 {fmt.replace('+', '').format(std)}"


def _plain(cell: Any) -> str:
    """An HTML table cell as plain Markdown text (entities decoded, tags dropped, pipes escaped)."""
    return html.unescape(_TAG.sub("", str(cell))).replace("|", "\\|").strip()


def markdown_table(header: Sequence[Any], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub-flavoured Markdown table; every row must have as many cells as ``header``."""
    if not header:
        raise ValueError("markdown_table: header must name at least one column")
    for i, r in enumerate(rows):
        if len(r) != len(header):
            raise ValueError(f"markdown_table: row {i} has {len(r)} cells, the header has {len(header)}")
    lines = ["| " + " | ".join(_plain(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_plain(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


class Table:
    """A table as a chapter shows it: :func:`markdown_table` of ``header`` and ``rows``, under an optional caption.

    Jupyter displays it through ``_repr_markdown_`` (nbconvert turns it into an HTML table); its ``repr`` is the
    same Markdown, so it also reads as text. Cells may hold HTML entities (``&ndash;``), which are decoded.

    Args:
        header: the column names.
        rows: the rows, each with as many cells as ``header``.
        caption: a line of Markdown shown above the table (may be empty).
        title: the table's name in ``results.md`` (:func:`write_results`); not shown in the chapter, whose
            heading names it.
    """

    def __init__(self, header: Sequence[Any], rows: Sequence[Sequence[Any]], caption: str = "",
                 title: str = "") -> None:
        self.header = list(header)
        self.rows = [list(r) for r in rows]
        self.caption = str(caption)
        self.title = str(title)
        self.markdown = markdown_table(self.header, self.rows)

    def _repr_markdown_(self) -> str:
        return f"{self.caption}\n\n{self.markdown}" if self.caption else self.markdown

    def __repr__(self) -> str:
        return self._repr_markdown_()


def table(header: Sequence[Any], rows: Sequence[Sequence[Any]], caption: str = "", title: str = "") -> Table:
    """The one table helper of every chapter: a :class:`Table` to end a cell with (or pass to ``display``)."""
    return Table(header, rows, caption, title)


def write_results(out_dir: str | Path, *, profile: str,
                  tables: Mapping[str, tuple[Sequence, Sequence]] | Sequence[Table],
                  goals: Sequence[Mapping[str, Any]] = (), context: Mapping[str, Any] | None = None) -> tuple[Path, Path]:
    """Write ``results.json`` and ``results.md`` into ``out_dir`` (each written to a temp file, then renamed).

    Args:
        out_dir: usually :func:`clsafe.book.build_dir` of the profile.
        profile: the profile's name (the smoke profile's numbers are marked as meaningless).
        tables: title -> ``(header, rows)``, or :class:`Table` objects with a ``title``, the chapter's tables
            (cells may hold HTML entities).
        goals: the output of :func:`goal_checks`.
        context: extra facts to record (environments, seeds, budgets).

    Returns:
        The paths of the JSON and the Markdown file.
    """
    if not isinstance(tables, Mapping):
        untitled = [i for i, t in enumerate(tables) if not getattr(t, "title", "")]
        if untitled:
            raise ValueError(f"write_results: tables {untitled} have no title; make them with table(..., title=...)")
        tables = {t.title: (t.header, t.rows) for t in tables}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    record = {"profile": profile, "context": dict(context or {}),
              "tables": {t: {"header": [_plain(h) for h in hd], "rows": [[_plain(c) for c in r] for r in rows]}
                         for t, (hd, rows) in tables.items()},
              "goals": [dict(g) for g in goals]}
    md = [f"# Results of the `{profile}` profile", ""]
    if profile == "smoke":
        md += ["The smoke profile's budgets are tiny: none of these numbers means anything.", ""]
    if context:
        md += ["; ".join(f"{k}: {v}" for k, v in context.items()), ""]
    for title, (hd, rows) in tables.items():
        md += [f"## {title}", "", markdown_table(hd, rows), ""]
    if goals:
        md += ["## Goals", "", markdown_table(["goal", "measured", "met"],
                                              [[g["goal"], g["measured"], "yes" if g["met"] else "no"] for g in goals]), ""]
    jpath, mpath = out / "results.json", out / "results.md"
    atomic_write_json(jpath, record)
    atomic_write_text(mpath, "\n".join(md))
    return jpath, mpath
