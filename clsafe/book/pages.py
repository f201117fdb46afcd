"""The book's pages: a website built by Sphinx, myst-nb and sphinx-book-theme over the executed chapters.

The runner (:mod:`clsafe.book.runner`) executes the chapters with nbclient; :func:`build_site` then turns the
executed notebooks of ``build/<profile>/`` into the site in that same folder, without executing anything again
(myst-nb's ``nb_execution_mode = "off"``). Sphinx does the shell, the sidebar of chapters, previous / next,
each page's table of contents and the full-text search; what is left here is what Sphinx does not know:

* the sources it reads, staged in ``build/<profile>/.site/``: each executed chapter with a note of its run
  (profile, commit, wall time from ``timings.json``; a failed, stale or unexecuted chapter says so in red, one
  executed at an earlier commit in yellow),
  the landing page (what the book is, the two commands, the chapters' runs and the Summary of ``results.md``),
  and one API page per package (:data:`API_PACKAGES`, written by :func:`write_api_pages` inside Sphinx);
* MathJax 2.7 from the ``jupyter-server-mathjax`` wheel, copied once into ``_static/mathjax/`` (:func:`install_mathjax`),
  so the equations render with no network.

Sphinx runs in a child process (autodoc imports the package, torch with it), on an incremental environment kept in
``.site/.doctrees``: a rebuild reads again only the chapters that changed.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from clsafe.artifacts import atomic_write_text
from clsafe.config import Book, BookError, Profile

__all__ = ["API_PACKAGES", "MATHJAX_DIR", "MATHJAX_PATH", "SITE_DIR", "SiteBuild", "api_page", "build_site",
           "install_mathjax", "setup_sphinx", "stage_sources", "unlisted_notebooks", "write_api_pages"]

#: The packages of the API reference, one page each (``api/clsafe.<name>.html``).
API_PACKAGES = ("envs", "agents", "support", "penalty", "pipeline", "viz", "results")
#: The staged Sphinx sources, inside the build folder (a hidden folder: the served site does not link it).
SITE_DIR = ".site"
#: MathJax's folder inside the site's ``_static/``.
MATHJAX_DIR = "mathjax"
#: Sphinx's ``mathjax_path`` (relative to ``_static/``): MathJax 2.7 with the config the book has always used.
MATHJAX_PATH = f"{MATHJAX_DIR}/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full,Safe"
#: jupyter-server-mathjax ships the HTML-CSS output with the STIX-Web fonts only (else MathJax 404s on its TeX fonts).
MATHJAX2_CONFIG = {
    "HTML-CSS": {"availableFonts": ["STIX-Web"], "preferredFont": "STIX-Web", "webFont": "STIX-Web", "imageFont": None},
    "tex2jax": {"inlineMath": [["\\(", "\\)"]], "displayMath": [["\\[", "\\]"]],
                "processRefs": False, "processEnvironments": False},
    # the hidden MathML for screen readers asks for the TeX fonts, which the wheel does not ship (404s in the console);
    # the menu's "Show Math As" still gives the MathML
    "menuSettings": {"assistiveMML": False},
    "messageStyle": "none",
}
SITE_TIMEOUT = 900.0  # seconds: the Sphinx child's hard limit, a safety net far above a build's time


@dataclass
class SiteBuild:
    """What :func:`build_site` did.

    Attributes:
        out_dir: the site's folder (``index.html`` at its top).
        warnings: Sphinx's warnings, one per line (with ``strict`` any of them fails the build).
        failed: the chapters whose page shows a failed execution.
        stale: the chapters whose executed notebook no longer matches their source.
        earlier: the chapters executed at an earlier commit than the book's (their source unchanged).
        missing: the chapters with no executed notebook (their page is the source, unexecuted).
        unlisted: notebooks in the chapters' folder that book.toml does not list (not in the site).
    """

    out_dir: Path
    warnings: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    stale: list[str] = field(default_factory=list)
    earlier: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    unlisted: list[str] = field(default_factory=list)


def install_mathjax(out_dir: Path) -> Path:
    """Copy MathJax 2.7 (from the ``jupyter-server-mathjax`` wheel) into ``_static/mathjax/``, once (temp, then rename)."""
    import jupyter_server_mathjax

    src = Path(jupyter_server_mathjax.__file__).parent / "static"
    dst = out_dir / "_static" / MATHJAX_DIR
    if not (dst / "MathJax.js").exists():
        dst.parent.mkdir(parents=True, exist_ok=True)
        tmp = dst.parent / f".{MATHJAX_DIR}-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(src, tmp)
        shutil.rmtree(dst, ignore_errors=True)
        os.rename(tmp, dst)
    return dst


def unlisted_notebooks(book: Book) -> list[str]:
    """Notebooks in the chapters' folder that book.toml's chapter list leaves out."""
    listed = {ch.file for ch in book.chapters}
    return sorted(p.name for p in book.src.glob("*.ipynb") if p.name not in listed)


# ---------------------------------------------------------------------------- staging the sources
def _read_timings(out_dir: Path) -> dict[str, Any]:
    try:
        return json.loads((out_dir / "timings.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return {}


def _write_if_changed(path: Path, text: str) -> None:
    """Write only a changed file, so Sphinx's incremental build reads again only what changed."""
    try:
        if path.read_text(encoding="utf-8") == text:
            return
    except FileNotFoundError:
        pass
    atomic_write_text(path, text)


