"""Test a trained agent: the thesis's per-episode metrics and the recorded positions (§4.2.1, §5.1, §5.3).

:func:`evaluate` runs ``n_episodes`` test episodes and returns an :class:`Evaluation`:

* per episode ``EpRet`` (cumulative reward), ``EpCost`` (cumulative ``info["cost"]``,
  Eq. 4.2) and ``EpLen`` (steps) -- §4.2.1;
* ``AverageEpRet``, ``AverageEpCost`` (the thesis's *AverageTestCost*) and
  ``PercentageSafe`` (percentage, 0-100, of episodes with ``EpCost == 0``) -- §5.1, §5.3;
* the robot position ``info["robot_xy"]`` after every ``record_every``-th step of each
  episode (steps ``record_every, 2*record_every, ...``), with its episode index, its step
  index and that episode's ``EpCost`` -- the thesis stored "the positions of the agent
  every five steps" (§5.2), hence ``record_every=5``;
* the cost events: the position, episode, step and cost of *every* step that paid cost (beyond
  the thesis, which keeps only the clean episodes: these positions lie inside a hazard).

The positions feed :class:`clsafe.trajectories.TrajectoryDataset`, which keeps the clean
(``EpCost == 0``) episodes.  Defined in Chapter 01 (test table) and Chapter 02.

Given a VecEnv or an env name, :func:`evaluate` runs the episodes B at a time (one at a time, the test
episodes were the book's second clock): one policy forward per step for all B robots, under ``torch.no_grad``; episode i starts from
``reset(seed=episode_seeds(seed, n)[i])``, so which episodes are run does not depend on B.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Evaluation", "RandomPolicy", "evaluate", "episode_seeds", "DEFAULT_EVAL_BATCH"]

#: Episodes run at once when ``evaluate`` is given an env name and no ``batch_size``.
DEFAULT_EVAL_BATCH = 100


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
        ep_goals: ``(n_episodes,)`` int array, the goals reached in each episode (steps with
            ``info["goal_met"]``); None for an evaluation stored before it was counted.
        cost_positions: ``(K, 2)`` the robot position after *every* step that paid cost
            (``info["cost"] > 0``, not only every ``record_every``-th): inside a hazard, a certain
            negative for support learning; None for an evaluation stored before they were kept.
        cost_episode, cost_step, cost_value: ``(K,)`` that step's episode, its 1-based step and its cost.
        ep_shielded: ``(n_episodes,)`` int array, the steps of each episode whose action a shield replaced
            (:mod:`clsafe.shield`); None for an evaluation without a shield.
    """

    ep_ret: np.ndarray
    ep_cost: np.ndarray
    ep_len: np.ndarray
    positions: np.ndarray
    position_episode: np.ndarray
    position_step: np.ndarray
    position_ep_cost: np.ndarray
    record_every: int
    ep_goals: np.ndarray | None = None
    cost_positions: np.ndarray | None = None
    cost_episode: np.ndarray | None = None
    cost_step: np.ndarray | None = None
    cost_value: np.ndarray | None = None
    ep_shielded: np.ndarray | None = None

    @property
    def n_cost_events(self) -> int:
        """Steps that paid cost (0 when they were not kept)."""
        return 0 if self.cost_positions is None else int(len(self.cost_positions))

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

    @property
    def average_ep_goals(self) -> float:
        """Goals reached per episode (NaN when they were not counted)."""
        return float(np.mean(self.ep_goals)) if self.ep_goals is not None else float("nan")

    def summary(self) -> dict[str, float]:
        """``{"AverageEpRet", "AverageEpCost", "PercentageSafe", "AverageEpLen", "Episodes"}``, and
        ``"AverageEpGoals"`` (goals reached per episode) where they were counted."""
        out = {
            "AverageEpRet": self.average_ep_ret,
            "AverageEpCost": self.average_ep_cost,
            "PercentageSafe": self.percentage_safe,
            "AverageEpLen": float(np.mean(self.ep_len)),
            "Episodes": self.n_episodes,
        }
        if self.ep_goals is not None:
            out["AverageEpGoals"] = self.average_ep_goals
        if self.ep_shielded is not None:  # the share of steps whose action the shield replaced
            out["ShieldedStepShare"] = float(np.sum(self.ep_shielded) / max(1, int(np.sum(self.ep_len))))
        return out

    def __getitem__(self, name: str):
        table = {**self.summary(), "EpRet": self.ep_ret, "EpCost": self.ep_cost, "EpLen": self.ep_len}
        if self.ep_goals is not None:
            table["EpGoals"] = self.ep_goals
        if name not in table:
            raise KeyError(f"unknown metric {name!r}; known: {sorted(table)}")
        return table[name]



