"""Shared pytest set-up: a fixed hypothesis profile, test isolation, and the session's smoke book.

* **Hypothesis** runs under the ``ci`` profile: ``derandomize=True`` makes it choose its examples
  from each test's own source (no random seed, no example database), so a run cannot fail on an
  unlucky draw that the next run never sees. ``--hypothesis-profile=dev`` explores at random.
* **Isolation**: :func:`clsafe.viz.video.mujoco_available`'s cached answer is forgotten before
  every test, so which renderer a test gets never depends on the tests that ran before it.
* **The smoke book** (:func:`smoke_book`, session-scoped) executes chapters in the smoke profile
  into a fresh temporary folder: ``build/`` for the pages and ``artifacts/`` for the store
  (``CLSAFE_ARTIFACTS_DIR``), so every test session exercises the code as it is now, never agents
  or formulas cached by an older version. As ``make book`` does, the smoke grid builds every artifact
  first (:func:`clsafe.book.build_grid`, the local pool); the chapters then run with a store that only
  loads (``run_book(load_only=True)``), so a chapter that loads what the grid did not build fails.
  Each chapter runs at most once per session; the chapter
  tests (``book`` marker) and the browser tests (``browser`` marker) share those runs. The chapters run without
  the site; :meth:`SmokeBook.site` builds it once, from every executed chapter, with Sphinx's warnings as errors. Browser
  tests are collected last (by their marker, whatever their file's name), so they find the
  chapters already built; run alone, they build the book themselves.
"""

from __future__ import annotations

import clsafe  # noqa: F401  (first: it pins the numerical kernels before numpy and torch load theirs)

import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci",
    derandomize=True,
    database=None,
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", derandomize=False, deadline=None)
settings.load_profile("ci")

ROOT = Path(__file__).resolve().parent.parent


def pytest_collection_modifyitems(session, config, items):
    """Browser tests last (a stable sort on their marker): they drive the pages the chapter tests built."""
    items.sort(key=lambda item: item.get_closest_marker("browser") is not None)


@pytest.fixture(autouse=True)
def _fresh_mujoco_answer():
    """Forget the cached "can MuJoCo render" answer around every test (only if the module is loaded)."""
    video = sys.modules.get("clsafe.viz.video")
    if video is not None:
        video.reset_mujoco_available()
    yield
    video = sys.modules.get("clsafe.viz.video")
    if video is not None:
        video.reset_mujoco_available()


# ---------------------------------------------------------------------------- the session's smoke book
@dataclass
class SmokeBook:
    """The smoke book of this test session: chapters run on demand, once each, into temporary folders.

    Attributes:
        build: the build folder (pages, executed notebooks, ``figures/``, ``results.md``).
        artifacts: the artifact store's base folder (``CLSAFE_ARTIFACTS_DIR`` of the runs).
        results: chapter file -> its :class:`clsafe.book.ChapterResult` (this session's run).
        figures: chapter file -> the figures (PNG and GIF paths) that its run wrote or rewrote.
        grid: the :class:`clsafe.grid.GridResult` of the smoke grid, built before the first chapter ran.
        built_site: the :class:`clsafe.book.pages.SiteBuild` of :meth:`site`, once it ran.
    """

    build: Path
    artifacts: Path
    results: dict = field(default_factory=dict)
    figures: dict = field(default_factory=dict)
    grid: object = None
    built_site: object = None

    def build_grid(self):
        """Build the smoke grid into this book's store (once): every artifact a chapter loads."""
        if self.grid is None:
            from clsafe import book

            self.grid = book.build_grid(self.book.profile("smoke").with_store(self.artifacts), "local",
                                        build=self.build)
        return self.grid

    @property
    def book(self):
        from clsafe import book

        return book.load_book(ROOT / "book.toml")

    def run(self, chapter: str, *, again: bool = False):
        """Execute ``chapter`` (a file name) unless this session already did (``again=True``: run it anyway)."""
        if chapter in self.results and not again:
            return self.results[chapter]
        from clsafe import book

        self.build_grid()
        figs = self.build / "figures"
        before = _stamps(figs)
        saved = os.environ.get(book.ARTIFACTS_ENV)
        os.environ[book.ARTIFACTS_ENV] = str(self.artifacts)
        try:
            result = book.run_book("smoke", [chapter], self.build, book=self.book, load_only=True, site=False)[0]
        except book.ChapterFailed as exc:
            result = book.ChapterResult(self.book.select([chapter])[0], False, 0.0, str(exc))
        finally:
            if saved is None:
                os.environ.pop(book.ARTIFACTS_ENV, None)
            else:
                os.environ[book.ARTIFACTS_ENV] = saved
        after = _stamps(figs)
        self.figures[chapter] = sorted(figs / n for n, st in after.items() if before.get(n) != st)
        self.results[chapter] = result
        return result

    def run_all(self) -> dict:
        """Every chapter of book.toml, in book order (those not run yet)."""
        for ch in self.book.chapters:
            self.run(ch.file)
        return self.results

    def site(self):
        """The website of every chapter (run first), built once with Sphinx's warnings as errors (``-W``)."""
        if self.built_site is None:
            from clsafe.book.pages import build_site

            self.run_all()
            self.built_site = build_site(self.book, self.book.profile("smoke"), self.build, strict=True)
        return self.built_site


def _stamps(folder: Path) -> dict[str, tuple[int, int]]:
    if not folder.is_dir():
        return {}
    return {p.name: (p.stat().st_mtime_ns, p.stat().st_size) for p in folder.iterdir() if p.suffix in (".png", ".gif")}


@pytest.fixture(scope="session")
def smoke_book(tmp_path_factory) -> SmokeBook:
    """This session's smoke book (see :class:`SmokeBook`); nothing is reused from an earlier session."""
    base = tmp_path_factory.mktemp("smoke-book")
    return SmokeBook(build=base / "build", artifacts=base / "artifacts")