def _code_sources(nb) -> list[str]:
    return [c.source for c in nb.cells if c.cell_type == "code"]


def _failed_cell(nb) -> int | None:
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code" and any(o.get("output_type") == "error" for o in cell.get("outputs", [])):
            return i
    return None


def _title(nb, default: str) -> str:
    for cell in nb.cells:
        if cell.cell_type == "markdown":
            for line in cell.source.splitlines():
                if line.startswith("#"):
                    return line.lstrip("#").strip()
    return default


def _run_note(kind: str, text: str) -> str:
    """A MyST admonition: ``note`` for a chapter as it ran, ``error`` for one the reader must not trust."""
    return f"```{{{kind}}}\n{text}\n```"


def _chapter_record(timings: Mapping[str, Any], file: str) -> Mapping[str, Any]:
    return timings.get("chapters", {}).get(file, {})


def _describe_run(profile: str, rec: Mapping[str, Any]) -> str:
    parts = [f"profile **{profile}**"]
    if rec.get("commit"):
        parts.append(f"commit `{rec['commit']}`")
    if rec.get("finished"):
        parts.append(f"finished {rec['finished']}")
    if "seconds" in rec:
        parts.append(f"wall time {rec['seconds']:.1f} s")
    return ", ".join(parts)


def _stage_chapter(book: Book, ch, out_dir: Path, stage: Path, profile: str, timings: Mapping[str, Any],
                   report: SiteBuild, commit: str) -> tuple[str, str]:
    """Stage one chapter's page; returns its title and the one-line status the landing page shows."""
    import nbformat

    source = nbformat.read(book.src / ch.file, as_version=4)
    executed_path = out_dir / ch.file
    rec = _chapter_record(timings, ch.file)
    if executed_path.exists():
        nb = nbformat.read(executed_path, as_version=4)
        failed = _failed_cell(nb)
        if failed is not None or rec.get("ok") is False:
            where = f" in cell {failed}" if failed is not None else ""
            note = _run_note("error", f"**This chapter failed to execute{where}** ({_describe_run(profile, rec)}). "
                                      "Its outputs stop at the failing cell, shown below with its traceback.")
            status = "FAILED"
            report.failed.append(ch.file)
        elif _code_sources(nb) != _code_sources(source):
            note = _run_note("error", f"**Stale: this chapter's source has changed since it was executed** "
                                      f"({_describe_run(profile, rec)}). Run the book again for current outputs.")
            status = "stale (source changed)"
            report.stale.append(ch.file)
        elif rec.get("commit") and commit and rec["commit"] != commit:
            note = _run_note("warning", f"**Executed at an earlier commit** than the book's ({_describe_run(profile, rec)}; "
                                        f"now `{commit}`): the last run did not execute it again.")
            status = "ok at an earlier commit"
            report.earlier.append(ch.file)
        else:
            note = _run_note("note", f"Executed by `make book`: {_describe_run(profile, rec)}.")
            status = "ok" if rec else "ok (no record in timings.json)"
    else:
        nb = source
        note = _run_note("error", "**Not executed in this build**: the page shows the chapter's source without outputs.")
        status = "not executed"
        report.missing.append(ch.file)
    first = nb.cells[0] if nb.cells else None
    at = 1 if first is not None and first.cell_type == "markdown" and first.source.lstrip().startswith("#") else 0
    nb.cells.insert(at, nbformat.v4.new_markdown_cell(note, id="clsafe-run-note"))  # a fixed id: same text, same file
    nb.metadata.pop("widgets", None)
    _write_if_changed(stage / ch.file, nbformat.writes(nb))
    return _title(nb, ch.stem), status


