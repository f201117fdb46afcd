"""The book: ``book.toml`` profiles, the headless nbclient runner, and the artifact store.

``book.toml`` is the single config source, so no knob is typed twice. ``[book]`` uses mdBook's keys;
``[clsafe]`` lists the chapters with their execution timeouts and the budget
profiles ``smoke`` (CI), ``standard`` (default) and ``paper`` (the thesis's scale).
Chapters never hard-code a budget: they call :func:`profile`, which reads the
``CLSAFE_PROFILE`` environment variable (default ``standard``).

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
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

from clsafe.artifacts import STORE_VERSION, ArtifactStore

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

DEFAULT_PROFILE = "standard"
PROFILE_ENV = "CLSAFE_PROFILE"
ROOT_ENV = "CLSAFE_ROOT"
BUILD_ENV = "CLSAFE_BUILD_DIR"
ARTIFACTS_ENV = "CLSAFE_ARTIFACTS_DIR"


class BookError(ValueError):
    """book.toml is missing, malformed or inconsistent; the message names the key and the fix."""


class ChapterFailed(RuntimeError):
    """A chapter failed during execution; the message names the chapter and the cell."""


@dataclass(frozen=True)
class Chapter:
    file: str
    timeout: float

    @property
    def key(self) -> str:
        """The two-digit prefix (``"03"``) used by ``--chapters``."""
        return self.file.split("_", 1)[0]

    @property
    def stem(self) -> str:
        return Path(self.file).stem


class Profile(Mapping[str, Any]):
    """Read-only budget knobs of one profile; both ``p["seeds"]`` and ``p.seeds`` work."""

    def __init__(self, name: str, knobs: Mapping[str, Any]) -> None:
        self._name = name
        self._knobs = dict(knobs)

    @property
    def name(self) -> str:
        return self._name

    def __getitem__(self, key: str) -> Any:
        try:
            return self._knobs[key]
        except KeyError:
            raise KeyError(f"profile {self._name!r} has no knob {key!r}; add it to [clsafe.defaults] in book.toml") from None

    def __getattr__(self, key: str) -> Any:
        if key.startswith("_"):
            raise AttributeError(key)
        try:
            return self[key]
        except KeyError as e:
            raise AttributeError(str(e)) from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._knobs)

    def __len__(self) -> int:
        return len(self._knobs)

    def __repr__(self) -> str:
        return f"Profile({self._name!r}, {self._knobs!r})"

    def to_dict(self) -> dict[str, Any]:
        return dict(self._knobs, profile=self._name)


@dataclass(frozen=True)
class Book:
    root: Path
    title: str
    authors: list[str]
    description: str
    src: Path
    chapters: list[Chapter]
    profiles: dict[str, Profile] = field(repr=False)

    def profile(self, name: str | None = None) -> Profile:
        name = name or os.environ.get(PROFILE_ENV) or DEFAULT_PROFILE
        if name not in self.profiles:
            raise BookError(f"unknown profile {name!r} (from {PROFILE_ENV} or --profile); book.toml defines {sorted(self.profiles)}")
        return self.profiles[name]

    def select(self, keys: Sequence[str] | None) -> list[Chapter]:
        """Chapters whose two-digit key (or file name) is in ``keys``; all when ``keys`` is empty."""
        if not keys:
            return list(self.chapters)
        wanted = [k.strip() for k in keys if k.strip()]
        known = {c.key: c for c in self.chapters} | {c.file: c for c in self.chapters} | {c.stem: c for c in self.chapters}
        unknown = [k for k in wanted if k not in known]
        if unknown:
            raise BookError(f"--chapters names unknown chapters {unknown}; known: {[c.key for c in self.chapters]}")
        chosen = {known[k].file for k in wanted}
        return [c for c in self.chapters if c.file in chosen]


# ---------------------------------------------------------------------------- loading
def find_root(start: str | os.PathLike | None = None) -> Path:
    """The directory holding book.toml: ``$CLSAFE_ROOT``, else the nearest parent of ``start``/cwd, else the package's checkout."""
    if os.environ.get(ROOT_ENV):
        root = Path(os.environ[ROOT_ENV])
        if not (root / "book.toml").is_file():
            raise BookError(f"{ROOT_ENV}={root} holds no book.toml")
        return root
    here = Path(start or os.getcwd()).resolve()
    for d in (here, *here.parents):
        if (d / "book.toml").is_file():
            return d
    pkg_root = Path(__file__).resolve().parent.parent
    if (pkg_root / "book.toml").is_file():
        return pkg_root
    raise BookError("no book.toml found in the current directory or its parents; run from the clsafe checkout or set CLSAFE_ROOT")


