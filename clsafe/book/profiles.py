"""The chapters' :func:`load_book` and :func:`profile`: book.toml as :func:`clsafe.config.read_book` reads it, with
each profile's ``second_agents`` list checked by the stage that reads it (:func:`clsafe.pipeline.second_agent_variants`).

The check lives here, a floor above :mod:`clsafe.config`, because the pipeline takes its store from the config.
"""

from __future__ import annotations

import os

from clsafe.config import LOAD_ONLY_ENV, Book, BookError, Profile, read_book

__all__ = ["load_book", "profile"]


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
    """The active profile: ``name``, else ``$CLSAFE_PROFILE``, else ``standard``.

    In a chapter run with ``load_only`` (:func:`clsafe.book.run_book`, ``$CLSAFE_LOAD_ONLY``) its store only loads
    (:meth:`clsafe.config.Profile.loading_only`): a chapter asking for what the grid did not build fails.
    """
    prof = load_book().profile(name)
    return prof.loading_only() if os.environ.get(LOAD_ONLY_ENV) == "1" else prof
