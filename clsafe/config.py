"""The book's configuration: ``book.toml``'s chapters and profiles, and the folders a profile writes to.

``book.toml`` is the single config source, so no knob is typed twice. ``[book]`` uses mdBook's keys;
``[clsafe]`` lists the chapters with their execution timeouts and the budget profiles ``smoke`` (CI),
``standard`` (default) and ``paper`` (the thesis's scale). Chapters never hard-code a budget: they call
:func:`clsafe.book.profile`, which reads the ``CLSAFE_PROFILE`` environment variable (default ``standard``).

This module is the bottom floor of the book's rooms: the stages (:mod:`clsafe.pipeline`), the grid
(:mod:`clsafe.grid`), the runner (:mod:`clsafe.book`) and the figures' callers take their profile, their
store (:func:`store`) and their build folders (:func:`build_dir`, :func:`figures_dir`) from here, and it
imports none of them. A :class:`Profile` names the store its stages use (:meth:`Profile.with_store`), so
a grid task hands its stages a scratch store as an argument.

:func:`read_book` makes every check that needs only the file; :func:`clsafe.book.load_book` adds the
check of each ``second_agents`` list against the stage that reads it (:mod:`clsafe.pipeline`, a floor up).
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

from clsafe.artifacts import STORE_VERSION, ArtifactStore

__all__ = [
    "Book",
    "BookError",
    "MissingKnob",
    "Chapter",
    "Profile",
    "find_root",
    "read_book",
    "build_dir",
    "figures_dir",
    "store",
    "DEFAULT_PROFILE",
    "PROFILE_ENV",
    "ROOT_ENV",
    "BUILD_ENV",
    "ARTIFACTS_ENV",
    "LOAD_ONLY_ENV",
    "commit_of",
    "PROFILE_OWN_KNOBS",
]

DEFAULT_PROFILE = "standard"
PROFILE_ENV = "CLSAFE_PROFILE"
ROOT_ENV = "CLSAFE_ROOT"
BUILD_ENV = "CLSAFE_BUILD_DIR"
ARTIFACTS_ENV = "CLSAFE_ARTIFACTS_DIR"
#: Set to ``1`` by :func:`clsafe.book.run_book` (``load_only=True``) for the chapters' kernels: the profile of
#: :func:`clsafe.book.profile` then only loads (:meth:`Profile.loading_only`).
LOAD_ONLY_ENV = "CLSAFE_LOAD_ONLY"


class BookError(ValueError):
    """book.toml is missing, malformed or inconsistent; the message names the key and the fix."""


class MissingKnob(BookError, KeyError):
    """A profile lacks a knob a stage reads: a :class:`BookError` (the command prints its one line) and a
    ``KeyError`` (so ``Mapping.get`` and ``in`` keep working)."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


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
    """Read-only budget knobs of one profile; both ``p["seeds"]`` and ``p.seeds`` work.

    Beside its knobs a profile names where its stages run, which enters no artifact's key:

    Parameters:
        name: the profile's name (``[clsafe.profiles.<name>]``), the store's folder.
        knobs: ``[clsafe.defaults]`` updated by the profile's table.
        artifacts: the store's base folder (:func:`store`); None: ``$CLSAFE_ARTIFACTS_DIR``, else ``artifacts/``.
        training_bars: whether a training run draws its progress bar (a grid task's do not: the driver
            draws one bar for the grid).
        may_build: whether its store builds what it misses; False: a miss raises
            :class:`clsafe.artifacts.ArtifactMissing` (chapters that read what the grid built, :meth:`loading_only`).
    """

    def __init__(self, name: str, knobs: Mapping[str, Any], *, artifacts: str | os.PathLike | None = None,
                 training_bars: bool = True, may_build: bool = True) -> None:
        self._name = name
        self._knobs = dict(knobs)
        self._artifacts = Path(artifacts) if artifacts is not None else None
        self._training_bars = bool(training_bars)
        self._may_build = bool(may_build)

    @property
    def name(self) -> str:
        return self._name

    @property
    def artifacts(self) -> Path | None:
        """The store's base folder this profile names (None: the default, :func:`store`)."""
        return self._artifacts

    @property
    def training_bars(self) -> bool:
        """Whether a training run of this profile draws its progress bar."""
        return self._training_bars

    @property
    def may_build(self) -> bool:
        """Whether this profile's store builds what it misses (:meth:`loading_only`)."""
        return self._may_build

    def with_store(self, artifacts: str | os.PathLike, *, training_bars: bool = True,
                   may_build: bool = True) -> "Profile":
        """The same knobs, with the store based at ``artifacts`` (``<artifacts>/v<N>/<name>``)."""
        return Profile(self._name, self._knobs, artifacts=artifacts, training_bars=training_bars,
                       may_build=may_build)

    def with_knobs(self, **knobs: Any) -> "Profile":
        """The same profile, store and bars, with ``knobs`` changed."""
        return Profile(self._name, {**self._knobs, **knobs}, artifacts=self._artifacts,
                       training_bars=self._training_bars, may_build=self._may_build)

    def loading_only(self) -> "Profile":
        """The same profile, whose store builds nothing: every artifact a stage asks for must be there."""
        return Profile(self._name, self._knobs, artifacts=self._artifacts, training_bars=self._training_bars,
                       may_build=False)

    def __getitem__(self, key: str) -> Any:
        try:
            return self._knobs[key]
        except KeyError:
            raise MissingKnob(f"profile {self._name!r} has no knob {key!r}; add it to [clsafe.defaults] in book.toml") from None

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



