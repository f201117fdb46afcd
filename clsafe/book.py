"""The book: the chapters' face on ``book.toml`` (:mod:`clsafe.config`), the headless nbclient runner.

Chapters never hard-code a budget: they call :func:`profile`, which reads the ``CLSAFE_PROFILE``
environment variable (default ``standard``); :func:`store`, :func:`build_dir` and :func:`figures_dir`
are :mod:`clsafe.config`'s, named here for the chapters.

Command line::

    python -m clsafe.book run [--profile P] [--chapters 01,02] [--build-dir DIR]
                              [--executor local|ray] [--address auto|HOST:PORT] [--workers N] [--grid-only]
    python -m clsafe.book plan [--profile P] [--workers N]
    python -m clsafe.book validate
    python -m clsafe.book list

The runner executes each chapter with nbclient (kernel ``python3``, working
directory ``notebooks/``, an explicit per-chapter wall-clock limit), always writes
the executed notebook and its HTML under ``build/<profile>/`` -- in a ``finally``,
so a failed chapter can be read -- and writes an ``index.html`` table of contents.
A failing cell fails the run with exit status 1, naming the chapter and the cell.

With ``--executor`` the run first builds every artifact the chapters need as the grid of
:mod:`clsafe.grid` -- ``local``: the embedded process pool of ``--workers`` processes; ``ray``: Ray
core tasks on an embedded Ray (no ``--address``) or on a cluster (``--address auto`` or
``HOST:PORT``) -- and then executes the chapters, which find everything in the store. Without
``--executor`` the chapters build what they miss themselves, one stage after another. ``plan`` prints the grid:
tasks and core-hours per stage (the cost model of ``clsafe/grid_costs.json``) and the wall time
for N workers.
"""

from __future__ import annotations

import argparse
import html
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

# the config's names the chapters and the tests take from here (``book.profile``, ``book.Profile``, ``book.store``, ...)
from clsafe.config import (ARTIFACTS_ENV, BUILD_ENV, DEFAULT_PROFILE, PROFILE_ENV, PROFILE_OWN_KNOBS, ROOT_ENV, Book,
                           BookError, Chapter, Profile, build_dir, figures_dir, find_root, read_book, store)

__all__ = [
    "Book",
    "BookError",
    "Chapter",
    "Profile",
    "ChapterFailed",
    "find_root",
    "load_book",
    "profile",
    "store",
    "build_dir",
    "figures_dir",
    "run_book",
    "build_grid",
    "main",
]


class ChapterFailed(RuntimeError):
    """A chapter failed during execution; the message names the chapter and the cell."""


def _check_second_agents(prof: Profile) -> None:
    """A profile's ``second_agents`` list, checked as :func:`clsafe.pipeline.second_agent_variants` reads it."""
    from clsafe import pipeline  # the pipeline imports no torch at module level, so validation stays light

    try:
        pipeline.second_agent_variants(prof)
    except (TypeError, ValueError) as e:
        raise BookError(f"book.toml: profile {prof.name!r}: {e}") from None


def load_book(path: str | os.PathLike | None = None) -> Book:
    """Read and validate book.toml: the chapters, and each profile as ``[clsafe.defaults]`` plus its overrides.

    Raises :class:`BookError` naming the key for a missing chapter, a profile that overrides a knob the
    defaults lack (or changes its kind), a profile without its own description (:func:`clsafe.config.read_book`),
    and an invalid ``second_agents`` entry (checked by :func:`clsafe.pipeline.second_agent_variants`).
    """
    book = read_book(path)
    for prof in book.profiles.values():
        if "second_agents" in prof:
            _check_second_agents(prof)
    return book


def profile(name: str | None = None) -> Profile:
    """The active profile: ``name``, else ``$CLSAFE_PROFILE``, else ``standard``."""
    return load_book().profile(name)


# ---------------------------------------------------------------------------- running
@dataclass
class ChapterResult:
    chapter: Chapter
    ok: bool
    seconds: float
    error: str = ""
    html: str = ""


