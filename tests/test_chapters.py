"""Every chapter of the book, executed headless in the smoke profile (issue 2).

The chapters run in book order and share one artifact store, as in ``make book``;
each chapter is its own test so a failure names it. The built smoke book is left in
``build/smoke`` for the browser test.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from clsafe import book

ROOT = Path(__file__).resolve().parent.parent
BOOK = book.load_book(ROOT / "book.toml")
BUILD = ROOT / "build" / "smoke"


@pytest.fixture(scope="module", autouse=True)
def _restore_env():
    saved = {k: os.environ.get(k) for k in (book.PROFILE_ENV, book.ROOT_ENV, book.BUILD_ENV, "PYTHONPATH")}
    yield
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.mark.book
@pytest.mark.parametrize("chapter", [c.file for c in BOOK.chapters])
def test_chapter_runs_in_smoke_profile(chapter):
    results = book.run_book("smoke", [chapter], BUILD, book=BOOK)
    assert results and results[0].ok
    assert (BUILD / chapter).exists() and (BUILD / (Path(chapter).stem + ".html")).exists()
    assert f'href="{Path(chapter).stem}.html"' in (BUILD / "index.html").read_text()


@pytest.mark.book
def test_results_chapter_leaves_a_results_record():
    """Chapter 07 writes results.json / results.md with the goal checks (clsafe.results)."""
    import json

    results = book.run_book("smoke", ["07_results.ipynb"], BUILD, book=BOOK)
    assert results and results[0].ok
    rec = json.loads((BUILD / "results.json").read_text())
    assert rec["profile"] == "smoke"
    assert any(t.startswith("Table 5.5") for t in rec["tables"])
    goals = [g["goal"] for g in rec["goals"]]
    assert any("AverageEpCost <= z" in g for g in goals) and any("AvgEpRet within 15%" in g for g in goals)
    assert "none of these numbers means anything" in (BUILD / "results.md").read_text()