def _results_summary(out_dir: Path) -> str:
    """The body of the ``## Summary`` section of ``results.md`` (chapter 07), without its heading."""
    try:
        text = (out_dir / "results.md").read_text(encoding="utf-8")
    except FileNotFoundError:
        return "`results.md` is not written yet: chapter 07 writes it.\n"
    m = re.search(r"^## Summary[^\n]*\n(.*?)(?=^## |\Z)", text, flags=re.S | re.M)
    if not m:
        return "`results.md` has no Summary section.\n"
    return m.group(1).strip() + "\n"


def _landing_page(book: Book, prof: Profile, out_dir: Path, rows: list[tuple[Any, str, str]],
                  timings: Mapping[str, Any]) -> str:
    table = ["| chapter | status | profile | commit | wall time |", "|---|---|---|---|---|"]
    for ch, title, status in rows:
        rec = _chapter_record(timings, ch.file)
        seconds = f"{rec['seconds']:.1f} s" if "seconds" in rec else "–"
        table.append(f"| [{title}]({ch.stem}.ipynb) | {status} | {timings.get('profile', prof.name)} "
                     f"| {('`' + rec['commit'] + '`') if rec.get('commit') else '–'} | {seconds} |")
    grid = timings.get("grid")
    grid_line = (f"\nThe grid step before the chapters built {grid.get('built', 0)} artifacts and found "
                 f"{grid.get('cached', 0)} cached in {grid.get('wall_seconds', 0):.0f} s "
                 f"(executor `{grid.get('executor')}`).\n" if grid else "")
    toc = "\n".join(ch.stem for ch, _, _ in rows)
    api = "\n".join(f"api/clsafe.{name}" for name in API_PACKAGES)
    return f"""# {book.title}

{book.description}

This site is the book as `make book` executed it, in the **{prof.name}** profile
({prof.get("description", "")}). Each chapter is a notebook; its page shows the outputs of that run, and its
source `.ipynb` is a download (the button at the top of the page). The [API reference](api/index.md) lists every
public name of the helper package with the thesis's equation or algorithm it implements.

## Two commands

```bash
make book   # .venv and requirements.txt, every chapter (standard profile), this site
make test   # the same set-up, then pytest: unit tests + every chapter in the smoke profile
```

Open the site with `python -m http.server -d build/{prof.name}` and browse <http://localhost:8000>.

## The chapters of this build

{chr(10).join(table)}
{grid_line}
## Summary of the results

From `results.md`, which chapter 07 writes beside this page:

{_results_summary(out_dir)}

```{{toctree}}
:caption: Chapters
:hidden:
:maxdepth: 1

{toc}
```

```{{toctree}}
:hidden:
:maxdepth: 1

api/index
```
"""


