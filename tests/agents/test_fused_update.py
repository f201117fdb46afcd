"""The fused PPO-Lagrangian update (Eq. 4.4, §4.1.3) against the reference computation.

The fast path computes the loss and its gradient by hand on the pinned kernels
(:mod:`clsafe.agents.kernels`); the reference is torch's autograd over SB3's own modules
(``evaluate_actions`` and the cost critic), the same loss written in torch. They must agree to
float tolerance on a real rollout, for every parameter, and after one Adam step.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import CallbackList
from torch import nn
from torch.nn import functional as F

from clsafe import numerics
from clsafe.agents import PPOLagrangian, kernels
from clsafe.envs import make_vec_env

needs_avx2 = pytest.mark.skipif(numerics.kernel_branch() != "avx2",
                                reason="the pinned kernels need the avx2 branch (a CPU with AVX2 and FMA)")


def _model(perturb: bool = False, **kwargs) -> PPOLagrangian:
    """A model with one rollout in its buffer (``perturb``: weights moved off their initialisation first)."""
    env = make_vec_env("PointGoal1", 4, seed=0, layout_seed=0)
    model = PPOLagrangian("MlpPolicy", env, n_steps=250, batch_size=250, n_epochs=2, seed=0, **kwargs)
    if perturb:
        _perturb(model)
    _, callback = model._setup_learn(1000, CallbackList([]))
    callback.init_callback(model)
    model.collect_rollouts(model.env, callback, model.rollout_buffer, model.n_steps)
    return model


def _reference_loss(model, batch, clip_range=0.2, clip_range_vf=None):
    """PPO's clipped loss + entropy + value + cost-critic losses, with torch's autograd over SB3's modules."""
    policy = model.policy
    values, log_prob, entropy = policy.evaluate_actions(batch.observations, batch.actions)
    cost_values = policy.predict_cost_values(batch.observations).flatten()
    values = values.flatten()
    ratio = th.exp(log_prob - batch.old_log_prob)
    adv = batch.advantages
    policy_loss = -th.min(adv * ratio, adv * th.clamp(ratio, 1 - clip_range, 1 + clip_range)).mean()
    if clip_range_vf is not None:
        values = batch.old_values + th.clamp(values - batch.old_values, -clip_range_vf, clip_range_vf)
    return (policy_loss + model.ent_coef * -th.mean(entropy) + model.vf_coef * F.mse_loss(batch.returns, values)
            + F.mse_loss(batch.cost_returns, cost_values))


def _perturb(model, scale=0.05):
    """Move the weights off their initialisation (and log_std off 0) so that the clip and ratio matter."""
    g = th.Generator().manual_seed(1)
    with th.no_grad():
        for p in model.policy.parameters():
            p.add_(scale * th.randn(p.shape, generator=g))


@needs_avx2
@pytest.mark.parametrize("ent_coef, clip_range_vf", [(0.0, None), (0.01, 0.05)])
def test_the_hand_written_gradient_equals_autograd_on_sb3s_modules(ent_coef, clip_range_vf):
    model = _model(ent_coef=ent_coef)
    _perturb(model)
    batch = next(model.rollout_buffer.get(250))
    stacks = model._fused_layers()
    assert stacks is not None
    stats, step = model._kernel_minibatch(batch, stacks, 0.2, clip_range_vf)
    params = list(model.policy.parameters())
    for p in params:
        p.grad = None
    step()
    fast = [p.grad.clone() for p in params]
    model.policy.optimizer.zero_grad()
    ref = _reference_loss(model, batch, 0.2, clip_range_vf)
    ref.backward()
    assert abs(stats["loss"] - float(ref.detach())) <= 1e-4 * max(1.0, abs(float(ref.detach())))
    for (name, p), g in zip(model.policy.named_parameters(), fast):
        assert p.grad is not None, name
        scale = float(p.grad.abs().max()) + 1e-6
        assert float((g - p.grad).abs().max()) <= 1e-4 * scale, name
    # the clip and the ratio are exercised: some samples have left the trust region
    assert stats["clip"] > 0.0


@needs_avx2
def test_one_fused_update_equals_the_reference_update():
    fast, ref = _model(perturb=True), _model(perturb=True)
    for a, b in zip(fast.policy.parameters(), ref.policy.parameters()):
        assert th.equal(a, b)
    state = th.random.get_rng_state(), np.random.get_state()
    fast.train()
    th.random.set_rng_state(state[0])
    np.random.set_state(state[1])
    # the reference: the same minibatches (the buffer's permutation), autograd's gradients, the same clipping
    ref.policy.set_training_mode(True)
    cost = list(ref.policy.cost_value_net.parameters())
    main = [p for p in ref.policy.parameters() if all(p is not c for c in cost)]
    ref_opt = th.optim.Adam(ref.policy.parameters(), lr=ref.learning_rate, eps=1e-5)
    for _ in range(ref.n_epochs):
        for batch in ref.rollout_buffer.get(ref.batch_size):
            with th.no_grad():
                _, log_prob, _ = ref.policy.evaluate_actions(batch.observations, batch.actions)
                log_ratio = log_prob - batch.old_log_prob
                if float(th.mean((th.exp(log_ratio) - 1) - log_ratio)) > 1.5 * ref.target_kl:
                    break
            ref_opt.zero_grad()
            _reference_loss(ref, batch).backward()
            nn.utils.clip_grad_norm_(main, ref.max_grad_norm)
            nn.utils.clip_grad_norm_(cost, ref.max_grad_norm)
            ref_opt.step()
    for (name, a), b in zip(fast.policy.named_parameters(), ref.policy.parameters()):
        assert float((a.detach() - b.detach()).abs().max()) <= 1e-5, name
    before = _model(perturb=True)
    assert fast._n_updates == 2 and max(float((a.detach() - b.detach()).abs().max())
                                          for a, b in zip(fast.policy.parameters(), before.policy.parameters())) > 1e-4