def _execute(book: Book, chapter: Chapter, prof: Profile, out_dir: Path, timeout_scale: float) -> ChapterResult:
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError

    src = book.src / chapter.file
    nb = nbformat.read(src, as_version=4)
    limit = chapter.timeout * timeout_scale
    deadline = time.monotonic() + limit
    current: dict[str, Any] = {"index": None}

    def on_cell_start(cell, cell_index):  # nbclient hook
        current["index"] = cell_index

    client = NotebookClient(
        nb,
        kernel_name="python3",
        timeout_func=lambda cell: max(1.0, deadline - time.monotonic()),
        resources={"metadata": {"path": str(book.src)}},
        allow_errors=False,
        on_cell_start=on_cell_start,
    )
    t0 = time.perf_counter()
    error = ""
    try:
        client.execute()
    except CellTimeoutError:
        error = f"chapter {chapter.file} exceeded its {limit:.0f} s limit in cell {current['index']}\n" + _cell_source(nb, current["index"])
    except CellExecutionError as e:
        error = f"chapter {chapter.file} failed in cell {current['index']}:\n" + _cell_source(nb, current["index"]) + "\n" + str(e)
    except DeadKernelError as e:
        error = f"chapter {chapter.file}: the kernel died in cell {current['index']} ({e})"
    except Exception as e:  # anything else (kernel start, I/O) must still write the notebook
        error = f"chapter {chapter.file} could not run: {type(e).__name__}: {e}"
    finally:
        seconds = time.perf_counter() - t0
        out_nb = out_dir / chapter.file
        _write_atomic(out_nb, nbformat.writes(nb))
        html_name = chapter.stem + ".html"
        _write_atomic(out_dir / html_name, _to_html(nb, book, chapter))
    return ChapterResult(chapter, not error, seconds, error, html_name)


def _cell_source(nb, index: int | None) -> str:
    if index is None or index >= len(nb.cells):
        return ""
    src = nb.cells[index].source
    lines = src.splitlines()
    shown = "\n".join("    " + ln for ln in lines[:15]) + ("\n    ..." if len(lines) > 15 else "")
    return f"  cell {index} source:\n{shown}"


def _write_atomic(path: Path, text: str) -> None:
    from clsafe.artifacts import atomic_write_text

    atomic_write_text(path, text)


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


def _to_html(nb, book: Book, chapter: Chapter) -> str:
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


def write_index(book: Book, prof: Profile, out_dir: Path, results: dict[str, ChapterResult]) -> Path:
    """``index.html``: the table of contents from book.toml, linking every executed chapter."""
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
    _write_atomic(path, doc)
    return path


def _write_timings(out_dir: Path, prof: Profile, results: dict[str, ChapterResult], total: float) -> None:
    """``timings.json``: wall seconds per chapter of this run, merged with earlier runs of other chapters."""
    import json

    from clsafe.artifacts import atomic_write_json

    path = out_dir / "timings.json"
    try:
        old = json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        old = {}
    chapters = dict(old.get("chapters", {}))
    for name, r in results.items():
        chapters[name] = {"seconds": round(r.seconds, 1), "ok": r.ok}
    record = {"profile": prof.name, "chapters": chapters,
              "total_seconds": round(sum(c["seconds"] for c in chapters.values()), 1),
              "last_run_seconds": round(total, 1)}
    if old.get("profile") == prof.name and "grid" in old:  # the grid step of `run --executor` (build_grid)
        record["grid"] = old["grid"]
    atomic_write_json(path, record)


def _write_grid_timings(out_dir: Path, prof: Profile, result, executor: str, workers: int | None) -> None:
    """``timings.json``'s ``grid`` entry: the grid step's wall seconds and the seconds of the tasks it built, per stage."""
    import json

    from clsafe.artifacts import atomic_write_json

    path = out_dir / "timings.json"
    try:
        old = json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        old = {}
    if old.get("profile") != prof.name:
        old = {"profile": prof.name, "chapters": {}}
    by_stage: dict[str, dict] = {}
    for name, status in result.status.items():
        if status != "built":
            continue
        stage = by_stage.setdefault(name.split(" ", 1)[0], {"tasks": 0, "task_seconds": 0.0})
        stage["tasks"] += 1
        stage["task_seconds"] += float(result.seconds.get(name, 0.0))
    for stage in by_stage.values():  # summed unrounded: a stage of millisecond tasks must not record 0
        stage["task_seconds"] = round(stage["task_seconds"], 3)
    old["grid"] = {"executor": executor, "workers": workers, "wall_seconds": round(result.wall_seconds, 1),
                   "built": sum(s["tasks"] for s in by_stage.values()),
                   "cached": sum(1 for st in result.status.values() if st != "built"), "stages": by_stage}
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, old)


