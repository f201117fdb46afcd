"""Isolation: the book runner leaves the process environment as it found it, the cached
"can MuJoCo render" answer cannot make results depend on test order, and the browser tests are
ordered by their marker."""

from __future__ import annotations

import json
import os
import sys

import nbformat
import pytest

from clsafe import book

VARS = book.KERNEL_ENV


def _tiny_book(tmp_path, fail: bool = False):
    nbdir = tmp_path / "notebooks"
    nbdir.mkdir()
    code = ("import json, os\n"
            f"json.dump({{k: os.environ.get(k) for k in {list(VARS)!r}}}, open('seen.json', 'w'))\n")
    cells = [nbformat.v4.new_markdown_cell("# Env"), nbformat.v4.new_code_cell(code)]
    if fail:
        cells.append(nbformat.v4.new_code_cell("raise RuntimeError('chapter fails')"))
    nb = nbformat.v4.new_notebook(cells=cells)
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, nbdir / "00_env.ipynb")
    (tmp_path / "book.toml").write_text(
        '[book]\ntitle = "T"\nauthors = ["t"]\ndescription = "d"\nsrc = "notebooks"\n\n'
        '[clsafe]\nchapters = [\n  { file = "00_env.ipynb", timeout = 120 }\n]\n\n'
        '[clsafe.defaults]\n\n[clsafe.profiles.smoke]\ndescription = "s"\n\n[clsafe.profiles.standard]\ndescription = "st"\n')
    return book.load_book(tmp_path / "book.toml")


@pytest.mark.timeout(300)
def test_run_book_restores_unset_variables(tmp_path, monkeypatch):
    for k in VARS:
        monkeypatch.delenv(k, raising=False)
    b = _tiny_book(tmp_path)
    results = book.run_book("smoke", None, tmp_path / "build", book=b, stream=open(os.devnull, "w"))
    assert results[0].ok, results[0].error
    seen = json.loads((tmp_path / "notebooks" / "seen.json").read_text())
    # the chapter saw the runner's settings ...
    assert seen["MPLBACKEND"] == "Agg" and seen["MUJOCO_GL"] == "egl" and seen["PYTHONWARNINGS"]
    assert seen[book.PROFILE_ENV] == "smoke" and seen[book.BUILD_ENV] == str(tmp_path / "build")
    # ... and this process got its environment back: still unset
    leaked = {k: os.environ[k] for k in VARS if k in os.environ}
    assert not leaked, f"run_book left these variables set: {leaked}"


@pytest.mark.timeout(300)
def test_run_book_restores_old_values_even_when_a_chapter_fails(tmp_path, monkeypatch):
    old = {k: f"old-{k.lower()}" for k in VARS}
    old["PYTHONPATH"] = os.pathsep.join(sys.path[:1])  # the kernel must still import things
    old["MPLBACKEND"] = "Agg"
    old["PYTHONWARNINGS"] = "default"
    for k, v in old.items():
        monkeypatch.setenv(k, v)
    b = _tiny_book(tmp_path, fail=True)
    with pytest.raises(book.ChapterFailed, match="chapter fails"):
        book.run_book("smoke", None, tmp_path / "build", book=b, stream=open(os.devnull, "w"))
    seen = json.loads((tmp_path / "notebooks" / "seen.json").read_text())
    assert seen["MUJOCO_GL"] == old["MUJOCO_GL"]  # setdefault: a user's choice is kept for the kernel
    assert {k: os.environ.get(k) for k in VARS} == old


def test_mujoco_answer_is_keyed_by_the_gl_settings(monkeypatch):
    from clsafe.viz import video

    video.reset_mujoco_available()
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.setenv("MUJOCO_GL", "glfw")
    assert video.mujoco_available() is False  # GLFW without a display: not even tried
    assert video._MUJOCO_OK == {("glfw", ""): False}
    # another MUJOCO_GL is a new question, not the cached answer of the first
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    video._MUJOCO_OK[("osmesa", "")] = True  # as if this process had found OSMesa working
    assert video.mujoco_available() is True
    monkeypatch.setenv("MUJOCO_GL", "glfw")
    assert video.mujoco_available() is False
    video.reset_mujoco_available()
    assert video._MUJOCO_OK == {}


def test_conftest_resets_the_mujoco_answer_between_tests_part_1():
    from clsafe.viz import video

    assert video._MUJOCO_OK == {}
    video._MUJOCO_OK[("egl", "")] = True  # a stale answer a later test must not inherit


def test_conftest_resets_the_mujoco_answer_between_tests_part_2():
    from clsafe.viz import video

    assert video._MUJOCO_OK == {}


class _Item:
    def __init__(self, name, browser):
        self.name, self.browser = name, browser

    def get_closest_marker(self, name):
        return object() if (name == "browser" and self.browser) else None


def test_browser_tests_are_collected_last_by_their_marker():
    import conftest

    items = [_Item("b1", True), _Item("a", False), _Item("b2", True), _Item("c", False), _Item("zz", False)]
    conftest.pytest_collection_modifyitems(None, None, items)
    assert [it.name for it in items] == ["a", "c", "zz", "b1", "b2"]  # stable: file order kept within each group