@needs_avx2
def test_the_rollout_forward_samples_sb3s_gaussian():
    model = _model()
    _perturb(model)
    obs = model._last_obs
    th.manual_seed(5)
    actions, values, log_probs = model._rollout_policy(obs)
    with th.no_grad():
        ref_values, ref_log_probs, _ = model.policy.evaluate_actions(th.as_tensor(obs), th.as_tensor(actions))
        mean = model.policy.get_distribution(th.as_tensor(obs)).distribution.mean
    assert np.allclose(values.numpy().ravel(), ref_values.numpy().ravel(), atol=1e-5)
    assert np.allclose(log_probs.numpy(), ref_log_probs.numpy(), atol=1e-4)
    noise = (actions - mean.numpy()) / np.exp(model.policy.log_std.detach().numpy())
    th.manual_seed(5)
    assert np.allclose(noise, th.randn(noise.shape).numpy(), atol=1e-4)


def test_the_separate_learner_is_kept_and_a_bad_choice_is_refused():
    with pytest.raises(ValueError, match="cost_critic_update must be 'fused'.*'separate'"):
        PPOLagrangian("MlpPolicy", make_vec_env("PointGoal1", 2, seed=0, layout_seed=0), cost_critic_update="both")
    model = _model(cost_critic_update="separate")
    model.train()
    assert "train/cost_critic_passes" in model.logger.name_to_value


def test_the_compatible_branch_trains_on_torch_with_the_same_loss(monkeypatch):
    monkeypatch.setenv(numerics.KERNELS_ENV, "compatible")
    model = _model()
    assert model._fused_layers() is None
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.train()
    after = list(model.policy.parameters())
    assert all(np.isfinite(p.detach().numpy()).all() for p in after)
    assert any(float((a - b).abs().max()) > 0 for a, b in zip(after, before))
    assert np.isfinite(model.logger.name_to_value["train/cost_value_loss"])


# --------------------------------------------------------------------------- the kernels themselves
@needs_avx2
def test_gemm_is_a_matrix_product_in_every_transpose():
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((37, 11), dtype=np.float32), rng.standard_normal((11, 23), dtype=np.float32)
    assert np.allclose(kernels.gemm(a, b), a @ b, atol=1e-5)
    assert np.allclose(kernels.gemm(a.T.copy(), b, trans_a=True), a @ b, atol=1e-5)
    assert np.allclose(kernels.gemm(a, b.T.copy(), trans_b=True), a @ b, atol=1e-5)
    assert np.allclose(kernels.gemm(a[:, 1:], b[1:]), a[:, 1:] @ b[1:], atol=1e-5)  # a non-contiguous view
    with pytest.raises(ValueError, match="inner dimensions differ"):
        kernels.gemm(a, a)
    assert kernels.openblas_core() == kernels.CORE


@needs_avx2
@pytest.mark.parametrize("act", [nn.Tanh, nn.ReLU])
def test_the_hand_written_backpropagation_equals_autograd(act):
    th.manual_seed(0)
    net = nn.Sequential(nn.Sequential(nn.Linear(7, 16), act(), nn.Linear(16, 16), act()), nn.Linear(16, 3))
    x = th.randn(50, 7)
    g = th.randn(50, 3)
    stack = kernels.DenseStack(kernels.mlp_layers(net))
    out, keep = kernels.train_forward(stack, x.numpy())
    assert np.allclose(out, net(x).detach().numpy(), atol=1e-5)
    assert np.allclose(stack.numpy(x.numpy()), out, atol=0)
    kernels.set_grads(stack, kernels.train_backward(stack, keep, g.numpy()))
    fast = [p.grad.clone() for p in net.parameters()]
    net.zero_grad()
    (net(x) * g).sum().backward()
    for a, p in zip(fast, net.parameters()):
        assert np.allclose(a.numpy(), p.grad.numpy(), atol=1e-4)


def test_a_layer_the_kernels_cannot_compute_is_named():
    assert not kernels.supported(nn.Sequential(nn.Linear(2, 2), nn.Sigmoid()))
    with pytest.raises(TypeError, match="not Sigmoid"):
        kernels.mlp_layers(nn.Sequential(nn.Linear(2, 2), nn.Sigmoid()))


@needs_avx2
def test_the_stack_follows_in_place_updates_and_notices_new_parameters():
    net = nn.Sequential(nn.Linear(3, 4), nn.Tanh(), nn.Linear(4, 1))
    stack = kernels.DenseStack(kernels.mlp_layers(net))
    x = np.ones((2, 3), dtype=np.float32)
    with th.no_grad():
        net[0].weight.add_(1.0)
    assert np.allclose(stack.numpy(x), net(th.from_numpy(x)).detach().numpy(), atol=1e-6)
    assert stack.is_current()
    net[0].weight = nn.Parameter(net[0].weight.detach().clone())
    assert not stack.is_current()


def test_a_saved_fused_agent_keeps_no_kernel_views_and_trains_on_after_loading(tmp_path):
    from stable_baselines3.common.save_util import load_from_zip_file

    model = _model()
    model.train()
    model.save(tmp_path / "m.zip")
    data, _, _ = load_from_zip_file(tmp_path / "m.zip")
    assert "_stacks" not in data
    loaded = PPOLagrangian.load(tmp_path / "m.zip", env=make_vec_env("PointGoal1", 4, seed=0, layout_seed=0))
    assert loaded.cost_critic_update == "fused"
    assert loaded.policy.optimizer.defaults.get("fused") is True
    obs = model._last_obs
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    loaded.learn(400)
    assert loaded.num_timesteps >= 400
