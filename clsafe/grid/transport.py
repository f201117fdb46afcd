"""Artifacts as bytes: a worker returns each artifact it built as a tar, the driver commits it atomically.

So workers need no shared filesystem, and a retried or duplicated task never writes twice.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import tarfile
import tempfile
from pathlib import Path

__all__ = ["tar_artifact", "commit_artifact"]


def tar_artifact(folder: str | os.PathLike) -> bytes:
    """The artifact folder as the bytes of an uncompressed tar (files in sorted order, paths relative)."""
    folder = Path(folder)
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        for p in sorted(folder.rglob("*")):
            tar.add(p, arcname=str(p.relative_to(folder)), recursive=False)
    return buf.getvalue()


def commit_artifact(profile_root: str | os.PathLike, name: str, data: bytes) -> bool:
    """Put the tar ``data`` of artifact ``name`` (``"kind/hash"``) into the store at ``profile_root``, atomically.

    Unpacked into a ``.tmp-*`` sibling, checked (its ``meta.json`` names this hash) and renamed into
    place; returns False, writing nothing, when a complete fresh copy is already there.

    Parameters:
        profile_root: ``artifacts/v2/<profile>`` (:attr:`clsafe.artifacts.ArtifactStore.root`).
        name: ``kind/hash``.
        data: :func:`tar_artifact` of the folder.
    """
    from clsafe.artifacts import META, ArtifactStore

    kind, _, key = name.partition("/")
    store = ArtifactStore(profile_root, verbose=False)
    final = Path(profile_root) / kind / key
    old = _read_meta(final)
    if old is not None and old.get("config_hash") == key and store.is_fresh(kind, old["config"]):
        return False
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".tmp-{key}-"))
    try:
        with tarfile.open(fileobj=io.BytesIO(data), mode="r:") as tar:
            tar.extractall(tmp, filter="data")
        meta = _read_meta(tmp)
        if meta is None or meta.get("config_hash") != key:
            raise ValueError(f"the tar of {name} holds no meta.json of that hash; the task's result is corrupt")
        if final.exists():  # partial or stale: replaced
            aside = final.with_name(f".old-{key}-{os.getpid()}")
            os.rename(final, aside)
            shutil.rmtree(aside, ignore_errors=True)
        try:
            os.rename(tmp, final)
        except OSError:  # another committer won the race: its copy stays
            shutil.rmtree(tmp, ignore_errors=True)
            return False
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    assert (final / META).is_file()
    return True


def _read_meta(folder: Path) -> dict | None:
    try:
        return json.loads((folder / "meta.json").read_text())
    except (FileNotFoundError, NotADirectoryError, json.JSONDecodeError):
        return None
