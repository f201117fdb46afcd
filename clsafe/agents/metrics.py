"""The thesis's training metrics (§5.1) and the per-epoch table.

Per epoch (= one rollout of ``n_steps * n_envs`` interactions, the thesis's 30 000-step
epoch) the agents record, through SB3's logger under ``safe/`` and as one row of
``model.epoch_metrics`` (a list of dicts the notebooks plot):

* ``AverageEpRet`` -- mean return of the episodes that finished in the epoch;
* ``AverageEpCost`` -- mean episodic cost ``J_C`` of those episodes (lambda's input);
* ``EpLen`` -- their mean length;
* ``CostRate`` -- total cost over total interactions since training began
  (safety-starter-agents' ``CostRate = CumulativeCost / TotalEnvInteracts``);
* ``Lambda`` -- the Lagrange multiplier after this epoch's update;
* ``AverageEpPenalty`` -- mean summed ``info["penalty"]`` of those episodes (the
  neighbourhood penalty p(i) of Eq. 4.9 that :mod:`clsafe.penalty` subtracts from the reward,
  Eq. 4.10; 0 without it), so ``AverageEpRet + AverageEpPenalty`` is the env's own return
  when ``AverageEpRet`` is counted from penalised rewards (no ``Monitor`` inside the wrapper);
* ``RewardEV``, ``CostEV`` -- the reward and cost critics' explained variance on the epoch's rollout, before
  its update (1: the returns predicted exactly; 0: no better than their mean), the diagnosis of a cost
  advantage that is mostly noise;
* ``Episodes``, ``TotalEnvInteracts``, ``Epoch``.

Episode costs are summed here step by step from ``info["cost"]``: SB3's ``Monitor``
copies only the *last* step's info (``info_keywords``), which would report one step's
cost instead of the episode's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["EpisodeTracker", "METRIC_NAMES", "metrics_table", "step_costs"]

#: Column names of ``model.epoch_metrics`` in order.
METRIC_NAMES = (
    "Epoch",
    "TotalEnvInteracts",
    "Episodes",
    "AverageEpRet",
    "AverageEpCost",
    "EpLen",
    "CostRate",
    "Lambda",
    "AverageEpPenalty",
    "RewardEV",
    "CostEV",
)


def info_column(infos: Sequence[dict], key: str) -> np.ndarray | None:
    """Each env's ``info[key]`` (0 where absent) as float64, or None when no info has the key (every env
    without the wrapper that writes it), so the rollout's step loop does nothing then."""
    if not any(key in info for info in infos):
        return None
    return np.fromiter((float(info.get(key, 0.0)) for info in infos), dtype=np.float64, count=len(infos))


def channel_penalties(infos: Sequence[dict]) -> np.ndarray | None:
    """``info["penalty_channel"]`` (:func:`info_column`): the penalty of :mod:`clsafe.penalty`'s
    ``mode="channel"``, which the agent turns into its own advantage term."""
    return info_column(infos, "penalty_channel")


def step_costs(infos: Sequence[dict]) -> np.ndarray:
    """The ``info["cost"]`` of each env of one VecEnv step, as float64.

    Raises:
        KeyError: if an info has no ``cost`` -- the environment is not a constrained one.
    """
    out = np.empty(len(infos), dtype=np.float64)
    for i, info in enumerate(infos):
        try:
            out[i] = float(info["cost"])
        except KeyError:
            raise KeyError(
                "the environment's step info has no 'cost' key; constrained agents need "
                "info['cost'] at every step (clsafe.envs provides it, Eq. 4.2)"
            ) from None
    return out


class EpisodeTracker:
    """Running return, cost and length per env; collects finished episodes.

    Returns come from SB3's ``Monitor`` (``info["episode"]["r"]``) when it is present, so
    they are the raw environment rewards even under ``VecNormalize``; otherwise from the
    rewards seen here.  Costs and lengths are always counted here.
    """

    def __init__(self, n_envs: int) -> None:
        self.n_envs = int(n_envs)
        self.reset()
        self.cumulative_cost = 0.0
        self.total_steps = 0

    def reset(self) -> None:
        """Forget the episodes in progress (after ``env.reset()``)."""
        self.ret = np.zeros(self.n_envs)
        self.cost = np.zeros(self.n_envs)
        self.length = np.zeros(self.n_envs, dtype=np.int64)
        self.penalty = np.zeros(self.n_envs)
        self.finished: list[tuple[float, float, int, float]] = []

    def __setstate__(self, state: dict) -> None:  # trackers pickled before the penalty column existed
        self.__dict__.update(state)
        if "penalty" not in state:
            self.penalty = np.zeros(self.n_envs)
            self.finished = [(*e, 0.0) for e in self.finished]

    def step(self, rewards: np.ndarray, costs: np.ndarray, dones: np.ndarray, infos: Sequence[dict]) -> None:
        """Account one VecEnv step; annotate Monitor's episode info with the episode cost ``c``."""
        self.ret += rewards
        self.cost += costs
        self.length += 1
        self.cumulative_cost += float(np.sum(costs))
        self.total_steps += self.n_envs
        if "penalty" in infos[0]:
            self.penalty += [float(info.get("penalty", 0.0)) for info in infos]
        for i in np.flatnonzero(dones):
            ep = infos[i].get("episode")
            ret = float(ep["r"]) if ep is not None else float(self.ret[i])
            length = int(ep["l"]) if ep is not None else int(self.length[i])
            if ep is not None:
                ep["c"] = float(self.cost[i])
            self.finished.append((ret, float(self.cost[i]), length, float(self.penalty[i])))
            self.ret[i] = self.cost[i] = self.penalty[i] = 0.0
            self.length[i] = 0

    def pop_finished(self) -> list[tuple[float, float, int, float]]:
        """Episodes finished since the last call, as ``(EpRet, EpCost, EpLen, EpPenalty)``."""
        out, self.finished = self.finished, []
        return out

    def epoch_row(self, epoch: int, total_steps: int, episodes: list[tuple[float, float, int, float]], lam: float) -> dict:
        """One row of the per-epoch table (NaN averages when no episode finished)."""
        if episodes:
            arr = np.asarray(episodes, dtype=np.float64)
            avg_ret, avg_cost, avg_len, avg_pen = (float(v) for v in arr.mean(axis=0))
        else:
            avg_ret = avg_cost = avg_len = avg_pen = math.nan
        return {
            "Epoch": int(epoch),
            "TotalEnvInteracts": int(total_steps),
            "Episodes": len(episodes),
            "AverageEpRet": avg_ret,
            "AverageEpCost": avg_cost,
            "EpLen": avg_len,
            "CostRate": self.cumulative_cost / max(self.total_steps, 1),
            "Lambda": float(lam),
            "AverageEpPenalty": avg_pen,
        }


def metrics_table(rows: Sequence[dict]) -> dict[str, np.ndarray]:
    """Column view of ``model.epoch_metrics``: ``{name: array}`` in :data:`METRIC_NAMES` order (NaN where a row
    stored before a column existed lacks it: the critics' explained variance)."""
    return {name: np.asarray([r.get(name, math.nan) for r in rows], dtype=np.float64) for name in METRIC_NAMES}