def _require(table: Mapping[str, Any], key: str, where: str, kind: type | tuple[type, ...]) -> Any:
    if key not in table:
        raise BookError(f"book.toml: {where}.{key} is missing")
    value = table[key]
    if not isinstance(value, kind):
        names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise BookError(f"book.toml: {where}.{key} must be a {names}, got {type(value).__name__} {value!r}")
    return value


#: Knobs every ``[clsafe.profiles.<name>]`` table must set itself (they describe the profile, so no default fits).
PROFILE_OWN_KNOBS = ("description",)


def _merge_profile(name: str, defaults: Mapping[str, Any], overrides: Any) -> Profile:
    """``[clsafe.defaults]`` updated by ``[clsafe.profiles.<name>]`` (a shallow merge: a list or table replaces the default).

    A profile may only override knobs the defaults define (a typo would otherwise add a knob no code reads and
    leave the default in force), and must set its own :data:`PROFILE_OWN_KNOBS`.
    """
    where = f"[clsafe.profiles.{name}]"
    if not isinstance(overrides, dict):
        raise BookError(f"book.toml: {where} must be a table of the knobs this profile overrides")
    unknown = sorted(k for k in overrides if k not in defaults and k not in PROFILE_OWN_KNOBS)
    if unknown:
        raise BookError(f"book.toml: profile {name!r} sets unknown knob(s) {unknown}; define them in [clsafe.defaults] "
                        f"(every knob has a default there) or fix the name in {where}")
    missing = [k for k in PROFILE_OWN_KNOBS if k not in overrides]
    if missing:
        raise BookError(f"book.toml: profile {name!r} lacks knob(s) {missing}; set them in {where}")
    own_in_defaults = [k for k in PROFILE_OWN_KNOBS if k in defaults]
    if own_in_defaults:
        raise BookError(f"book.toml: [clsafe.defaults] sets {own_in_defaults}, which each profile sets itself; "
                        "move them into the [clsafe.profiles.*] tables")
    for key, value in overrides.items():
        if key in defaults and not _same_kind(defaults[key], value):
            raise BookError(f"book.toml: profile {name!r} sets {key} = {value!r}, a {type(value).__name__}, but "
                            f"[clsafe.defaults] has a {type(defaults[key]).__name__} ({defaults[key]!r}); use the same kind")
    return Profile(name, {**defaults, **overrides})


def _check_second_agents(prof: Profile) -> None:
    """A profile's ``second_agents`` list, checked as :func:`clsafe.pipeline.second_agent_variants` reads it."""
    from clsafe import pipeline  # the pipeline imports no torch at module level, so validation stays light

    try:
        pipeline.second_agent_variants(prof)
    except (TypeError, ValueError) as e:
        raise BookError(f"book.toml: profile {prof.name!r}: {e}") from None


def _same_kind(default: Any, value: Any) -> bool:
    """Whether an override has the default's TOML kind (an int may stand for a float, never a bool for a number)."""
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(default, bool) and isinstance(value, bool)
    if isinstance(default, (int, float)):
        return isinstance(value, (int, float))
    return isinstance(value, type(default))


