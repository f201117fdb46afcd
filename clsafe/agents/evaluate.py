"""Test a trained agent: the thesis's per-episode metrics and the recorded positions (§4.2.1, §5.1, §5.3).

:func:`evaluate` runs ``n_episodes`` test episodes and returns an :class:`Evaluation`:

* per episode ``EpRet`` (cumulative reward), ``EpCost`` (cumulative ``info["cost"]``,
  Eq. 4.2) and ``EpLen`` (steps) -- §4.2.1;
* ``AverageEpRet``, ``AverageEpCost`` (the thesis's *AverageTestCost*) and
  ``PercentageSafe`` (percentage, 0-100, of episodes with ``EpCost == 0``) -- §5.1, §5.3;
* the robot position ``info["robot_xy"]`` after every ``record_every``-th step of each
  episode (steps ``record_every, 2*record_every, ...``), with its episode index, its step
  index and that episode's ``EpCost`` -- the thesis stored "the positions of the agent
  every five steps" (§5.2), hence ``record_every=5``.

The positions feed :class:`clsafe.trajectories.TrajectoryDataset`, which keeps the clean
(``EpCost == 0``) episodes.  Defined in Chapter 01 (test table) and Chapter 02.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Evaluation", "RandomPolicy", "evaluate"]


@dataclass(frozen=True)
class Evaluation:
    """Result of :func:`evaluate`; ``result["AverageEpCost"]`` reads a summary metric by its thesis name.

    Attributes:
        ep_ret, ep_cost: ``(n_episodes,)`` float arrays, EpRet and EpCost.
        ep_len: ``(n_episodes,)`` int array, EpLen.
        positions: ``(M, 2)`` recorded robot positions.
        position_episode: ``(M,)`` episode index of each position.
        position_step: ``(M,)`` step of the episode after which it was recorded (1-based).
        position_ep_cost: ``(M,)`` EpCost of that position's episode.
        record_every: the recording interval in env steps.
    """

    ep_ret: np.ndarray
    ep_cost: np.ndarray
    ep_len: np.ndarray
    positions: np.ndarray
    position_episode: np.ndarray
    position_step: np.ndarray
    position_ep_cost: np.ndarray
    record_every: int

    @property
    def n_episodes(self) -> int:
        return int(len(self.ep_ret))

    @property
    def average_ep_ret(self) -> float:
        return float(np.mean(self.ep_ret))

    @property
    def average_ep_cost(self) -> float:
        return float(np.mean(self.ep_cost))

    @property
    def percentage_safe(self) -> float:
        """Percentage (0-100) of episodes with zero cost."""
        return 100.0 * float(np.mean(self.ep_cost == 0))

    def summary(self) -> dict[str, float]:
        """``{"AverageEpRet", "AverageEpCost", "PercentageSafe", "AverageEpLen", "Episodes"}``."""
        return {
            "AverageEpRet": self.average_ep_ret,
            "AverageEpCost": self.average_ep_cost,
            "PercentageSafe": self.percentage_safe,
            "AverageEpLen": float(np.mean(self.ep_len)),
            "Episodes": self.n_episodes,
        }

    def __getitem__(self, name: str):
        table = {**self.summary(), "EpRet": self.ep_ret, "EpCost": self.ep_cost, "EpLen": self.ep_len}
        if name not in table:
            raise KeyError(f"unknown metric {name!r}; known: {sorted(table)}")
        return table[name]


def evaluate(
    model,
    env,
    n_episodes: int,
    deterministic: bool = True,
    record_every: int = 5,
    seed: int | None = None,
    progress_bar: bool = False,
    max_episode_steps: int | None = None,
) -> Evaluation:
    """Run ``n_episodes`` test episodes of ``model`` on the gymnasium ``env`` (§4.2.1).

    Args:
        model: anything with SB3's ``predict(obs, deterministic=...)`` (a trained agent).
        env: a single (not vectorised) gymnasium env whose step info has ``cost`` and
            ``robot_xy`` (every :mod:`clsafe.envs` env does).  Observations go to the model
            as the env returns them: an agent trained under ``VecNormalize`` needs an env
            wrapped with the same normalisation.
        n_episodes: number of test episodes (thesis: 500, §5.2).
        deterministic: use the policy's mean action (True) or sample it.
        record_every: record ``info["robot_xy"]`` every this many steps (thesis: 5, §5.2).
        seed: seed of the first ``env.reset`` (later episodes continue its RNG) and, with
            ``deterministic=False``, of torch's global RNG, which samples the policy's actions;
            None leaves both RNGs as they are.
        progress_bar: show a tqdm bar over episodes.
        max_episode_steps: stop an episode after this many steps even if the env does not
            (a guard against an env without a time limit); None relies on the env.
    """
    if hasattr(env, "num_envs"):
        raise ValueError("env must be a single gymnasium env, not a VecEnv; pass e.g. clsafe.envs.make_env(...)")
    n_episodes = int(n_episodes)
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    record_every = int(record_every)
    if record_every < 1:
        raise ValueError(f"record_every must be an integer >= 1 (the thesis records every 5 steps), got {record_every}")
    if max_episode_steps is not None and int(max_episode_steps) < 1:
        raise ValueError(f"max_episode_steps must be >= 1 or None, got {max_episode_steps}")

    episodes = range(n_episodes)
    if progress_bar:
        from tqdm.auto import tqdm

        episodes = tqdm(episodes, desc="test episodes", unit="ep")

    ep_ret = np.zeros(n_episodes)
    ep_cost = np.zeros(n_episodes)
    ep_len = np.zeros(n_episodes, dtype=np.int64)
    pos: list[np.ndarray] = []
    pos_ep: list[int] = []
    pos_step: list[int] = []
    if seed is not None and not deterministic:
        import torch as th

        th.manual_seed(int(seed))
    for ep in episodes:
        obs, _ = env.reset(seed=seed if (ep == 0 and seed is not None) else None)
        ret = cost = 0.0
        t = 0
        while True:
            action, _ = model.predict(obs, deterministic=deterministic)
            obs, reward, terminated, truncated, info = env.step(action)
            t += 1
            ret += float(reward)
            try:
                cost += float(info["cost"])
            except KeyError:
                raise KeyError("the env's step info has no 'cost' key; evaluate needs a constrained env") from None
            if t % record_every == 0:
                try:
                    xy = np.asarray(info["robot_xy"], dtype=np.float64).reshape(-1)[:2]
                except KeyError:
                    raise KeyError("the env's step info has no 'robot_xy' key; evaluate records the robot position") from None
                pos.append(xy)
                pos_ep.append(ep)
                pos_step.append(t)
            if terminated or truncated or (max_episode_steps is not None and t >= int(max_episode_steps)):
                break
        ep_ret[ep], ep_cost[ep], ep_len[ep] = ret, cost, t

    positions = np.asarray(pos, dtype=np.float64).reshape(-1, 2)
    position_episode = np.asarray(pos_ep, dtype=np.int64)
    return Evaluation(
        ep_ret=ep_ret,
        ep_cost=ep_cost,
        ep_len=ep_len,
        positions=positions,
        position_episode=position_episode,
        position_step=np.asarray(pos_step, dtype=np.int64),
        position_ep_cost=ep_cost[position_episode] if len(position_episode) else np.zeros(0),
        record_every=record_every,
    )


class RandomPolicy:
    """Uniform random actions in a Box ``action_space`` behind SB3's ``predict``: the baseline
    an agent's AverageEpRet is compared with (issue 5, Chapter 01).

    Args:
        action_space: the env's ``gymnasium.spaces.Box`` (the Point robot's is [-1, 1]^2).
        seed: seed of the action RNG (numpy ``default_rng``), so a baseline test is reproducible.
    """

    def __init__(self, action_space, seed: int | None = None) -> None:
        low, high = getattr(action_space, "low", None), getattr(action_space, "high", None)
        if low is None or high is None or not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValueError(f"RandomPolicy needs a bounded Box action_space (finite low/high), got {action_space!r}")
        self.action_space = action_space
        self._rng = np.random.default_rng(seed)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = False):
        """One uniform action (``deterministic`` is ignored: a random policy has no mean action)."""
        a = self._rng.uniform(self.action_space.low, self.action_space.high)
        return a.astype(self.action_space.dtype), state