def _same_kind(default: Any, value: Any) -> bool:
    """Whether an override has the default's TOML kind (an int may stand for a float, never a bool for a number)."""
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(default, bool) and isinstance(value, bool)
    if isinstance(default, (int, float)):
        return isinstance(value, (int, float))
    return isinstance(value, type(default))



def read_book(path: str | os.PathLike | None = None) -> Book:
    """Read book.toml and make every check that needs only the file: the chapters, and each profile as
    ``[clsafe.defaults]`` plus its overrides.

    Raises :class:`BookError` naming the key for a missing chapter, a profile that overrides a knob the
    defaults lack (or changes its kind) and a profile without its own description. The ``second_agents``
    lists are checked by :func:`clsafe.book.load_book`.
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
    authors = book.get("authors", [])
    return Book(root, title, list(authors), str(book.get("description", "")), src, chapters, profiles)


# ---------------------------------------------------------------------------- the folders
def build_dir(prof: Profile | str | None = None) -> Path:
    """``build/<profile>/`` (or ``$CLSAFE_BUILD_DIR``), created on demand."""
    if os.environ.get(BUILD_ENV):
        d = Path(os.environ[BUILD_ENV])
    else:
        name = prof if isinstance(prof, str) else (prof.name if prof is not None else read_book().profile().name)
        d = find_root() / "build" / name
    d.mkdir(parents=True, exist_ok=True)
    return d


def figures_dir(prof: Profile | str | None = None) -> Path:
    d = build_dir(prof) / "figures"
    d.mkdir(parents=True, exist_ok=True)
    return d


def store(prof: Profile | str | None = None) -> ArtifactStore:
    """The artifact store of a profile: ``<base>/v<N>/<profile>/``.

    ``<base>`` is the folder the profile names (:meth:`Profile.with_store`), else ``$CLSAFE_ARTIFACTS_DIR``,
    else ``artifacts/`` beside book.toml.

    ``N`` is :data:`clsafe.artifacts.STORE_VERSION`: a store of an older layout is left alone and rebuilt beside it.
    """
    name = prof if isinstance(prof, str) else (prof.name if prof is not None else read_book().profile().name)
    base = getattr(prof, "artifacts", None)
    if base is None:
        base = Path(os.environ[ARTIFACTS_ENV]) if os.environ.get(ARTIFACTS_ENV) else find_root() / "artifacts"
    return ArtifactStore(base / f"v{STORE_VERSION}" / name, may_build=getattr(prof, "may_build", True))


def commit_of(root: Path) -> str:
    """The commit the chapters run at (``git describe --always --dirty``), or "" outside a git checkout."""
    import subprocess

    try:
        out = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty", "--abbrev=10"],
                             capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return ""
    return out.stdout.strip() if out.returncode == 0 else ""