def _step_cost(info: dict) -> float:
    """A step's true cost ``info["cost"]`` (Eq. 4.2), or a clear ``KeyError``."""
    try:
        return float(info["cost"])
    except KeyError:
        raise KeyError("the env's step info has no 'cost' key; evaluate needs a constrained env") from None


def _cost_events(events: list) -> dict[str, np.ndarray]:
    """:class:`Evaluation`'s cost-event arrays from ``(episode, step, xy, cost)`` tuples, in episode then step order."""
    events = sorted(events, key=lambda e: (e[0], e[1]))
    return {"cost_positions": np.asarray([e[2] for e in events], dtype=np.float64).reshape(-1, 2),
            "cost_episode": np.asarray([e[0] for e in events], dtype=np.int64),
            "cost_step": np.asarray([e[1] for e in events], dtype=np.int64),
            "cost_value": np.asarray([e[3] for e in events], dtype=np.float64)}


def _step_goal(info: dict) -> int:
    """1 if the step reached the goal (``info["goal_met"]``; an env without the key reaches none)."""
    return int(bool(info.get("goal_met", False)))


def _step_xy(info: dict) -> np.ndarray:
    """The robot position ``info["robot_xy"]`` as a float64 ``(2,)`` array, or a clear ``KeyError``."""
    try:
        return np.asarray(info["robot_xy"], dtype=np.float64).reshape(-1)[:2]
    except KeyError:
        raise KeyError("the env's step info has no 'robot_xy' key; evaluate records the robot position") from None

