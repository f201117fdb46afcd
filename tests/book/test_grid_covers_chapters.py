"""The grid builds everything a chapter loads: the smoke grid first, then every chapter with a store that only
loads (``run_book(load_only=True)``), as the session's :func:`smoke_book` (``tests/conftest.py``) runs them.

A chapter that asks for an artifact the grid did not build (a stage call missing from
:func:`clsafe.pipeline.needs.book_needs`) fails with :class:`clsafe.artifacts.ArtifactMissing`; the tiny book
below shows that the kernel's store refuses to build.
"""

from __future__ import annotations

import os

import nbformat
import pytest

from clsafe import book, grid

pytestmark = pytest.mark.book


def test_every_chapter_loads_only_what_the_grid_built(smoke_book):
    results = smoke_book.run_all()  # the smoke grid, then each chapter with building forbidden
    failed = {ch: r.error for ch, r in results.items() if not r.ok}
    assert not failed, "a chapter loads what the grid did not build:\n" + "\n\n".join(failed.values())
    prof = smoke_book.book.profile("smoke")
    assert set(smoke_book.grid.status) == {t.name for t in grid.build_dag(prof)}
    assert set(results) == {ch.file for ch in smoke_book.book.chapters}


def _book_of_one_cell(tmp_path, code: str):
    nbdir = tmp_path / "notebooks"
    nbdir.mkdir()
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(code)])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, nbdir / "00_one.ipynb")
    (tmp_path / "book.toml").write_text(
        '[book]\ntitle = "T"\nauthors = ["t"]\ndescription = "d"\nsrc = "notebooks"\n\n'
        '[clsafe]\nchapters = [\n  { file = "00_one.ipynb", timeout = 120 }\n]\n\n'
        '[clsafe.defaults]\n\n[clsafe.profiles.smoke]\ndescription = "s"\n\n'
        '[clsafe.profiles.standard]\ndescription = "st"\n')
    return book.load_book(tmp_path / "book.toml")


@pytest.mark.timeout(300)
def test_a_chapter_that_loads_only_cannot_build(tmp_path, monkeypatch):
    monkeypatch.delenv(book.LOAD_ONLY_ENV, raising=False)
    monkeypatch.setenv(book.ARTIFACTS_ENV, str(tmp_path / "artifacts"))
    code = ("from clsafe import book\n"
            "book.store(book.profile()).get_or_build('note', {'n': 1}, lambda out: (out / 'x').write_text('1'))\n")
    b = _book_of_one_cell(tmp_path, code)
    quiet = open(os.devnull, "w")
    with pytest.raises(book.ChapterFailed, match="ArtifactMissing"):
        book.run_book("smoke", None, tmp_path / "build", book=b, stream=quiet, load_only=True)
    assert book.LOAD_ONLY_ENV not in os.environ
    assert book.run_book("smoke", None, tmp_path / "build", book=b, stream=quiet)[0].ok  # building: it may
    assert book.run_book("smoke", None, tmp_path / "build", book=b, stream=quiet, load_only=True)[0].ok  # now there