def stage_sources(book: Book, prof: Profile, out_dir: Path, commit: str = "") -> tuple[Path, SiteBuild]:
    """Write the Sphinx sources into ``out_dir/.site/``: ``conf.py``, the landing page, the chapters, the API index.

    ``commit``: the book's commit now; a chapter executed at another one says so on its page.
    """
    stage = out_dir / SITE_DIR
    stage.mkdir(parents=True, exist_ok=True)
    report = SiteBuild(out_dir, unlisted=unlisted_notebooks(book))
    timings = _read_timings(out_dir)
    profile = timings.get("profile", prof.name)
    rows = []
    for ch in book.chapters:
        title, status = _stage_chapter(book, ch, out_dir, stage, profile, timings, report, commit)
        rows.append((ch, title, status))
    listed = {ch.file for ch in book.chapters}
    for old in stage.glob("*.ipynb"):  # a chapter book.toml no longer lists leaves the site
        if old.name not in listed:
            old.unlink()
    _write_if_changed(stage / "index.md", _landing_page(book, prof, out_dir, rows, timings))
    api_toc = "\n".join(f"clsafe.{name}" for name in API_PACKAGES)
    (stage / "api").mkdir(exist_ok=True)
    _write_if_changed(stage / "api" / "index.md", f"""# API reference

One page per package of `clsafe`, from the docstrings: each public name with its first line, which names the
thesis's section, equation or algorithm it implements, then its full documentation.

```{{toctree}}
:maxdepth: 1

{api_toc}
```
""")
    _write_if_changed(stage / "conf.py", _conf_py(book))
    return stage, report


def _conf_py(book: Book) -> str:
    return f'''"""Sphinx configuration of the book's site, written by clsafe.book.pages (do not edit: it is rewritten)."""
from clsafe.book.pages import setup_sphinx as setup  # noqa: F401  (the API pages, written when the builder starts)

project = {book.title!r}
author = {", ".join(book.authors)!r}
extensions = ["myst_nb", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.mathjax"]
exclude_patterns = [".doctrees", "jupyter_execute", "**.ipynb_checkpoints"]
nb_execution_mode = "off"
nb_output_stderr = "show"
nb_merge_streams = True
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence"]
myst_update_mathjax = False
mathjax_path = {MATHJAX_PATH!r}
mathjax2_config = {MATHJAX2_CONFIG!r}
autodoc_default_options = {{"members": True, "show-inheritance": True}}
autodoc_member_order = "bysource"
autodoc_typehints = "none"
napoleon_numpy_docstring = False
html_theme = "sphinx_book_theme"
html_title = project
html_copy_source = True
html_sourcelink_suffix = ""
html_show_sphinx = False
html_last_updated_fmt = None
html_context = {{"default_mode": "light"}}  # the theme logs an error on a first visit without it
html_theme_options = {{
    "use_download_button": True,
    "use_fullscreen_button": False,
    "use_repository_button": False,
    "show_toc_level": 2,
    "navigation_with_keys": False,
}}
'''


# ---------------------------------------------------------------------------- the API pages, inside Sphinx
def _kind(obj: Any) -> str:
    import inspect

    if inspect.isclass(obj):
        return "autoexception" if issubclass(obj, BaseException) else "autoclass"
    if callable(obj):
        return "autofunction"
    return "data"


def _data_comment(package: str, name: str, obj: Any) -> str:
    """The ``#:`` comment above a constant where it is defined (a submodule of ``package`` holding the same object)."""
    from sphinx.pycode import ModuleAnalyzer

    for modname, module in sorted(sys.modules.items()):
        if not (modname == package or modname.startswith(package + ".")) or getattr(module, name, None) is not obj:
            continue
        try:
            docs = ModuleAnalyzer.for_module(modname).find_attr_docs()
        except Exception:  # a module without source: no comment to read
            continue
        if ("", name) in docs:
            return "\n".join(docs[("", name)]).strip()
    return ""


def _first_paragraph(text: str) -> str:
    lines = []
    for line in text.strip().splitlines():
        if not line.strip():
            break
        lines.append(line.strip())
    return " ".join(lines)


