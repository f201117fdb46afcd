"""The book: the chapters' names for ``book.toml`` and its folders, and the headless runner.

Chapters never hard-code a budget: they call :func:`profile`, which reads the ``CLSAFE_PROFILE``
environment variable (default ``standard``), and write where :func:`build_dir` and :func:`figures_dir`
say. The rooms behind these names:

* :mod:`clsafe.config` -- book.toml's chapters and profiles, the store and the build folders (below the stages);
* :mod:`clsafe.book.profiles` -- :func:`load_book` and :func:`profile`, with the ``second_agents`` lists checked;
* :mod:`clsafe.book.runner` -- nbclient execution, the run's ``timings.json``, the grid step (:func:`build_grid`);
* :mod:`clsafe.book.pages` -- the website: Sphinx, myst-nb and sphinx-book-theme over the executed chapters;
* :mod:`clsafe.book.cli` -- ``python -m clsafe.book run|plan|validate|list|doctor``.
"""

from clsafe.book.cli import main
from clsafe.book.profiles import load_book, profile
from clsafe.book.runner import KERNEL_ENV, ChapterFailed, ChapterResult, build_grid, run_book
from clsafe.config import (ARTIFACTS_ENV, BUILD_ENV, DEFAULT_PROFILE, LOAD_ONLY_ENV, PROFILE_ENV, PROFILE_OWN_KNOBS,
                           ROOT_ENV, Book, BookError, Chapter, Profile, build_dir, figures_dir, find_root, store)

__all__ = ["Book", "BookError", "Chapter", "Profile", "ChapterFailed", "ChapterResult", "find_root", "load_book",
           "profile", "store", "build_dir", "figures_dir", "run_book", "build_grid", "main", "KERNEL_ENV",
           "ARTIFACTS_ENV", "BUILD_ENV", "DEFAULT_PROFILE", "LOAD_ONLY_ENV", "PROFILE_ENV", "PROFILE_OWN_KNOBS",
           "ROOT_ENV"]
