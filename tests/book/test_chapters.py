"""Every chapter of the book, executed headless in the smoke profile, checked for what a reader sees (issues 2, 20).

The chapters run in book order through the session's :func:`smoke_book` (``tests/conftest.py``):
a fresh temporary build folder and artifact store (``CLSAFE_ARTIFACTS_DIR``) per test session, so
a code change is always exercised, never hidden by agents or formulas an older version cached.
Each chapter is its own test, so a failure names it. For each chapter it checks:

* it ran, and its executed notebook exists (the site built from it is checked in ``test_browser.py``);
* every figure it saves (``save_figure`` PNGs, ``save_gif`` episodes) exists and is not blank
  (more than one colour, and more than a sliver of the image differs from its background);
  every ``save_figure`` / ``save_gif`` call site of the chapter wrote at least one file;
* no cell output holds an error, a traceback or a NaN a reader would see;
* the tables of chapters 03, 04 and 06 show the learned F1 beside the data's ceiling, a number in every row.

``results.md`` (chapter 07) must hold each table with its expected rows, and a second run of
chapter 01 on the same store must reuse its artifacts (the cached path gets its own test).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from clsafe.artifacts import STORE_VERSION
from clsafe import book

ROOT = Path(__file__).resolve().parents[2]
BOOK = book.load_book(ROOT / "book.toml")
SMOKE = BOOK.profile("smoke")
CHAPTERS = [c.file for c in BOOK.chapters]

pytestmark = pytest.mark.book

# "nan" as a word (NaN, nan, -nan, nan%), not inside a longer word such as "nanoseconds"
_NAN = re.compile(r"(?<![A-Za-z_])nan(?![A-Za-z_])", re.IGNORECASE)


def _source(chapter: str) -> str:
    nb = json.loads((ROOT / "notebooks" / chapter).read_text())
    return "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")


def _reader_text(output: dict) -> list[str]:
    """The text a reader sees in one output: streams, plain text, markdown, and HTML with its tags,
    scripts, iframes' inline documents and data URIs removed (those hold code and pixels, not prose)."""
    def text(v) -> str:  # nbformat stores multi-line strings as lists of lines
        return v if isinstance(v, str) else "".join(v)

    if output.get("output_type") == "stream":
        return [text(output.get("text", ""))]
    data = {k: text(v) for k, v in output.get("data", {}).items() if k.startswith("text/")}
    out = [data.get("text/markdown", "")]
    html = data.get("text/html", "")
    if html:
        html = re.sub(r"<script.*?</script>", " ", html, flags=re.S | re.I)
        html = re.sub(r'srcdoc="[^"]*"', " ", html)
        html = re.sub(r"data:[a-z/+.-]+;base64,[A-Za-z0-9+/=]+", " ", html)
        out.append(re.sub(r"<[^>]+>", " ", html))
    elif "text/plain" in data:
        out.append(data["text/plain"])
    return out


def _assert_not_blank(path: Path) -> None:
    from PIL import Image

    img = np.asarray(Image.open(path).convert("RGB"))  # a GIF: its first frame
    colours, counts = np.unique(img.reshape(-1, 3), axis=0, return_counts=True)
    assert len(colours) > 1, f"{path.name} is a single colour {colours[0].tolist()}"
    # the background is the commonest colour; a figure with data draws on more than 0.5 % of the pixels
    assert 1 - counts.max() / counts.sum() > 0.005, f"{path.name} is almost all one colour (blank figure?)"


#: Columns a chapter's tables must show with a number in every row: F1 beside the data's ceiling, so that a reader
#: reads each learned formula against the best its data allows.
_NUMBER_COLUMNS = {
    "03_learning_the_support.ipynb": ["data ceiling F1 (all clean positions)", "data ceiling F1 (its S + 2S points)"],
    "04_divide_and_learn.ipynb": ["data ceiling F1"],
    "06_beyond_the_thesis.ipynb": ["macro F1", "data ceiling F1", "F1 / ceiling"],
}
_NUMBER = re.compile(r"-?\d+(\.\d+)?")


def _shown_tables(nb: dict) -> list[dict[str, list[str]]]:
    """Every Markdown table (:class:`clsafe.results.Table`) among the outputs: column name -> its cells, row by row."""
    shown = []
    for cell in nb["cells"]:
        for out in cell.get("outputs", []):
            md = out.get("data", {}).get("text/markdown", "")
            lines = [ln for ln in (md if isinstance(md, str) else "".join(md)).splitlines() if ln.startswith("|")]
            if len(lines) < 2:
                continue
            header, *rows = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in lines]
            shown.append({h: [r[i] for r in rows[1:]] for i, h in enumerate(header)})  # rows[0] is the --- line
    return shown