def api_page(package: str) -> str:
    """The MyST source of one package's API page: its docstring, a table of its public names, their documentation.

    The table gives each name of the package's ``__all__`` with the first paragraph of its docstring (for a
    constant, of the ``#:`` comment where it is defined), where the package's docstrings cite the thesis.
    """
    import importlib
    import inspect
    import textwrap

    module = importlib.import_module(package)
    rows, entries = [], []
    for name in getattr(module, "__all__", []):
        obj = getattr(module, name)
        kind = _kind(obj)
        if kind == "data":
            doc = _data_comment(package, name, obj)
            value = repr(obj)
            entry = f".. py:data:: {name}\n"
            if len(value) <= 80 and "\n" not in value:
                entry += f"   :value: {value}\n"
            entry += "\n" + textwrap.indent(doc or "(a constant of the package)", "   ")
        else:
            doc = inspect.getdoc(obj) or ""
            entry = f".. {kind}:: {name}"
        rows.append(f"   * - :py:obj:`{name}`\n     - {_first_paragraph(doc) or '–'}")
        entries.append(entry)
    table = "\n".join(rows)
    body = "\n\n".join(entries)
    return f"""# `{package}`

```{{eval-rst}}
.. automodule:: {package}
   :no-members:

.. currentmodule:: {package}

.. rubric:: Public names

.. list-table::
   :widths: 25 75

{table}

.. rubric:: Documentation

{body}
```
"""


def write_api_pages(srcdir: Path) -> None:
    """``api/clsafe.<name>.md`` for every package of :data:`API_PACKAGES` (only the changed ones are rewritten)."""
    (srcdir / "api").mkdir(exist_ok=True)
    for name in API_PACKAGES:
        _write_if_changed(srcdir / "api" / f"clsafe.{name}.md", api_page(f"clsafe.{name}"))


def setup_sphinx(app) -> dict:
    """The site's Sphinx hook (``setup`` of the staged ``conf.py``): the API pages, before Sphinx reads its sources."""
    app.connect("builder-inited", lambda app: write_api_pages(Path(app.srcdir)))
    return {"parallel_read_safe": True}


# ---------------------------------------------------------------------------- the build
def build_site(book: Book, prof: Profile, out_dir: str | os.PathLike, *, strict: bool = False,
               stream=None) -> SiteBuild:
    """Build the site from the executed chapters of ``out_dir`` into ``out_dir`` (Sphinx in a child process).

    Parameters:
        book: the book (its chapters and their sources).
        prof: the profile the chapters ran in (the landing page names it).
        out_dir: the build folder: the executed notebooks, ``timings.json`` and ``results.md`` in, the site out.
        strict: any Sphinx warning fails the build (``-W``), as the tests build it.
        stream: where the build's lines go (default stdout).

    Raises :class:`clsafe.config.BookError` when Sphinx fails, with its last lines.
    """
    from clsafe.config import commit_of

    stream = stream or sys.stdout
    out_dir = Path(out_dir)
    install_mathjax(out_dir)
    stage, report = stage_sources(book, prof, out_dir, commit_of(book.root))
    for name in report.unlisted:
        print(f"[site] {book.src.name}/{name} is not in book.toml's chapter list: it is not in the site", file=stream,
              flush=True)
    cmd = [sys.executable, "-m", "sphinx", "-b", "html", "-q", "-j", "1", "-c", str(stage), "-d",
           str(stage / ".doctrees"), str(stage), str(out_dir)]
    if strict:
        cmd[3:3] = ["-W", "--keep-going"]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(book.root), *filter(None, [env.get("PYTHONPATH")])])
    env.setdefault("MPLBACKEND", "Agg")
    try:
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=SITE_TIMEOUT)
    except subprocess.TimeoutExpired:
        raise BookError(f"the site's Sphinx build exceeded {SITE_TIMEOUT:.0f} s") from None
    report.warnings = [ln for ln in proc.stderr.splitlines() if "WARNING" in ln or "ERROR" in ln]
    for line in report.warnings:
        print(f"[site] {line}", file=stream, flush=True)
    if proc.returncode != 0:
        tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-20:])
        raise BookError(f"the site's Sphinx build failed (exit {proc.returncode}):\n{tail}")
    for name in report.failed:
        print(f"[site] {name} failed to execute: its page shows the failing cell", file=stream, flush=True)
    for name in report.stale:
        print(f"[site] {name} is stale: its source changed since it was executed", file=stream, flush=True)
    for name in report.earlier:
        print(f"[site] {name} was executed at an earlier commit: its page says so", file=stream, flush=True)
    for name in report.missing:
        print(f"[site] {name} was not executed: its page shows the source without outputs", file=stream, flush=True)
    return report
