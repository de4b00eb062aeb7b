"""TD3 pieces: per-dimension target smoothing bounds, actor scaling, replay ring."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from explorer.train.config import TD3Config  # noqa: E402
from explorer.train.td3 import TD3, Actor, Critic, ReplayBuffer, smoothed_target_action  # noqa: E402


def saturated_actor(sign0: float, sign1: float) -> Actor:
    actor = Actor(hidden=(8,))
    with torch.no_grad():
        for p in actor.parameters():
            p.zero_()
        actor.net[-1].bias.copy_(torch.tensor([20.0 * sign0, 20.0 * sign1]))
    return actor


def test_actor_scaling_is_eq3() -> None:
    s = torch.zeros(1, 25)
    np.testing.assert_allclose(saturated_actor(1, 1)(s).detach().numpy()[0], [0.5, 1.0], atol=1e-6)
    np.testing.assert_allclose(saturated_actor(-1, -1)(s).detach().numpy()[0], [0.0, -1.0], atol=1e-6)
    mid = Actor(hidden=(8,))
    with torch.no_grad():
        for p in mid.parameters():
            p.zero_()
    np.testing.assert_allclose(mid(s).detach().numpy()[0], [0.25, 0.0], atol=1e-7)  # (0 + 1) / 4, 0
    assert {"action_scale", "action_bias", "action_low", "action_high"} <= set(dict(mid.named_buffers()))


@pytest.mark.parametrize("signs", [(1, 1), (-1, -1), (1, -1), (-1, 1)])
def test_target_smoothing_respects_each_dimension(signs) -> None:
    actor = saturated_actor(*signs)
    g = torch.Generator().manual_seed(0)
    s = torch.zeros(4096, 25)
    a = smoothed_target_action(actor, s, policy_noise=5.0, noise_clip=5.0, generator=g).numpy()
    assert a[:, 0].min() >= 0.0 and a[:, 0].max() <= 0.5
    assert a[:, 1].min() >= -1.0 and a[:, 1].max() <= 1.0
    # w is not squeezed into v's range (the CleanRL single-bound clamp would give [0, 0.5])
    centred = Actor(hidden=(8,))
    with torch.no_grad():
        for p in centred.parameters():
            p.zero_()
    b = smoothed_target_action(centred, s, policy_noise=5.0, noise_clip=5.0, generator=g).numpy()
    assert b[:, 1].min() == pytest.approx(-1.0) and b[:, 1].max() == pytest.approx(1.0)
    assert b[:, 0].min() == pytest.approx(0.0) and b[:, 0].max() == pytest.approx(0.5)


def test_target_noise_is_clipped_per_dimension() -> None:
    centred = Actor(hidden=(8,))
    with torch.no_grad():
        for p in centred.parameters():
            p.zero_()
    g = torch.Generator().manual_seed(1)
    a = smoothed_target_action(centred, torch.zeros(20000, 25), 0.2, 0.5, g).numpy()
    # half ranges: v 0.25 m/s, w 1 rad/s -> clip at +-0.125 and +-0.5 around (0.25, 0)
    assert np.abs(a[:, 0] - 0.25).max() <= 0.125 + 1e-6 and np.abs(a[:, 1]).max() <= 0.5 + 1e-6
    assert a[:, 0].std() == pytest.approx(0.2 * 0.25, rel=0.1) and a[:, 1].std() == pytest.approx(0.2, rel=0.1)


def test_replay_ring_wraps() -> None:
    buf = ReplayBuffer(10, seed=0)
    for k in range(3):
        n = 4
        obs = np.full((n, 25), k, dtype=np.float32)
        buf.add(obs, np.zeros((n, 2)), np.full(n, k), obs + 1, np.zeros(n))
    assert buf.size == 10 and buf.pos == 2
    assert buf.rew[0] == 2 and buf.rew[2] == 0  # oldest overwritten first
    o, a, r, o2, d = buf.sample(32)
    assert o.shape == (32, 25) and a.shape == (32, 2) and r.shape == (32,)


def test_update_runs_and_moves_critic() -> None:
    agent = TD3(TD3Config(hidden=(32, 32), batch_size=16), seed=0)
    buf = ReplayBuffer(100, seed=0)
    rng = np.random.default_rng(0)
    buf.add(rng.random((64, 25), dtype=np.float32), rng.random((64, 2)), rng.random(64), rng.random((64, 25), dtype=np.float32), np.zeros(64))
    before = [p.clone() for p in agent.critic.parameters()]
    for _ in range(4):
        agent.update(buf.sample(16))
    assert any(not torch.equal(a, b) for a, b in zip(before, agent.critic.parameters()))
    acts = agent.act(rng.random((5, 25), dtype=np.float32), noise=3.0, rng=rng)
    assert (acts[:, 0] >= 0).all() and (acts[:, 0] <= 0.5).all() and (np.abs(acts[:, 1]) <= 1).all()
    q1, q2 = Critic(hidden=(8,))(torch.zeros(3, 25), torch.zeros(3, 2))
    assert q1.shape == (3,) and q2.shape == (3,)
