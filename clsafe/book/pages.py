"""The book's pages: each executed chapter as HTML with MathJax served beside it, and ``index.html``.

nbconvert's lab template with every asset local (MathJax 2.7 from the ``jupyter-server-mathjax`` wheel,
no require.js), so the pages render offline; the runner (:mod:`clsafe.book.runner`) writes them.
"""

from __future__ import annotations

import html
import os
from pathlib import Path
from typing import Any, Mapping

from clsafe.artifacts import atomic_write_text
from clsafe.config import Book, Chapter, Profile

__all__ = ["MATHJAX_DIR", "MATHJAX_URL", "install_mathjax", "to_html", "write_index"]


MATHJAX_DIR = "mathjax"
MATHJAX_URL = f"{MATHJAX_DIR}/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full,Safe"
MATHJAX_FONT_CONFIG = (  # jupyter-server-mathjax ships the HTML-CSS output with the STIX-Web fonts only
    '<script type="text/x-mathjax-config">MathJax.Hub.Config({"HTML-CSS": {availableFonts: ["STIX-Web"], '
    'preferredFont: "STIX-Web", webFont: "STIX-Web", imageFont: null}});</script>\n'
)


def install_mathjax(out_dir: Path) -> Path:
    """Copy MathJax 2.7 (from the ``jupyter-server-mathjax`` wheel) next to the pages, so equations render offline."""
    import shutil

    import jupyter_server_mathjax

    src = Path(jupyter_server_mathjax.__file__).parent / "static"
    dst = out_dir / MATHJAX_DIR
    if not (dst / "MathJax.js").exists():
        tmp = out_dir / f".{MATHJAX_DIR}-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(src, tmp)
        shutil.rmtree(dst, ignore_errors=True)
        os.rename(tmp, dst)
    return dst


def to_html(nb, book: Book, chapter: Chapter) -> str:
    """nbconvert's lab template with every asset local: MathJax from ``mathjax/``, no require.js (no widgets here)."""
    from nbconvert import HTMLExporter

    exporter = HTMLExporter(template_name="lab", mathjax_url=MATHJAX_URL, require_js_url="")
    body, _ = exporter.from_notebook_node(nb, resources={"metadata": {"name": f"{book.title}: {chapter.stem}"}})
    nav = f'<nav style="padding:8px 16px;font-family:sans-serif"><a href="index.html">&larr; {html.escape(book.title)}</a></nav>'
    # use the STIX-Web fonts that are there (else MathJax 404s on its TeX fonts)
    body = body.replace('<script src=""></script>', "")  # the empty require.js tag of require_js_url=""
    tag = f'<script src="{MATHJAX_URL}'
    if tag in body:
        body = body.replace(tag, MATHJAX_FONT_CONFIG + tag, 1)
    return _inject_after_body(body, nav) if "<body" in body else nav + body


def _inject_after_body(doc: str, snippet: str) -> str:
    i = doc.find("<body")
    j = doc.find(">", i)
    return doc[: j + 1] + snippet + doc[j + 1 :]


def _chapter_title(nb_path: Path) -> str:
    import nbformat

    nb = nbformat.read(nb_path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "markdown":
            for line in cell.source.splitlines():
                if line.startswith("#"):
                    return line.lstrip("#").strip()
    return nb_path.stem


def write_index(book: Book, prof: Profile, out_dir: Path, results: Mapping[str, Any]) -> Path:
    """``index.html``: the table of contents from book.toml, linking every executed chapter.

    ``results`` maps a chapter's file to its :class:`clsafe.book.runner.ChapterResult` of this run.
    """
    rows = []
    for ch in book.chapters:
        title = html.escape(_chapter_title(book.src / ch.file))
        r = results.get(ch.file)
        if r is None and (out_dir / (ch.stem + ".html")).exists():
            status = "built earlier"
            link = f'<a href="{ch.stem}.html">{title}</a>'
        elif r is None:
            status, link = "not built", title
        else:
            status = f"{'ok' if r.ok else 'FAILED'} in {r.seconds:.0f} s"
            link = f'<a href="{r.html}">{title}</a>'
        rows.append(f"<li>{link} <small>({html.escape(ch.file)}: {status})</small></li>")
    doc = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(book.title)}</title>
<style>body{{font-family:sans-serif;max-width:50em;margin:2em auto;line-height:1.5}} li{{margin:.4em 0}}</style></head>
<body><h1>{html.escape(book.title)}</h1>
<p>{html.escape(book.description)}</p>
<p>Profile: <b>{html.escape(prof.name)}</b> &mdash; {html.escape(str(prof.get("description", "")))}</p>
<h2>Chapters</h2>
<ol start="0" id="toc">
{chr(10).join(rows)}
</ol>
</body></html>
"""
    path = out_dir / "index.html"
    atomic_write_text(path, doc)
    return path
