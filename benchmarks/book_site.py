"""Cost of the book's website: the Sphinx site against the nbconvert pages it replaced, on the same executed chapters.

Prints one JSON object; the baseline is measured in the same run, on a copy of the same build folder:

* ``nbconvert_pages_s`` -- the page step the book had before the site: each executed chapter exported by
  nbconvert's lab template (MathJax local, no require.js), as ``clsafe.book.pages.to_html`` did, plus a
  link list as index;
* ``site_s`` -- :func:`clsafe.book.pages.build_site` from scratch (a fresh ``.site/`` and doctrees: the first
  ``make book`` of a build folder); ``site_again_s`` -- the same call again with nothing changed, and
  ``site_one_chapter_s`` after one chapter's notebook changed (``make book --chapters NN``);
* ``delta_s`` -- ``site_s - nbconvert_pages_s``, what ``make book`` pays for the site;
* ``page_bytes`` -- per chapter, the HTML bytes a reader loads before MathJax: the nbconvert page (all images
  inline) against the site's page plus the images it links from ``_images/``; ``theme_bytes`` -- the site's
  ``_static/`` less MathJax (the theme, its fonts, Sphinx's search), loaded once and cached.

One run of each (a site build takes tens of seconds). Usage:
``python benchmarks/book_site.py BUILD_DIR [--profile smoke]``, BUILD_DIR an executed book (``make book``'s
``build/<profile>/``); it is copied, never written.
"""

from __future__ import annotations

import argparse
import html
import io
import json
import re
import shutil
import tempfile
import time
from pathlib import Path


def _nbconvert_pages(book, out: Path) -> None:
    """The page step before the site: nbconvert's lab template per chapter, MathJax beside it, a list as index."""
    import nbformat
    from nbconvert import HTMLExporter

    exporter = HTMLExporter(template_name="lab", mathjax_url="mathjax/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full,Safe",
                            require_js_url="")
    links = []
    for ch in book.chapters:
        path = out / ch.file
        if not path.exists():
            continue
        body, _ = exporter.from_notebook_node(nbformat.read(path, as_version=4))
        (out / f"{ch.stem}.html").write_text(body, encoding="utf-8")
        links.append(f'<li><a href="{ch.stem}.html">{html.escape(ch.stem)}</a></li>')
    (out / "index.html").write_text(f"<html><body><ol>{''.join(links)}</ol></body></html>", encoding="utf-8")


def _page_bytes(page: Path) -> int:
    """The page's HTML plus the local images it links (``<img src="...">`` not inline)."""
    text = page.read_text(encoding="utf-8", errors="replace")
    total = len(text.encode("utf-8"))
    for src in set(re.findall(r'<img[^>]+src="([^"]+)"', text)):
        if src.startswith("data:") or "://" in src:
            continue
        img = page.parent / src
        if img.is_file():
            total += img.stat().st_size
    return total


def _tree_bytes(folder: Path, skip: str | None = None) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file() and not (skip and skip in p.parts))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("build", type=Path, help="an executed book's build folder (copied, never written)")
    parser.add_argument("--profile", default="smoke")
    args = parser.parse_args()

    from clsafe import book as book_mod
    from clsafe.book.pages import build_site

    book = book_mod.load_book()
    prof = book.profile(args.profile)
    keep = ("*.ipynb", "timings.json", "results.md", "results.json")
    with tempfile.TemporaryDirectory(prefix="clsafe-site-bench-") as tmp:
        base, site = Path(tmp) / "nbconvert", Path(tmp) / "site"
        for folder in (base, site):
            folder.mkdir()
            for pattern in keep:
                for p in args.build.glob(pattern):
                    shutil.copy2(p, folder / p.name)
            if (args.build / "figures").is_dir():
                shutil.copytree(args.build / "figures", folder / "figures")

        t = time.perf_counter()
        _nbconvert_pages(book, base)
        nbconvert_s = time.perf_counter() - t

        t = time.perf_counter()
        report = build_site(book, prof, site, stream=io.StringIO())
        site_s = time.perf_counter() - t
        t = time.perf_counter()
        build_site(book, prof, site, stream=io.StringIO())
        again_s = time.perf_counter() - t
        import nbformat

        first = site / book.chapters[0].file
        nb = nbformat.read(first, as_version=4)
        nb.metadata["clsafe_bench"] = "touched"  # a rerun chapter: new notebook, same cells
        nbformat.write(nb, first)
        t = time.perf_counter()
        build_site(book, prof, site, stream=io.StringIO())
        one_s = time.perf_counter() - t

        pages = {}
        for ch in book.chapters:
            old, new = base / f"{ch.stem}.html", site / f"{ch.stem}.html"
            if old.exists() and new.exists():
                pages[ch.stem] = {"nbconvert": _page_bytes(old), "site": _page_bytes(new)}
        print(json.dumps({
            "profile": args.profile,
            "chapters": len(pages),
            "nbconvert_pages_s": round(nbconvert_s, 2),
            "site_s": round(site_s, 2),
            "site_again_s": round(again_s, 2),
            "site_one_chapter_s": round(one_s, 2),
            "delta_s": round(site_s - nbconvert_s, 2),
            "sphinx_warnings": len(report.warnings),
            "page_bytes": pages,
            "page_bytes_total": {"nbconvert": sum(p["nbconvert"] for p in pages.values()),
                                 "site": sum(p["site"] for p in pages.values())},
            "theme_bytes": _tree_bytes(site / "_static", skip="mathjax"),
            "search_index_bytes": (site / "searchindex.js").stat().st_size,
        }, indent=2))


if __name__ == "__main__":
    main()