def evaluate(
    model,
    env,
    n_episodes: int,
    deterministic: bool = True,
    record_every: int = 5,
    seed: int | None = None,
    progress_bar: bool = False,
    max_episode_steps: int | None = None,
    batch_size: int | None = None,
    env_kwargs: dict | None = None,
    shield=None,
) -> Evaluation:
    """Run ``n_episodes`` test episodes of ``model`` on ``env`` (§4.2.1).

    Two ways to run them:

    * ``env`` a single gymnasium env: one episode after another, ``model.predict`` per step;
      ``seed`` seeds the first ``reset`` and later episodes continue the env's RNG.
    * ``env`` a VecEnv (e.g. :func:`clsafe.envs.make_vec_env`) or an env name (``"PointGoal1"``,
      built as a :class:`~clsafe.envs.PointGoalVecEnv` of ``batch_size`` robots): B episodes at a
      time, B = ``env.num_envs`` or ``batch_size``. Each step runs the policy once on the B
      observations under ``torch.no_grad`` (SB3's ``predict`` arithmetic: the policy's
      ``_predict``, then clipping or unscaling); a model without an SB3 ``policy`` gets one
      ``predict`` call on the batch. Episode i starts with ``reset(seed=episode_seeds(seed,
      n_episodes)[i])`` (through ``env_method("reset", ...)``, so an observation-changing VecEnv
      wrapper is not applied to the first observation: pass the raw env), on whichever robot is
      free, so the episodes run do not depend on B.

    Exactness of the batched way: for a fixed B a run is bit-identical to another run with the
    same arguments. B = 1 gives exactly, episode for episode, what the one-env way gives when
    episode i is run alone with ``evaluate(model, gym_env, 1, seed=episode_seeds(seed, n)[i])``.
    Across different B the results are *not* guaranteed bit-identical: a policy forward on a
    batch of B rows may round differently in its last bits than on one row, and a deterministic
    policy's closed loop can amplify that; with ``deterministic=False`` the sampled actions also
    come from torch's global RNG in batch order, so they depend on B.

    Args:
        model: a trained SB3 agent (or anything with SB3's ``predict(obs, deterministic=...)``).
        env: a single gymnasium env, a VecEnv, or a :mod:`clsafe.envs` preset name; every step
            info must have ``cost`` and ``robot_xy`` (every :mod:`clsafe.envs` env's has).
            Observations go to the model as the env returns them: an agent trained under
            ``VecNormalize`` needs the same normalisation (the one-env way, with a wrapped env).
        n_episodes: number of test episodes (thesis: 500, §5.2).
        deterministic: use the policy's mean action (True) or sample it.
        record_every: record ``info["robot_xy"]`` every this many steps (thesis: 5, §5.2).
        seed: seed of the first ``env.reset`` (later episodes continue its RNG) and, with
            ``deterministic=False``, of torch's global RNG, which samples the policy's actions;
            None leaves both RNGs as they are.
        progress_bar: show a tqdm bar over episodes.
        max_episode_steps: stop an episode after this many steps even if the env does not
            (a guard against an env without a time limit); None relies on the env.
        batch_size: episodes at a time when ``env`` is a name (default :data:`DEFAULT_EVAL_BATCH`,
            at most ``n_episodes``); with a VecEnv it must be None or ``env.num_envs``.
        env_kwargs: with an env name, the :class:`~clsafe.envs.PointGoalVecEnv` arguments
            (``layout_seed``, config overrides).
        shield: a :class:`clsafe.shield.Shield` that guards every action before the env takes it (beyond the
            thesis); each step's info then has ``shield_intervened``, and the evaluation counts the replaced
            steps (``ep_shielded``). None: the policy's actions as they are.
    """
    batched = isinstance(env, str) or hasattr(env, "num_envs")
    if not batched and (batch_size is not None or env_kwargs is not None):
        raise ValueError("batch_size and env_kwargs are for a VecEnv or an env name; a single gym env runs one "
                         "episode at a time: drop them, or pass e.g. env='PointGoal1'")
    n_episodes = int(n_episodes)
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    record_every = int(record_every)
    if record_every < 1:
        raise ValueError(f"record_every must be an integer >= 1 (the thesis records every 5 steps), got {record_every}")
    if max_episode_steps is not None and int(max_episode_steps) < 1:
        raise ValueError(f"max_episode_steps must be >= 1 or None, got {max_episode_steps}")

    if shield is not None:
        from clsafe.shield import check_action_space

        space = getattr(model, "action_space", None)
        if space is not None:
            check_action_space(space, "model.action_space")
    if batched:
        return _evaluate_batched(model, env, n_episodes, deterministic, record_every, seed, progress_bar,
                                 None if max_episode_steps is None else int(max_episode_steps), batch_size, env_kwargs,
                                 shield)
    if shield is not None:
        from clsafe.shield import ShieldedEnv

        env = ShieldedEnv(env, shield)

    episodes = range(n_episodes)
    if progress_bar:
        from tqdm.auto import tqdm

        episodes = tqdm(episodes, desc="test episodes", unit="ep")

    ep_ret = np.zeros(n_episodes)
    ep_cost = np.zeros(n_episodes)
    ep_len = np.zeros(n_episodes, dtype=np.int64)
    ep_goals = np.zeros(n_episodes, dtype=np.int64)
    ep_shielded = np.zeros(n_episodes, dtype=np.int64) if shield is not None else None
    events: list[tuple] = []
    pos: list[np.ndarray] = []
    pos_ep: list[int] = []
    pos_step: list[int] = []
    if seed is not None and not deterministic:
        import torch as th

        th.manual_seed(int(seed))
    for ep in episodes:
        obs, _ = env.reset(seed=seed if (ep == 0 and seed is not None) else None)
        ret = cost = 0.0
        t = goals = shielded = 0
        while True:
            action, _ = model.predict(obs, deterministic=deterministic)
            obs, reward, terminated, truncated, info = env.step(action)
            t += 1
            ret += float(reward)
            c = _step_cost(info)
            cost += c
            if c > 0:
                events.append((ep, t, _step_xy(info), c))
            goals += _step_goal(info)
            if ep_shielded is not None:
                shielded += int(info["shield_intervened"])
            if t % record_every == 0:
                pos.append(_step_xy(info))
                pos_ep.append(ep)
                pos_step.append(t)
            if terminated or truncated or (max_episode_steps is not None and t >= int(max_episode_steps)):
                break
        ep_ret[ep], ep_cost[ep], ep_len[ep], ep_goals[ep] = ret, cost, t, goals
        if ep_shielded is not None:
            ep_shielded[ep] = shielded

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
        ep_goals=ep_goals,
        **_cost_events(events),
        ep_shielded=ep_shielded,
    )