@pytest.mark.parametrize("chapter", CHAPTERS)
def test_chapter_runs_and_shows_what_it_should(smoke_book, chapter):
    for earlier in CHAPTERS[: CHAPTERS.index(chapter)]:  # book order, as make book (each runs once a session)
        smoke_book.run(earlier)
    result = smoke_book.run(chapter)
    assert result.ok, result.error
    build = smoke_book.build
    assert (build / chapter).exists()  # its page is the site's, built once for all chapters (test_browser.py)

    figures = smoke_book.figures[chapter]
    src = _source(chapter)
    for ext, call in ((".png", "save_figure("), (".gif", "save_gif(")):
        sites, saved = src.count(call), [p.name for p in figures if p.suffix == ext]
        assert len(saved) >= sites, f"{chapter} has {sites} {call}...) call(s) but wrote {len(saved)} {ext} file(s): {saved}"
    for path in figures:
        assert path.exists() and path.stat().st_size > 0, path
        _assert_not_blank(path)

    nb = json.loads((build / chapter).read_text())
    for i, cell in enumerate(nb["cells"]):
        for out in cell.get("outputs", []):
            assert out.get("output_type") != "error", f"{chapter} cell {i}: {out.get('ename')}: {out.get('evalue')}"
            for text in _reader_text(out):
                assert "Traceback (most recent call last)" not in text, f"{chapter} cell {i} shows a traceback:\n{text[-1500:]}"
                m = _NAN.search(text)
                assert m is None, f"{chapter} cell {i} shows a NaN: ...{text[max(0, m.start() - 200):m.end() + 100]}..."

    for column in _NUMBER_COLUMNS.get(chapter, []):
        cells = [c for t in _shown_tables(nb) if column in t for c in t[column]]
        assert cells, f"{chapter} shows no table with a column {column!r} (or the table has no row)"
        assert all(_NUMBER.fullmatch(c) for c in cells), f"{chapter}: column {column!r} holds non-numbers {cells}"


def _md_tables(text: str) -> dict[str, list[list[str]]]:
    """``## title`` -> the body rows (cells stripped) of the markdown table below it."""
    tables: dict[str, list[list[str]]] = {}
    title = None
    for line in text.splitlines():
        if line.startswith("## "):
            title = line[3:].strip()
            tables[title] = []
        elif title is not None and line.startswith("|"):
            tables[title].append([c.strip() for c in line.strip().strip("|").split("|")])
    return {t: rows[2:] for t, rows in tables.items()}  # drop the header and the --- separator


def test_results_md_holds_every_table_with_its_rows(smoke_book):
    from clsafe import pipeline, thesis

    smoke_book.run_all()
    assert smoke_book.results["07_results.ipynb"].ok, smoke_book.results["07_results.ipynb"].error
    md = (smoke_book.build / "results.md").read_text()
    assert "none of these numbers means anything" in md
    assert _NAN.search(md) is None, "results.md shows a NaN"
    tables = _md_tables(md)
    envs = [thesis.ENV_NAMES[e] for e in SMOKE["envs"]]

    t52 = tables["Table 5.2: PPO-Lagrangian against TRPO-Lagrangian"]
    assert [r[0] for r in t52] == ["PPOLagrangian", "TRPOLagrangian"]

    t53 = tables["Table 5.3: the whole-area procedure, F1 over S"]
    assert t53, "Table 5.3 has no rows: no sample size fitted the clean trajectories"
    allowed = {(e, str(S)) for e in envs for S in SMOKE["sample_sizes"]}
    assert {(r[0], r[1]) for r in t53} <= allowed and len(t53) == len({(r[0], r[1]) for r in t53})

    t54 = tables["Table 5.4: the sub-area variation"]
    regimes = list(pipeline.FORMULA_DATA)  # the sub-area formulas of chapters 04 and 07
    assert [(r[0], r[1]) for r in t54] == [(e, g) for e in envs for g in regimes]

    t55 = tables["Table 5.5: the agents with prior knowledge, against the first agent"]
    labels = list(pipeline.second_agent_variants(SMOKE))
    assert [(r[0], r[1]) for r in t55] == [(e, lab) for e in envs for lab in labels]
    vs_control = tables["Table 5.5: the agents with prior knowledge, against the control"]
    assert [(r[0], r[1]) for r in vs_control] == [(e, lab) for e in envs for lab in labels]
    for r in vs_control:  # every run listed with its training seed; the control itself has no difference to itself
        assert r[3].count("(seed ") == SMOKE["second_agent_repeats"] * len(SMOKE["seeds"])
        assert (r[6] == "–") == (r[1] == pipeline.CONTROL_LABEL)
    agents = (["unconstrained reference (lambda = 0)", "first agent", pipeline.CONTROL_LABEL]
              + [lab for lab in labels if lab != pipeline.CONTROL_LABEL])
    assert [(r[0], r[1]) for r in tables["Summary"]] == [(e, a) for e in envs for a in agents]

    for title, rows in tables.items():
        width = {len(r) for r in rows}
        assert len(width) <= 1, f"{title}: rows of different widths {width}"
        assert all(c for r in rows for c in r), f"{title} has an empty cell"
    goals = tables["Goals"]
    assert goals and all(r[2] in ("yes", "no") for r in goals)
    assert any("first agent: AvgTestCost at most 1.2 z" in r[0] for r in goals)
    assert any("of the unconstrained reference's" in r[0] for r in goals)
    assert any("test steps outside the extents" in r[0] for r in goals)
    assert any("AvgTestCost at most z" in r[0] and "of the first agent's" in r[0] for r in goals)
    assert any("AvgEpRet within 15% of the control's" in r[0] for r in goals)
    assert any("above the control's by more than the runs' spread" in r[0] for r in goals)
    rec = json.loads((smoke_book.build / "results.json").read_text())
    assert rec["profile"] == "smoke" and set(rec["tables"]) == set(tables) - {"Goals"}


def test_a_second_run_reuses_the_cached_artifacts(smoke_book):
    """Chapter 01 run again on the same store loads its agents: no artifact is added or rewritten."""
    smoke_book.run("01_first_agent.ipynb")
    store = smoke_book.artifacts / f"v{STORE_VERSION}" / "smoke"
    before = {p: p.stat().st_mtime_ns for p in store.rglob("meta.json")}
    assert before, "chapter 01 stored no artifact"
    again = smoke_book.run("01_first_agent.ipynb", again=True)
    assert again.ok, again.error
    after = {p: p.stat().st_mtime_ns for p in store.rglob("meta.json")}
    assert after == before, "the cached run added or rewrote artifacts"