def run_book(profile_name: str | None = None, chapters: Sequence[str] | None = None, build: str | os.PathLike | None = None,
             *, book: Book | None = None, stream=None) -> list[ChapterResult]:
    """Execute chapters in order; raises :class:`ChapterFailed` on the first failing chapter."""
    stream = stream or sys.stdout
    book = book or load_book()
    prof = book.profile(profile_name)
    selected = book.select(chapters)
    out_dir = Path(build) if build is not None else book.root / "build" / prof.name
    out_dir.mkdir(parents=True, exist_ok=True)
    install_mathjax(out_dir)
    saved = {k: os.environ.get(k) for k in KERNEL_ENV}  # restored when the run ends, however it ends
    # the kernels inherit these: the chapters see the same profile, root and build folder
    os.environ[PROFILE_ENV] = prof.name
    os.environ[ROOT_ENV] = str(book.root)
    os.environ[BUILD_ENV] = str(out_dir)
    os.environ["PYTHONPATH"] = os.pathsep.join([str(book.root), *filter(None, [os.environ.get("PYTHONPATH")])])
    os.environ.setdefault("MPLBACKEND", "Agg")
    # tqdm.auto falls back to text bars without ipywidgets; its warning about that is noise in the book
    os.environ.setdefault("PYTHONWARNINGS", "ignore:IProgress not found")
    # MuJoCo's offscreen renderer for the episode videos where EGL exists; clsafe.viz falls back to top-down
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        return _run_chapters(book, prof, selected, out_dir, stream)
    finally:
        _restore_environ(saved)


#: The environment variables :func:`run_book` sets for the chapter kernels (and restores afterwards).
KERNEL_ENV = (PROFILE_ENV, ROOT_ENV, BUILD_ENV, "PYTHONPATH", "MPLBACKEND", "PYTHONWARNINGS", "MUJOCO_GL")


def _restore_environ(saved: dict[str, str | None]) -> None:
    """Put back the variables of ``saved``: their old values, or unset where they were unset."""
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


def _run_chapters(book: Book, prof: Profile, selected, out_dir: Path, stream) -> list[ChapterResult]:
    """The chapter loop of :func:`run_book`, in the environment it has set."""
    scale = float(prof.get("timeout_scale", 1.0))
    results: dict[str, ChapterResult] = {}
    t_all = time.perf_counter()
    print(f"[book] profile {prof.name}: {len(selected)} chapter(s) -> {out_dir}", file=stream, flush=True)
    try:
        for i, ch in enumerate(selected, 1):
            print(f"[book] ({i}/{len(selected)}) {ch.file} (limit {ch.timeout * scale:.0f} s) ...", file=stream, flush=True)
            r = _execute(book, ch, prof, out_dir, scale)
            results[ch.file] = r
            print(f"[book] ({i}/{len(selected)}) {ch.file} {'ok' if r.ok else 'FAILED'} in {r.seconds:.1f} s", file=stream, flush=True)
            if not r.ok:
                raise ChapterFailed(r.error)
    finally:
        write_index(book, prof, out_dir, results)
        _write_timings(out_dir, prof, results, time.perf_counter() - t_all)
    print(f"[book] done in {time.perf_counter() - t_all:.1f} s; open with: python -m http.server -d {out_dir}", file=stream, flush=True)
    return list(results.values())