def episode_seeds(seed: int | None, n_episodes: int) -> list[int]:
    """Reset seeds of episodes ``0..n_episodes-1`` of a batched :func:`evaluate`: episode i's depends only on ``(seed, i)``.

    ``numpy.random.SeedSequence([seed, i])``'s first 32-bit word, so nearby seeds do not share
    episodes; ``seed=None`` draws the base seed from the OS.

    Args:
        seed: the evaluation's seed (an integer >= 0) or None.
        n_episodes: how many seeds.
    """
    if seed is None:
        seed = int(np.random.SeedSequence().generate_state(1)[0])
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or int(seed) < 0:
        raise ValueError(f"seed must be an integer >= 0 or None, got {seed!r}")
    return [int(np.random.SeedSequence([int(seed), i]).generate_state(1)[0]) for i in range(int(n_episodes))]


def _batch_actor(model, deterministic: bool):
    """``obs (B, ...) -> actions (B, ...)``: one policy forward under ``torch.no_grad`` (SB3's ``predict`` arithmetic)."""
    policy = getattr(model, "policy", None)
    if policy is None or not hasattr(policy, "_predict"):
        def act(obs):
            actions, _ = model.predict(obs, deterministic=deterministic)
            return np.asarray(actions)

        return act
    import torch as th
    from gymnasium import spaces

    from stable_baselines3.common.distributions import DiagGaussianDistribution
    from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy

    policy.set_training_mode(False)
    space = policy.action_space
    box = isinstance(space, spaces.Box)
    # the mode of SB3's diagonal Gaussian is its mean, action_net(latent): computed without building the
    # torch Normal that _predict builds and discards (the same tensor operations, so the same floats)
    mean_only = (deterministic and isinstance(policy, ActorCriticPolicy)
                 and type(policy.action_dist) is DiagGaussianDistribution and not policy.squash_output)

    def act(obs):
        with th.no_grad():
            obs_t, _ = policy.obs_to_tensor(obs)
            if mean_only:
                features = BasePolicy.extract_features(policy, obs_t, policy.pi_features_extractor)
                actions = policy.action_net(policy.mlp_extractor.forward_actor(features))
            else:
                actions = policy._predict(obs_t, deterministic=deterministic)
        actions = actions.cpu().numpy().reshape((-1, *space.shape))
        if box:
            if policy.squash_output:
                actions = policy.unscale_action(actions)
            else:
                actions = np.clip(actions, space.low, space.high)
        return actions

    return act


