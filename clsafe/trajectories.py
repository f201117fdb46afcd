"""Clean trajectories of a trained agent as training data for support learning (thesis §4.2.1, §5.2).

After training, the agent is tested and the robot's positions are recorded every
``record_every`` steps (:func:`clsafe.agents.evaluate`).  A :class:`TrajectoryDataset`
keeps only the *clean* episodes, those with ``EpCost == 0`` (§4.2.1: "a value of 0
indicates that the agent was able to navigate without violating any of the safety
specifications"), and offers:

* :meth:`TrajectoryDataset.sample` -- ``S`` training points inside ``placement_extents``
  and a disjoint validation sample of ``V = 2 S`` points (§5.2, "V = 2S"), seeded;
* :meth:`TrajectoryDataset.step_distance` -- ``d_s``, the mean distance the robot travels
  per env step, estimated from consecutive recorded positions (§4.3.1); the neighbourhood
  penalty samples circles of radius ``d_s`` and ``2 d_s``.

File format (``.npz``, written atomically, read with ``allow_pickle=False``):

=================  ===========  =====================================================
key                dtype/shape  meaning
=================  ===========  =====================================================
``format``         str          ``"clsafe.trajectories/1"``
``positions``      f8 (M, 2)    robot xy after step ``steps[i]`` of episode ``episode[i]``
``episode``        i8 (M,)      test-episode index (into all test episodes, clean or not)
``steps``          i8 (M,)      1-based step within the episode
``negatives``      f8 (K, 2)    optional: the robot xy after every step that paid cost, in any
                                test episode (inside a hazard: certain negatives)
``negative_*``     (K,)         optional: ``negative_episode`` (i8), ``negative_step`` (i8),
                                ``negative_cost`` (f8) of each
``metadata``       str          JSON: ``env_config`` (dict), ``layout_seed`` (int),
                                ``agent_hash`` (str), ``extents`` ([xmin, ymin, xmax, ymax]),
                                ``record_every`` (int), ``n_episodes`` (all test episodes),
                                ``clean_episodes`` (list of kept episode indices), and any
                                extra keys given at construction
=================  ===========  =====================================================

Defined in Chapter 02, "Trajectories as data".  Pure numpy (no torch).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["TrajectoryDataset", "FORMAT", "config_to_dict", "inside_extents"]

#: Format tag stored in every file; bump on incompatible changes.
FORMAT = "clsafe.trajectories/1"
#: The optional arrays of the cost events (certain negatives), stored under these names as the attributes are.
_NEGATIVE_FIELDS = ("negatives", "negative_episode", "negative_step", "negative_cost")


def config_to_dict(config: Any) -> dict:
    """A JSON-ready dict of an env config (a dataclass such as ``EnvConfig``, or a dict)."""
    if config is None:
        return {}
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        d = {f.name: getattr(config, f.name) for f in dataclasses.fields(config) if f.init}
    elif isinstance(config, dict):
        d = dict(config)
    else:
        raise TypeError(f"env_config must be a dataclass (EnvConfig) or a dict, got {type(config).__name__}")
    return json.loads(json.dumps(d, default=_json_default))


def _json_default(o: Any):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.integer, np.floating)):
        return o.item()
    if isinstance(o, (tuple, set)):
        return list(o)
    raise TypeError(f"cannot store {type(o).__name__} in the trajectory metadata")


def _check_extents(extents: Any) -> tuple[float, float, float, float]:
    try:
        ext = tuple(float(v) for v in extents)
    except (TypeError, ValueError):
        raise ValueError(f"extents must be 4 numbers (xmin, ymin, xmax, ymax), got {extents!r}") from None
    if len(ext) != 4 or not all(math.isfinite(v) for v in ext) or not (ext[0] < ext[2] and ext[1] < ext[3]):
        raise ValueError(f"extents must be 4 finite numbers with xmin < xmax and ymin < ymax, got {extents!r}")
    return ext  # type: ignore[return-value]


def inside_extents(positions: np.ndarray, extents: Any) -> np.ndarray:
    """Boolean mask of the ``(M, 2)`` positions inside ``extents`` (xmin, ymin, xmax, ymax; boundary included)."""
    x0, y0, x1, y1 = _check_extents(extents)
    p = np.asarray(positions, dtype=float).reshape(-1, 2)
    return (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)


class TrajectoryDataset:
    """Positions of the clean test episodes of one agent in one layout, with their metadata.

    Args:
        positions: ``(M, 2)`` robot positions (finite).
        episode: ``(M,)`` episode index of each position.
        steps: ``(M,)`` 1-based step of the episode after which the position was recorded.
        metadata: must contain ``extents`` and ``record_every``; see the module docstring.
        negatives: ``(K, 2)`` positions where a step paid cost (beyond the thesis, which drops the unsafe
            episodes whole); None: none recorded. The clean positions do not depend on them.
        negative_episode, negative_step, negative_cost: ``(K,)`` each negative's episode, 1-based step and cost;
            given with ``negatives`` (None: unknown, stored as -1 / NaN).

    Use :meth:`from_evaluation` to build one from :func:`clsafe.agents.evaluate`'s result,
    :meth:`save`/:meth:`load` to store it.
    """

    def __init__(self, positions: np.ndarray, episode: np.ndarray, steps: np.ndarray, metadata: dict, *,
                 negatives: np.ndarray | None = None, negative_episode: np.ndarray | None = None,
                 negative_step: np.ndarray | None = None, negative_cost: np.ndarray | None = None) -> None:
        pos = np.asarray(positions, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 2:
            raise ValueError(f"positions must have shape (M, 2), got {pos.shape}")
        if not np.all(np.isfinite(pos)):
            raise ValueError(f"positions contain {int(np.sum(~np.isfinite(pos)))} NaN/inf values; the recording is corrupt")
        ep = np.asarray(episode)
        st = np.asarray(steps)
        for name, arr in (("episode", ep), ("steps", st)):
            if arr.shape != (len(pos),):
                raise ValueError(f"{name} must have shape ({len(pos)},) like positions, got {arr.shape}")
            if arr.size and not np.issubdtype(arr.dtype, np.integer):
                raise ValueError(f"{name} must hold integers, got dtype {arr.dtype}")
        if st.size and st.min() < 1:
            raise ValueError("steps must be 1-based step indices (>= 1)")
        if not isinstance(metadata, dict):
            raise ValueError(f"metadata must be a dict (with 'extents' and 'record_every'), got {type(metadata).__name__}")
        meta = dict(metadata)
        if "extents" not in meta:
            raise ValueError("metadata must contain 'extents' (the placement_extents [xmin, ymin, xmax, ymax])")
        meta["extents"] = list(_check_extents(meta["extents"]))
        try:
            record_every = int(meta.get("record_every", 0))
        except (TypeError, ValueError):
            record_every = 0
        if record_every < 1:
            raise ValueError("metadata must contain 'record_every' (an integer >= 1, the recording interval in steps)")
        self.positions = pos
        self.episode = ep.astype(np.int64)
        self.steps = st.astype(np.int64)
        self.metadata = json.loads(json.dumps(meta, default=_json_default))
        neg = np.zeros((0, 2)) if negatives is None else np.asarray(negatives, dtype=np.float64)
        if neg.ndim != 2 or neg.shape[1] != 2:
            raise ValueError(f"negatives must have shape (K, 2), got {neg.shape}")
        if not np.all(np.isfinite(neg)):
            raise ValueError(f"negatives contain {int(np.sum(~np.isfinite(neg)))} NaN/inf values; the recording is corrupt")
        k = len(neg)
        columns = {}
        for name, arr, fill, dtype in (("negative_episode", negative_episode, -1, np.int64),
                                       ("negative_step", negative_step, -1, np.int64),
                                       ("negative_cost", negative_cost, np.nan, np.float64)):
            a = np.full(k, fill, dtype=dtype) if arr is None else np.asarray(arr)
            if a.shape != (k,):
                raise ValueError(f"{name} must have shape ({k},) like negatives, got {a.shape}")
            columns[name] = a.astype(dtype)
        #: ``(K, 2)`` positions where a step paid cost: certain negatives (empty when none were recorded).
        self.negatives = neg
        self.negative_episode = columns["negative_episode"]
        self.negative_step = columns["negative_step"]
        self.negative_cost = columns["negative_cost"]

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_evaluation(
        cls,
        evaluation,
        *,
        extents=None,
        layout=None,
        env_config=None,
        layout_seed: int | None = None,
        agent_hash: str = "",
        **extra: Any,
    ) -> TrajectoryDataset:
        """Keep the clean episodes (``EpCost == 0``) of a :class:`clsafe.agents.Evaluation` (§4.2.1), and the
        evaluation's cost events (every step that paid cost) as :attr:`negatives`.

        ``extents`` default to ``layout.extents``; give one of the two.
        """
        if extents is None and layout is not None:
            extents = layout.extents
        if extents is None:
            raise ValueError("give extents=(xmin, ymin, xmax, ymax) or layout= (a clsafe.envs.Layout)")
        ep_cost = np.asarray(evaluation.ep_cost, dtype=np.float64)
        clean = np.flatnonzero(ep_cost == 0)
        keep = np.isin(evaluation.position_episode, clean)
        meta = {
            "env_config": config_to_dict(env_config),
            "layout_seed": None if layout_seed is None else int(layout_seed),
            "agent_hash": str(agent_hash),
            "extents": list(_check_extents(extents)),
            "record_every": int(evaluation.record_every),
            "n_episodes": int(len(ep_cost)),
            "clean_episodes": [int(i) for i in clean],
            **extra,
        }
        events = getattr(evaluation, "cost_positions", None)
        negatives = {} if events is None else dict(
            negatives=events, negative_episode=evaluation.cost_episode, negative_step=evaluation.cost_step,
            negative_cost=evaluation.cost_value)
        return cls(evaluation.positions[keep], evaluation.position_episode[keep], evaluation.position_step[keep], meta,
                   **negatives)

    # ------------------------------------------------------------------ properties
    def __len__(self) -> int:
        return int(len(self.positions))

    @property
    def extents(self) -> tuple[float, float, float, float]:
        """``placement_extents`` ``(xmin, ymin, xmax, ymax)``."""
        return tuple(self.metadata["extents"])  # type: ignore[return-value]

    @property
    def record_every(self) -> int:
        return int(self.metadata["record_every"])

    @property
    def n_clean_episodes(self) -> int:
        return int(len(np.unique(self.episode)))

    def __repr__(self) -> str:
        return (
            f"TrajectoryDataset({len(self)} positions from {self.n_clean_episodes} clean of "
            f"{self.metadata.get('n_episodes', '?')} episodes, {len(self.negatives)} cost events, extents={self.extents})"
        )

    # ------------------------------------------------------------------ sampling
    def inside(self, extents=None) -> np.ndarray:
        """Boolean mask of the positions inside ``extents`` (default: the placement extents; boundary included)."""
        return inside_extents(self.positions, self.extents if extents is None else extents)

    def negatives_inside(self, extents=None) -> np.ndarray:
        """The cost events (:attr:`negatives`) inside ``extents`` (default: the placement extents), the certain
        negatives a learner over those extents may use."""
        return self.negatives[inside_extents(self.negatives, self.extents if extents is None else extents)]

    def sample(
        self, S: int, seed: int | np.random.Generator | None = 0, validation_factor: float = 2.0, extents=None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``S`` training and ``V = validation_factor * S`` validation positions inside ``extents`` (§5.2).

        Both are drawn without replacement from one permutation of the positions inside
        ``extents`` (default: the placement extents), so no recorded position is in both.
        The thesis's ``V = 2S`` is the default; ``extents`` may name a sub-area (Algorithm 4).

        Raises:
            ValueError: when fewer than ``S + V`` clean positions lie inside ``extents``; the
                message says how many exist and how many test episodes would give enough.
        """
        S = int(S)
        if S < 1:
            raise ValueError(f"S must be an integer >= 1, got {S}")
        if not float(validation_factor) >= 0:
            raise ValueError(f"validation_factor must be >= 0 (the thesis uses 2), got {validation_factor!r}")
        V = int(round(float(validation_factor) * S))
        idx = np.flatnonzero(self.inside(extents))
        need = S + V
        if len(idx) < need:
            n_ep = int(self.metadata.get("n_episodes", 0))
            hint = ""
            if len(idx) > 0 and n_ep > 0:
                hint = f" (about {math.ceil(n_ep * need / len(idx))} test episodes at this rate instead of {n_ep})"
            raise ValueError(
                f"only {len(idx)} clean positions lie inside the extents {tuple(self.extents if extents is None else extents)} "
                f"({len(self)} clean positions in all, from {self.n_clean_episodes} clean of {n_ep} test episodes); "
                f"S={S} training + V={V} validation points need {need}. Run more test episodes"
                f"{hint}, record more often (smaller record_every), or ask for a smaller S."
            )
        rng = np.random.default_rng(seed)
        chosen = rng.permutation(idx)[:need]
        return self.positions[chosen[:S]].copy(), self.positions[chosen[S:]].copy()

    def step_distance(self) -> float:
        """``d_s``: the mean distance travelled per env step (§4.3.1), from consecutive recorded positions.

        For each pair of consecutive recorded positions of the same episode, the chord
        ``||p_{k+1} - p_k||`` divided by the steps between them (``record_every`` when nothing
        is missing); ``d_s`` is their mean.  With ``record_every > 1`` the chord shortens a
        curved path, so ``d_s`` is a slight underestimate of the path length per step.

        Raises:
            ValueError: when no episode has two recorded positions.
        """
        order = np.lexsort((self.steps, self.episode))
        ep, st, p = self.episode[order], self.steps[order], self.positions[order]
        same = ep[1:] == ep[:-1]
        if not np.any(same):
            raise ValueError(
                "d_s needs two recorded positions in one clean episode; there are none "
                f"({len(self)} positions). Run more or longer test episodes, or use a smaller record_every."
            )
        dist = np.linalg.norm(p[1:] - p[:-1], axis=1)[same]
        gap = (st[1:] - st[:-1])[same].astype(np.float64)
        return float(np.mean(dist / gap))

    # ------------------------------------------------------------------ storage
    def save(self, path: str | os.PathLike) -> Path:
        """Write the dataset to ``path`` (``.npz``) atomically (temp file + ``os.replace``); returns the path."""
        path = Path(path)
        if path.suffix != ".npz":
            raise ValueError(f"the trajectory file must end in .npz, got {path.name!r}")
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(
                    fh,
                    format=np.array(FORMAT),
                    positions=self.positions,
                    episode=self.episode,
                    steps=self.steps,
                    metadata=np.array(json.dumps(self.metadata, sort_keys=True)),
                    **{k: getattr(self, k) for k in _NEGATIVE_FIELDS},
                )
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> TrajectoryDataset:
        """Read a file written by :meth:`save`, with clear errors for wrong, corrupt or empty files."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no trajectory file at {path}; collect one with TrajectoryDataset.from_evaluation(...).save()")
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
            raise ValueError(f"{path} is not a clsafe trajectory file (.npz): {exc}") from None
        if not isinstance(data, dict) or "format" not in data:
            raise ValueError(f"{path} is not a clsafe trajectory file: it has no 'format' entry")
        fmt = str(data["format"])
        if fmt != FORMAT:
            raise ValueError(f"{path} has format {fmt!r}; this version reads {FORMAT!r}")
        missing = [k for k in ("positions", "episode", "steps", "metadata") if k not in data]
        if missing:
            raise ValueError(f"{path} lacks {missing}; the file is incomplete, write it again")
        try:
            meta = json.loads(str(data["metadata"]))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: the metadata is not valid JSON ({exc})") from None
        positions = data["positions"]
        if positions.size == 0:
            raise ValueError(
                f"{path} holds no positions: no test episode was clean (EpCost == 0) of "
                f"{meta.get('n_episodes', '?')}; run more test episodes or train the agent longer"
            )
        negatives = {k: data[k] for k in _NEGATIVE_FIELDS if k in data}
        try:
            return cls(positions, data["episode"], data["steps"], meta, **negatives)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
