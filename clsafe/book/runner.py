"""The headless runner: each chapter executed with nbclient, the run's timings recorded, then the site built.

The runner executes each chapter with nbclient (kernel ``python3``, working directory ``notebooks/``, an
explicit per-chapter wall-clock limit) and always writes the executed notebook under ``build/<profile>/`` --
in a ``finally``, so a failed chapter can be read. A failing cell fails the run (:class:`ChapterFailed`),
naming the chapter and the cell. ``timings.json`` records each chapter's wall time, the commit it ran at and
when it finished; then :func:`clsafe.book.pages.build_site` builds the website from the executed notebooks
(Sphinx, myst-nb, sphinx-book-theme), a failed chapter's page included.

:func:`build_grid` is the step before, with ``--executor``: every artifact the chapters need built as the
grid of :mod:`clsafe.grid`, its wall time recorded in ``timings.json`` beside the chapters'.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from clsafe.artifacts import atomic_write_text
from clsafe.book.pages import build_site
from clsafe.book.profiles import load_book
from clsafe.config import (BUILD_ENV, LOAD_ONLY_ENV, PROFILE_ENV, ROOT_ENV, Book, BookError, Chapter, Profile,
                           commit_of, find_root)

__all__ = ["ChapterFailed", "ChapterResult", "run_book", "build_grid", "KERNEL_ENV"]


class ChapterFailed(RuntimeError):
    """A chapter failed during execution; the message names the chapter and the cell."""


@dataclass
class ChapterResult:
    """One chapter's run: whether it passed, its wall seconds, the error it stopped on, its page's name in the site."""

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
        atomic_write_text(out_dir / chapter.file, nbformat.writes(nb))
    return ChapterResult(chapter, not error, seconds, error, chapter.stem + ".html")


def _cell_source(nb, index: int | None) -> str:
    if index is None or index >= len(nb.cells):
        return ""
    src = nb.cells[index].source
    lines = src.splitlines()
    shown = "\n".join("    " + ln for ln in lines[:15]) + ("\n    ..." if len(lines) > 15 else "")
    return f"  cell {index} source:\n{shown}"


def _write_timings(out_dir: Path, prof: Profile, results: dict[str, ChapterResult], total: float,
                   commit: str = "") -> None:
    """``timings.json``: per chapter of this run its wall seconds, result, commit and end time (UTC), merged with
    earlier runs of other chapters."""
    import json
    from datetime import datetime, timezone

    from clsafe.artifacts import atomic_write_json

    path = out_dir / "timings.json"
    try:
        old = json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        old = {}
    chapters = dict(old.get("chapters", {}))
    finished = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    for name, r in results.items():
        chapters[name] = {"seconds": round(r.seconds, 1), "ok": r.ok, "commit": commit, "finished": finished}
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
             *, book: Book | None = None, stream=None, load_only: bool = False, site: bool = True) -> list[ChapterResult]:
    """Execute chapters in order, then build the site; raises :class:`ChapterFailed` on the first failing chapter.

    ``site``: build the website from the executed notebooks when the chapters end, however they end
    (:func:`clsafe.book.pages.build_site`); False leaves it to the caller (the tests build it once for all chapters).

    ``load_only``: the chapters' store builds nothing (``$CLSAFE_LOAD_ONLY`` for their kernels): a chapter that
    asks for an artifact the grid (:func:`build_grid`) did not build fails (:class:`clsafe.artifacts.ArtifactMissing`).
    """
    stream = stream or sys.stdout
    book = book or load_book()
    prof = book.profile(profile_name)
    selected = book.select(chapters)
    out_dir = Path(build) if build is not None else book.root / "build" / prof.name
    out_dir.mkdir(parents=True, exist_ok=True)
    saved = {k: os.environ.get(k) for k in KERNEL_ENV}  # restored when the run ends, however it ends
    # the kernels inherit these: the chapters see the same profile, root and build folder
    os.environ[PROFILE_ENV] = prof.name
    os.environ[ROOT_ENV] = str(book.root)
    os.environ[BUILD_ENV] = str(out_dir)
    if load_only:
        os.environ[LOAD_ONLY_ENV] = "1"
    os.environ["PYTHONPATH"] = os.pathsep.join([str(book.root), *filter(None, [os.environ.get("PYTHONPATH")])])
    os.environ.setdefault("MPLBACKEND", "Agg")
    # tqdm.auto falls back to text bars without ipywidgets; its warning about that is noise in the book
    os.environ.setdefault("PYTHONWARNINGS", "ignore:IProgress not found")
    # MuJoCo's offscreen renderer for the episode videos where EGL exists; clsafe.viz falls back to top-down
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        return _run_chapters(book, prof, selected, out_dir, stream, site)
    finally:
        _restore_environ(saved)


#: The environment variables :func:`run_book` sets for the chapter kernels (and restores afterwards).
KERNEL_ENV = (PROFILE_ENV, ROOT_ENV, BUILD_ENV, LOAD_ONLY_ENV, "PYTHONPATH", "MPLBACKEND", "PYTHONWARNINGS", "MUJOCO_GL")


def _restore_environ(saved: dict[str, str | None]) -> None:
    """Put back the variables of ``saved``: their old values, or unset where they were unset."""
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


def _run_chapters(book: Book, prof: Profile, selected, out_dir: Path, stream, site: bool) -> list[ChapterResult]:
    """The chapter loop of :func:`run_book`, in the environment it has set, and the site after it."""
    scale = float(prof.get("timeout_scale", 1.0))
    results: dict[str, ChapterResult] = {}
    t_all = time.perf_counter()
    commit = commit_of(book.root)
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
        _write_timings(out_dir, prof, results, time.perf_counter() - t_all, commit)
        if site:
            failed = any(not r.ok for r in results.values())
            t_site = time.perf_counter()
            try:
                build_site(book, prof, out_dir, stream=stream)
            except BookError as e:
                if not failed:  # a chapter's failure is the error to raise; the site's is printed beside it
                    raise
                print(f"[book] the site was not built: {e}", file=stream, flush=True)
            else:
                print(f"[book] site built in {time.perf_counter() - t_site:.1f} s", file=stream, flush=True)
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