def build_grid(prof: Profile, executor: str = "local", *, address: str | None = None, workers: int | None = None,
               stream=None, build: str | os.PathLike | None = None):
    """Build every artifact the chapters of ``prof`` need through an executor (:mod:`clsafe.grid`).

    Parameters:
        prof: the profile.
        executor: ``local`` (embedded process pool) or ``ray``.
        address: Ray only: None (embedded Ray), ``auto`` or ``HOST:PORT``.
        workers: local: processes (default the profile's ``agent_workers``); ray: most tasks in flight.
        build: the build folder whose ``timings.json`` records the grid step (default ``build/<profile>/``).
    """
    from clsafe import grid
    from clsafe.executors import make_executor

    if workers is not None and workers < 1:
        raise BookError(f"--workers must be >= 1, got {workers}")
    if executor == "local" and workers is None:
        workers = int(prof.get("agent_workers", 1))
    try:
        ex = make_executor(executor, workers=workers, address=address)
    except ValueError as e:
        raise BookError(str(e)) from None
    try:
        result = grid.run_grid(prof, ex, stream=stream)
    except grid.GridTaskFailed as e:
        raise ChapterFailed(str(e)) from None
    finally:
        ex.close()
    _write_grid_timings(Path(build) if build is not None else find_root() / "build" / prof.name, prof, result, executor,
                        workers)
    return result


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m clsafe.book", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    p_run = sub.add_parser("run", help="execute the chapters headless and write build/<profile>/")
    p_run.add_argument("--profile", default=None, help=f"profile name (default ${PROFILE_ENV} or {DEFAULT_PROFILE})")
    p_run.add_argument("--chapters", default="", help="comma-separated chapter keys, e.g. 01,02 (default: all)")
    p_run.add_argument("--build-dir", default=None, help="output folder (default build/<profile>)")
    p_run.add_argument("--executor", choices=("local", "ray"), default=None,
                       help="build the whole grid through this executor first (local: embedded process pool; "
                            "ray: Ray core tasks); without it the chapters build what they miss")
    p_run.add_argument("--address", default=None,
                       help="with --executor ray: auto or HOST:PORT of a running Ray cluster (default: start an embedded Ray)")
    p_run.add_argument("--workers", type=int, default=None,
                       help="local: processes (default the profile's agent_workers); ray: most tasks in flight")
    p_run.add_argument("--grid-only", action="store_true", help="build the grid's artifacts, execute no chapter")
    p_plan = sub.add_parser("plan", help="print the grid: tasks and core-hours per stage, wall time for N workers")
    p_plan.add_argument("--profile", default=None, help=f"profile name (default ${PROFILE_ENV} or {DEFAULT_PROFILE})")
    p_plan.add_argument("--workers", type=int, action="append", default=None,
                        help="worker counts to report (repeatable; default 2, 16 and 64)")
    sub.add_parser("validate", help="check book.toml and exit")
    sub.add_parser("list", help="list chapters and profiles")
    p_doc = sub.add_parser("doctor", help="print what decides reproducibility here and check the golden digests")
    p_doc.add_argument("--json", action="store_true", help="the report as JSON")
    p_doc.add_argument("--no-check", action="store_true", help="skip the golden digests (a few seconds of training)")
    args = parser.parse_args(argv)
    if args.cmd == "doctor":
        from clsafe import doctor

        return doctor.main(as_json=args.json, check=not args.no_check)
    try:
        book = load_book()
        if args.cmd == "validate":
            print(f"book.toml ok: {len(book.chapters)} chapters, profiles {sorted(book.profiles)}")
        elif args.cmd == "list":
            for ch in book.chapters:
                print(f"{ch.key}  {ch.file}  (timeout {ch.timeout:.0f} s)")
            print("profiles:", ", ".join(sorted(book.profiles)))
        elif args.cmd == "plan":
            from clsafe import grid

            print(grid.format_plan(grid.plan(book.profile(args.profile), workers=args.workers or (2, 16, 64))))
        else:
            if args.executor is None and (args.address or args.workers or args.grid_only):
                raise BookError("--address, --workers and --grid-only need --executor local or --executor ray")
            if args.executor is not None:
                build_grid(book.profile(args.profile), args.executor, address=args.address, workers=args.workers,
                           build=args.build_dir)
            if not args.grid_only:
                run_book(args.profile, args.chapters.split(",") if args.chapters else None, args.build_dir, book=book)
    except (BookError, ChapterFailed) as e:
        print(f"error: {e}", file=sys.stderr, flush=True)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
