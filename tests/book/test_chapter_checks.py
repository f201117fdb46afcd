"""The reader-facing checks of tests/book/test_chapters.py can fail: a blank figure, a NaN in an
output or a table, a traceback, each on small hand-made inputs (no chapter is run here)."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

import test_chapters as tc


def test_blank_figures_are_caught(tmp_path):
    white = np.full((40, 60, 3), 255, np.uint8)
    Image.fromarray(white).save(tmp_path / "white.png")
    with pytest.raises(AssertionError, match="single colour"):
        tc._assert_not_blank(tmp_path / "white.png")
    speck = white.copy()
    speck[0, 0] = 0  # one dark pixel: still a blank figure
    Image.fromarray(speck).save(tmp_path / "speck.png")
    with pytest.raises(AssertionError, match="almost all one colour"):
        tc._assert_not_blank(tmp_path / "speck.png")
    drawn = white.copy()
    drawn[10:30, 10:50] = (31, 119, 180)
    Image.fromarray(drawn).save(tmp_path / "drawn.png")
    tc._assert_not_blank(tmp_path / "drawn.png")
    frames = [Image.fromarray(white), Image.fromarray(drawn)]
    frames[0].save(tmp_path / "blank.gif", save_all=True, append_images=frames[1:])
    with pytest.raises(AssertionError, match="single colour"):
        tc._assert_not_blank(tmp_path / "blank.gif")  # the first frame is what a reader sees first


@pytest.mark.parametrize("output, has_nan", [
    ({"output_type": "stream", "name": "stdout", "text": ["F1 = nan\n"]}, True),
    ({"output_type": "stream", "name": "stdout", "text": "mean -NaN%\n"}, True),
    ({"output_type": "execute_result", "data": {"text/plain": "array([1., nan])"}}, True),
    ({"output_type": "display_data", "data": {"text/html": "<table><tr><td>NaN</td></tr></table>",
                                              "text/plain": "<IPython.core.display.HTML object>"}}, True),
    ({"output_type": "display_data", "data": {"text/markdown": ["| a |\n", "| nan |\n"]}}, True),
    ({"output_type": "stream", "name": "stdout", "text": "took 12 nanoseconds; banana\n"}, False),
    ({"output_type": "display_data", "data": {"text/html": '<img src="data:image/png;base64,AAnan/nan+0=">'
                                              '<script>if (isNaN(v)) { v = NaN; }</script>'
                                              '<iframe srcdoc="x = NaN"></iframe><b>ok</b>'}}, False),
    ({"output_type": "display_data", "data": {"image/png": "bmFu"}}, False),
])
def test_nan_in_what_a_reader_sees_is_caught(output, has_nan):
    texts = tc._reader_text(output)
    assert any(tc._NAN.search(t) for t in texts) == has_nan, texts


def test_markdown_tables_are_read_row_by_row():
    md = ("# R\n\n## Table A\n\n| a | b |\n|---|---|\n| 1 | x |\n| 2 | y |\n\n## Goals\n\n| goal | met |\n|---|---|\n"
          "| g | yes |\n")
    assert tc._md_tables(md) == {"Table A": [["1", "x"], ["2", "y"]], "Goals": [["g", "yes"]]}


def test_shown_tables_read_a_chapter_table_column_by_column():
    from clsafe.results import table

    md = table(["environment", "macro F1", "data ceiling F1"], [["Environment-1", "0.700", "0.800"],
                                                               ["Environment-2", "0.650", "&ndash;"]])._repr_markdown_()
    nb = {"cells": [{"cell_type": "code", "outputs": [
        {"output_type": "stream", "name": "stdout", "text": "| not | a table |\n"},
        {"output_type": "display_data", "data": {"text/markdown": md.splitlines(keepends=True), "text/plain": md}}]}]}
    shown = tc._shown_tables(nb)
    assert shown == [{"environment": ["Environment-1", "Environment-2"], "macro F1": ["0.700", "0.650"],
                      "data ceiling F1": ["0.800", "–"]}]
    assert [bool(tc._NUMBER.fullmatch(c)) for c in shown[0]["data ceiling F1"]] == [True, False]
