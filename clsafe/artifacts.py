"""The artifact store: stage results keyed by the hash of the config that made them.

Chapters hand results to each other through ``artifacts/v2/<profile>/<kind>/<hash>/``:
trained agents, trajectory datasets, formulas, metrics JSON. A chapter
run alone asks the store for what it needs and, on a miss, rebuilds it through the
same helper the earlier chapter used -- there is no "run chapter 1 first" failure.
This is d2l's ``download(url, sha1_hash=...)`` idea applied to computed artifacts.

Atomicity: a build writes into a temporary sibling directory; ``meta.json`` is
written last and the directory is then renamed into place. ``os.rename`` of a
directory is atomic on POSIX, so an interrupted build leaves only a ``.tmp-*``
directory, which is never loaded and is swept on the next build of that key.

Versions: the store's folder names its layout version (:data:`STORE_VERSION`). A change in how
configs become keys bumps it, so artifacts of an older layout are rebuilt under the new folder
rather than kept alive by key-migration code.

Staleness: ``meta.json`` records the config, its hash, the clsafe version, the
versions of the key packages and the numerics in force (:func:`clsafe.numerics.facts`).
An artifact made by another version, or with pinned numerics where this process runs
native ones (or the other way round), is rebuilt with a one-line message, never reused
silently.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import shutil
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path
from typing import Any, Callable

__all__ = [
    "ArtifactStore",
    "canonical_json",
    "config_hash",
    "package_versions",
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_json",
    "ArtifactMissing",
    "ArtifactUse",
    "observe",
]

#: Packages whose versions can change a result; recorded in every artifact's meta.json.
KEY_PACKAGES = (
    "numpy", "scipy", "torch", "stable-baselines3", "sb3-contrib", "gymnasium",
    "mujoco", "z3-solver", "cvxpy", "highspy", "osqp",
)

META = "meta.json"

#: The store's layout version: every profile's store lives under ``artifacts/v<STORE_VERSION>/``. When the
#: way a config becomes a key changes, this number goes up and old artifacts are simply rebuilt, never migrated.
STORE_VERSION = 2


def _jsonable(obj: Any) -> Any:
    """Convert configs (dataclasses, numpy scalars/arrays, tuples, paths) to plain JSON."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj) if not f.name.startswith("_")}
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "tolist"):  # numpy arrays and scalars
        return _jsonable(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return repr(obj)
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise TypeError(f"config value {obj!r} of type {type(obj).__name__} cannot be hashed; use plain numbers, strings, lists or dicts")


def canonical_json(config: Any) -> str:
    """Deterministic JSON (sorted keys, no spaces) of a config."""
    return json.dumps(_jsonable(config), sort_keys=True, separators=(",", ":"))


def config_hash(config: Any, length: int = 16) -> str:
    """SHA-256 of the canonical JSON of ``config``, truncated to ``length`` hex digits."""
    return hashlib.sha256(canonical_json(config).encode()).hexdigest()[:length]


def package_versions() -> dict[str, str]:
    """Installed versions of :data:`KEY_PACKAGES` (read from metadata; nothing is imported)."""
    from clsafe import __version__

    out = {"clsafe": __version__, "python": "%d.%d" % sys.version_info[:2]}
    for name in KEY_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "absent"
    return out


# ---------------------------------------------------------------------------- atomic writes
def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temp file in the same directory and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the usual permissions
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    return atomic_write_text(path, json.dumps(_jsonable(obj), indent=2, sort_keys=True) + "\n")


# ---------------------------------------------------------------------------- observing the store
class ArtifactMissing(LookupError):
    """Raised by :meth:`ArtifactStore.get_or_build` on a miss that the active :func:`observe` forbids building,
    or in a store that only loads (``may_build=False``)."""

    def __init__(self, kind: str, key: str, reason: str) -> None:
        super().__init__(f"artifact {kind}/{key} is {reason} and may not be built here")
        self.kind, self.key, self.reason = kind, key, reason


@dataclasses.dataclass(frozen=True)
class ArtifactUse:
    """One :meth:`ArtifactStore.get_or_build` call seen by :func:`observe`: the artifact and whether it was built."""

    kind: str
    key: str
    built: bool

    @property
    def name(self) -> str:
        return f"{self.kind}/{self.key}"


_OBSERVERS: list[dict] = []


class observe:
    """Record every artifact the code inside uses, and restrict what it may build (the grid, :mod:`clsafe.grid`).

    ``with observe(allow=("agent", "test")) as uses: ...`` lists each :meth:`ArtifactStore.get_or_build`
    call as an :class:`ArtifactUse`, in order; a miss of a kind outside ``allow`` raises
    :class:`ArtifactMissing` instead of building. ``allow=()`` is a pure look-up: nothing is built.
    ``allow=None`` (default) builds anything, as without ``observe``. Observers nest; the innermost decides.

    Parameters:
        allow: the artifact kinds that may be built inside, or None for all.
    """

    def __init__(self, allow: tuple[str, ...] | None = None) -> None:
        self.allow = None if allow is None else tuple(allow)
        self.uses: list[ArtifactUse] = []

    def __enter__(self) -> list[ArtifactUse]:
        _OBSERVERS.append({"allow": self.allow, "uses": self.uses})
        return self.uses

    def __exit__(self, *exc) -> None:
        _OBSERVERS.pop()


def _note(kind: str, key: str, built: bool) -> None:
    for obs in _OBSERVERS:
        obs["uses"].append(ArtifactUse(kind, key, built))


# ---------------------------------------------------------------------------- the store
class ArtifactStore:
    """Directory-per-artifact cache under ``root`` (normally ``artifacts/v2/<profile>``).

    Example::

        store = ArtifactStore("artifacts/v2/smoke")
        path = store.get_or_build("formula", cfg, lambda out: formula.save(out / "formula.json"))
    """

    def __init__(self, root: str | os.PathLike, *, verbose: bool = True, may_build: bool = True) -> None:
        self.root = Path(root)
        self.verbose = verbose
        self.may_build = bool(may_build)  # False: a miss raises ArtifactMissing (a book that only loads)

    def path(self, kind: str, config: Any) -> Path:
        """Where the artifact of ``kind`` made by ``config`` lives (whether or not it exists)."""
        if not kind or "/" in kind or kind.startswith("."):
            raise ValueError(f"artifact kind must be a plain name like 'agent', got {kind!r}")
        return self.root / kind / config_hash(config)

    def meta(self, kind: str, config: Any) -> dict | None:
        """The artifact's metadata if it is complete, else None."""
        p = self.path(kind, config) / META
        try:
            return json.loads(p.read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return None

    def is_fresh(self, kind: str, config: Any) -> bool:
        """True when a complete artifact exists and was made by this config and these versions."""
        return self._stale_reason(kind, config) is None

    def _stale_reason(self, kind: str, config: Any) -> str | None:
        meta = self.meta(kind, config)
        if meta is None:
            return "missing"
        if meta.get("config_hash") != config_hash(config) or meta.get("config") != json.loads(canonical_json(config)):
            return "made by a different config"
        now = package_versions()
        diff = {k: (meta.get("versions", {}).get(k), v) for k, v in now.items() if meta.get("versions", {}).get(k) != v}
        if diff:
            return "made by other versions: " + ", ".join(f"{k} {a} -> {b}" for k, (a, b) in sorted(diff.items()))
        from clsafe import numerics

        made_pinned = bool((meta.get("numerics") or {}).get("pinned", False))
        if made_pinned != numerics.is_pinned():
            return "made with {} numerics, this process runs {} ones (clsafe.numerics)".format(
                *("pinned" if p else "unpinned" for p in (made_pinned, not made_pinned)))
        # an artifact from before the kernel branches ran torch's MKL COMPATIBLE path for every layer
        made_branch = (meta.get("numerics") or {}).get("kernels", "compatible")
        if made_pinned and made_branch != numerics.kernel_branch():
            return (f"made on the {made_branch} kernel branch, this process runs the {numerics.kernel_branch()} one "
                    "(clsafe.numerics)")
        return None

    def get_or_build(self, kind: str, config: Any, build: Callable[[Path], Any], *, rebuild: bool = False) -> Path:
        """Return the artifact directory, building it with ``build(tmp_dir)`` on a miss.

        ``build`` writes its files into the directory it is given; the store adds
        ``meta.json`` and renames the directory into place atomically.
        """
        final = self.path(kind, config)
        reason = "rebuild requested" if rebuild else self._stale_reason(kind, config)
        if reason is None:
            _note(kind, final.name, False)
            return final
        if _OBSERVERS and _OBSERVERS[-1]["allow"] is not None and kind not in _OBSERVERS[-1]["allow"]:
            raise ArtifactMissing(kind, final.name, reason)
        if not self.may_build:
            raise ArtifactMissing(kind, final.name, reason + " in a store that only loads")
        if reason != "missing":
            self._say(f"[artifacts] rebuild {kind}/{final.name}: {reason}")
        final.parent.mkdir(parents=True, exist_ok=True)
        for stale in final.parent.glob(f".tmp-{final.name}-*"):
            shutil.rmtree(stale, ignore_errors=True)
        tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".tmp-{final.name}-"))
        from clsafe import numerics

        t0 = time.perf_counter()
        try:
            build(tmp)
            meta = {
                "kind": kind,
                "config": json.loads(canonical_json(config)),
                "config_hash": config_hash(config),
                "versions": package_versions(),
                "numerics": numerics.facts(),
                "build_seconds": round(time.perf_counter() - t0, 3),
            }
            atomic_write_json(tmp / META, meta)
            if final.exists():
                old = final.with_name(f".old-{final.name}-{os.getpid()}")
                os.rename(final, old)
                shutil.rmtree(old, ignore_errors=True)
            os.rename(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        self._say(f"[artifacts] built {kind}/{final.name} in {meta['build_seconds']:.1f}s")
        _note(kind, final.name, True)
        return final

    def json(self, kind: str, config: Any, compute: Callable[[], Any], *, rebuild: bool = False) -> Any:
        """Cache a JSON-able result: ``compute()`` runs only on a miss."""
        path = self.get_or_build(kind, config, lambda out: atomic_write_json(out / "result.json", compute()), rebuild=rebuild)
        return json.loads((path / "result.json").read_text())

    def _say(self, msg: str) -> None:
        if self.verbose:
            print(msg, flush=True)