def load_book(path: str | os.PathLike | None = None) -> Book:
    """Read and validate book.toml: the chapters, and each profile as ``[clsafe.defaults]`` plus its overrides.

    Raises :class:`BookError` naming the key for a missing chapter, a profile that overrides a knob the
    defaults lack (or changes its kind), a profile without its own description, and an invalid
    ``second_agents`` entry (checked by :func:`clsafe.pipeline.second_agent_variants`).
    """
    path = Path(path) if path is not None else find_root() / "book.toml"
    if path.is_dir():
        path = path / "book.toml"
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise BookError(f"{path} does not exist") from None
    except tomllib.TOMLDecodeError as e:
        raise BookError(f"{path} is not valid TOML: {e}") from None
    root = path.parent
    book = _require(data, "book", "", dict)
    title = _require(book, "title", "[book]", str)
    src = root / _require(book, "src", "[book]", str)
    cl = _require(data, "clsafe", "", dict)
    raw_chapters = _require(cl, "chapters", "[clsafe]", list)
    if not raw_chapters:
        raise BookError("book.toml: [clsafe].chapters is empty; list at least one notebook")
    chapters: list[Chapter] = []
    for i, ch in enumerate(raw_chapters):
        where = f"[clsafe].chapters[{i}]"
        if not isinstance(ch, dict):
            raise BookError(f"book.toml: {where} must be a table like {{ file = \"00_introduction.ipynb\", timeout = 300 }}")
        file = _require(ch, "file", where, str)
        timeout = _require(ch, "timeout", where, (int, float))
        if isinstance(timeout, bool) or timeout <= 0:
            raise BookError(f"book.toml: {where}.timeout must be a positive number of seconds, got {timeout!r}")
        if not (src / file).is_file():
            raise BookError(f"book.toml: chapter {file!r} is listed in [clsafe].chapters but {src / file} does not exist")
        if any(c.file == file for c in chapters):
            raise BookError(f"book.toml: chapter {file!r} is listed twice")
        chapters.append(Chapter(file, float(timeout)))
    defaults = _require(cl, "defaults", "[clsafe]", dict)
    raw_profiles = _require(cl, "profiles", "[clsafe]", dict)
    if not raw_profiles:
        raise BookError("book.toml: define at least one [clsafe.profiles.<name>] table")
    profiles = {name: _merge_profile(name, defaults, overrides) for name, overrides in raw_profiles.items()}
    if DEFAULT_PROFILE not in profiles:
        raise BookError(f"book.toml: the default profile [clsafe.profiles.{DEFAULT_PROFILE}] is missing")
    for prof in profiles.values():
        if "second_agents" in prof:
            _check_second_agents(prof)
    authors = book.get("authors", [])
    return Book(root, title, list(authors), str(book.get("description", "")), src, chapters, profiles)


def profile(name: str | None = None) -> Profile:
    """The active profile: ``name``, else ``$CLSAFE_PROFILE``, else ``standard``."""
    return load_book().profile(name)


def build_dir(prof: Profile | str | None = None) -> Path:
    """``build/<profile>/`` (or ``$CLSAFE_BUILD_DIR``), created on demand."""
    if os.environ.get(BUILD_ENV):
        d = Path(os.environ[BUILD_ENV])
    else:
        name = prof if isinstance(prof, str) else (prof.name if prof is not None else profile().name)
        d = find_root() / "build" / name
    d.mkdir(parents=True, exist_ok=True)
    return d


def figures_dir(prof: Profile | str | None = None) -> Path:
    d = build_dir(prof) / "figures"
    d.mkdir(parents=True, exist_ok=True)
    return d


def store(prof: Profile | str | None = None) -> ArtifactStore:
    """The artifact store of a profile: ``artifacts/v<N>/<profile>/`` (or ``$CLSAFE_ARTIFACTS_DIR/v<N>/<profile>``).

    ``N`` is :data:`clsafe.artifacts.STORE_VERSION`: a store of an older layout is left alone and rebuilt beside it.
    """
    name = prof if isinstance(prof, str) else (prof.name if prof is not None else profile().name)
    base = Path(os.environ[ARTIFACTS_ENV]) if os.environ.get(ARTIFACTS_ENV) else find_root() / "artifacts"
    return ArtifactStore(base / f"v{STORE_VERSION}" / name)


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