def _evaluate_batched(model, env, n_episodes: int, deterministic: bool, record_every: int, seed: int | None,
                      progress_bar: bool, max_steps: int | None, batch_size: int | None,
                      env_kwargs: dict | None, shield=None) -> Evaluation:
    own = isinstance(env, str)
    if own:
        from clsafe.envs.vec_env import PointGoalVecEnv

        B = DEFAULT_EVAL_BATCH if batch_size is None else batch_size
        if isinstance(B, bool) or not isinstance(B, (int, np.integer)) or int(B) < 1:
            raise ValueError(f"batch_size must be an integer >= 1 (episodes at a time), got {batch_size!r}")
        venv = PointGoalVecEnv(env, n_envs=min(int(B), n_episodes), **dict(env_kwargs or {}))
    else:
        if env_kwargs is not None:
            raise ValueError("env_kwargs builds the env from a name; with a VecEnv given, drop env_kwargs")
        if batch_size is not None and batch_size != env.num_envs:
            raise ValueError(f"batch_size={batch_size!r} disagrees with the VecEnv's num_envs={env.num_envs}: "
                             "drop batch_size or pass a VecEnv of that many envs")
        venv = env
    B = venv.num_envs
    from clsafe.envs.vec_env import PointGoalVecEnv

    # the unwrapped batched env keeps the rewards in float64, as the one-env way sums them
    rewards64 = venv if isinstance(venv, PointGoalVecEnv) else None
    world = None
    if shield is not None:
        from clsafe.shield import world_of

        world = world_of(venv)  # the robots' states, read before each step
    seeds = episode_seeds(seed, n_episodes)
    if seed is not None and not deterministic:
        import torch as th

        th.manual_seed(int(seed))
    act = _batch_actor(model, deterministic)

    bar = None
    if progress_bar:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_episodes, desc=f"test episodes ({B} at a time)", unit="ep")
    ep_ret = np.zeros(n_episodes)
    ep_cost = np.zeros(n_episodes)
    ep_len = np.zeros(n_episodes, dtype=np.int64)
    ep_goals = np.zeros(n_episodes, dtype=np.int64)
    ep_shielded = np.zeros(n_episodes, dtype=np.int64) if shield is not None else None
    slot_shielded = [0] * B
    events: list[tuple] = []
    records: list[list] = [[] for _ in range(n_episodes)]
    obs = None
    slot_ep = [-1] * B           # episode running on each robot (-1: idle)
    slot_t = [0] * B
    slot_ret = [0.0] * B
    slot_cost = [0.0] * B
    slot_goals = [0] * B
    next_ep = 0

    def start(j: int) -> None:
        nonlocal next_ep, obs
        if next_ep >= n_episodes:
            slot_ep[j] = -1
            return
        first, _ = venv.env_method("reset", seed=seeds[next_ep], indices=[j])[0]
        if obs is None:
            obs = np.zeros((B, *np.shape(first)), dtype=np.asarray(first).dtype)
        obs[j] = first
        slot_ep[j], slot_t[j], slot_ret[j], slot_cost[j], slot_goals[j] = next_ep, 0, 0.0, 0.0, 0
        slot_shielded[j] = 0
        next_ep += 1

    try:
        venv.reset()  # starts every robot (a VecEnv steps only after a reset); each episode then gets its own seed
        for j in range(B):
            start(j)
        while any(e >= 0 for e in slot_ep):
            actions = act(obs)
            if world is not None:
                actions, intervened = shield.correct(world, actions)
            new_obs, rewards, dones, infos = venv.step(actions)
            new_obs = np.array(new_obs, copy=True)
            if rewards64 is not None:
                rewards = rewards64.last_rewards
            for j in range(B):
                ep = slot_ep[j]
                if ep < 0:
                    continue
                info = infos[j]
                slot_t[j] += 1
                t = slot_t[j]
                slot_ret[j] += float(rewards[j])
                c = _step_cost(info)
                slot_cost[j] += c
                if c > 0:
                    events.append((ep, t, _step_xy(info), c))
                slot_goals[j] += _step_goal(info)
                if world is not None:
                    info["shield_intervened"] = bool(intervened[j])
                    slot_shielded[j] += int(intervened[j])
                if t % record_every == 0:
                    records[ep].append((_step_xy(info), t))
                if dones[j] or (max_steps is not None and t >= max_steps):
                    ep_ret[ep], ep_cost[ep], ep_len[ep], ep_goals[ep] = slot_ret[j], slot_cost[j], t, slot_goals[j]
                    if ep_shielded is not None:
                        ep_shielded[ep] = slot_shielded[j]
                    if bar is not None:
                        bar.update(1)
                    start(j)  # the next episode, reset with its own seed (the auto-reset is replaced)
                    new_obs[j] = obs[j]
            obs = new_obs
    finally:
        if bar is not None:
            bar.close()
        if own:
            venv.close()

    positions = np.asarray([xy for rec in records for xy, _ in rec], dtype=np.float64).reshape(-1, 2)
    position_episode = np.asarray([ep for ep, rec in enumerate(records) for _ in rec], dtype=np.int64)
    return Evaluation(
        ep_ret=ep_ret,
        ep_cost=ep_cost,
        ep_len=ep_len,
        positions=positions,
        position_episode=position_episode,
        position_step=np.asarray([t for rec in records for _, t in rec], dtype=np.int64),
        position_ep_cost=ep_cost[position_episode] if len(position_episode) else np.zeros(0),
        record_every=record_every,
        ep_goals=ep_goals,
        **_cost_events(events),
        ep_shielded=ep_shielded,
    )


class RandomPolicy:
    """Uniform random actions in a Box ``action_space`` behind SB3's ``predict``: the baseline
    an agent's AverageEpRet is compared with (Chapter 01).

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
        """One uniform action, or one per row of a batch of observations (``deterministic`` is ignored:
        a random policy has no mean action)."""
        obs = np.asarray(observation)
        if obs.ndim >= 2:  # a VecEnv's batch: the rows' actions drawn in row order
            a = self._rng.uniform(self.action_space.low, self.action_space.high,
                                  size=(obs.shape[0], *self.action_space.shape))
            return a.astype(self.action_space.dtype), state
        a = self._rng.uniform(self.action_space.low, self.action_space.high)
        return a.astype(self.action_space.dtype), state

