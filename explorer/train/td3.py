"""TD3 (Fujimoto, van Hoof & Meger 2018) for the local policy, in the read-top-to-bottom shape of CleanRL's
``td3_continuous_action.py`` but importable and unit-testable.

Differences from CleanRL that matter here:

* the action space is asymmetric, v in [0, v_max] and w in [-w_max, w_max]; target policy smoothing and
  exploration clamp **each dimension to its own bounds** (:func:`smoothed_target_action`), and noise scales
  with each dimension's half range;
* the actor outputs physical (v, w) with the scaling of eq. (3) held in registered buffers, so the exported
  ONNX graph maps state -> (v, w) with nothing left for the runtime to get wrong;
* the critics are ordinary MLPs on the concatenated (state, normalised action), unlike the reference repos'
  critic whose middle layer never trains (gdae-method-facts.md, pitfall 17);
* the simulator is a batch of environments: each loop step adds ``n_envs`` transitions and makes
  ``updates_per_step`` gradient steps.
"""

from __future__ import annotations

import csv
import json
import logging
import sys
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from explorer.policy import state as contract
from explorer.train import config as configs
from explorer.train.batch_sim import Atlas, BatchSim, training_specs
from explorer.train.config import TD3Config, TrainConfig
from explorer.train.evaluate import EvalResult, run_episodes

log = logging.getLogger(__name__)

#: Action bounds (v m/s, w rad/s), from the state contract.
ACTION_LOW = (0.0, -contract.W_MAX_RAD_S)
ACTION_HIGH = (contract.V_MAX_M_S, contract.W_MAX_RAD_S)


def mlp(sizes: list[int]) -> nn.Sequential:
    """Linear layers with ReLU between them; Kaiming-uniform weights (as the IR-SIM TD3), zero biases."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        lin = nn.Linear(sizes[i], sizes[i + 1])
        nn.init.kaiming_uniform_(lin.weight, nonlinearity="relu")
        nn.init.zeros_(lin.bias)
        layers.append(lin)
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Deterministic policy: state -> physical (v, w), bounded by tanh and the scale buffers."""

    def __init__(self, state_dim: int = contract.STATE_DIM, hidden: tuple[int, ...] = (256, 256)) -> None:
        super().__init__()
        self.net = mlp([state_dim, *hidden, 2])
        last = self.net[-1]
        assert isinstance(last, nn.Linear)
        nn.init.uniform_(last.weight, -3e-3, 3e-3)
        low, high = torch.tensor(ACTION_LOW), torch.tensor(ACTION_HIGH)
        self.register_buffer("action_low", low)
        self.register_buffer("action_high", high)
        #: v = (a0 + 1) / 2 * v_max, w = a1 * w_max: eq. (3) with v_max 0.5 m/s, w_max 1 rad/s
        self.register_buffer("action_scale", (high - low) / 2)
        self.register_buffer("action_bias", (high + low) / 2)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(state)) * self.action_scale + self.action_bias


class Critic(nn.Module):
    """Twin Q networks on concat(state, action normalised to [-1, 1])."""

    def __init__(self, state_dim: int = contract.STATE_DIM, hidden: tuple[int, ...] = (256, 256)) -> None:
        super().__init__()
        self.q1 = mlp([state_dim + 2, *hidden, 1])
        self.q2 = mlp([state_dim + 2, *hidden, 1])
        low, high = torch.tensor(ACTION_LOW), torch.tensor(ACTION_HIGH)
        self.register_buffer("action_scale", (high - low) / 2)
        self.register_buffer("action_bias", (high + low) / 2)

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([state, (action - self.action_bias) / self.action_scale], dim=-1)
        return self.q1(x).squeeze(-1), self.q2(x).squeeze(-1)


def smoothed_target_action(
    actor_target: Actor, next_state: torch.Tensor, policy_noise: float, noise_clip: float, generator: torch.Generator | None = None
) -> torch.Tensor:
    """TD3 target policy smoothing with per-dimension noise scale and per-dimension clamping.

    Noise is N(0, (policy_noise * half_range_d)^2) clipped to +-noise_clip * half_range_d for each action
    dimension d, and the result is clamped to [low_d, high_d] (not to one shared bound).
    """
    with torch.no_grad():
        action = actor_target(next_state)
        scale = actor_target.action_scale
        noise = torch.randn(action.shape, generator=generator, dtype=action.dtype) * policy_noise * scale
        noise = torch.maximum(torch.minimum(noise, noise_clip * scale), -noise_clip * scale)
        return torch.maximum(torch.minimum(action + noise, actor_target.action_high), actor_target.action_low)


class ReplayBuffer:
    """FIFO ring of transitions in preallocated numpy arrays."""

    def __init__(self, capacity: int, state_dim: int = contract.STATE_DIM, seed: int = 0) -> None:
        self.capacity = capacity
        self.obs = np.zeros((capacity, state_dim), dtype=np.float32)
        self.next_obs = np.zeros((capacity, state_dim), dtype=np.float32)
        self.act = np.zeros((capacity, 2), dtype=np.float32)
        self.rew = np.zeros(capacity, dtype=np.float32)
        self.done = np.zeros(capacity, dtype=np.float32)
        self.pos = 0
        self.size = 0
        self.rng = np.random.default_rng([seed, 53])

    def add(self, obs: np.ndarray, act: np.ndarray, rew: np.ndarray, next_obs: np.ndarray, done: np.ndarray) -> None:
        """Append a batch of transitions; ``done`` marks terminations only (timeouts bootstrap)."""
        n = len(obs)
        idx = (self.pos + np.arange(n)) % self.capacity
        self.obs[idx], self.act[idx], self.rew[idx] = obs, act, rew
        self.next_obs[idx], self.done[idx] = next_obs, done
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch: int) -> tuple[torch.Tensor, ...]:
        i = self.rng.integers(self.size, size=batch)
        return tuple(torch.from_numpy(a[i]) for a in (self.obs, self.act, self.rew, self.next_obs, self.done))


class TD3:
    """Actor, twin critics, their targets and optimisers, and one :meth:`update`."""

    def __init__(self, cfg: TD3Config, seed: int = 0) -> None:
        self.cfg = cfg
        torch.manual_seed(seed)
        self.actor = Actor(hidden=cfg.hidden)
        self.actor_target = Actor(hidden=cfg.hidden)
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic = Critic(hidden=cfg.hidden)
        self.critic_target = Critic(hidden=cfg.hidden)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr)
        self.generator = torch.Generator().manual_seed(seed)
        self.updates = 0
        self.last: dict[str, float] = {"critic_loss": float("nan"), "actor_loss": float("nan"), "q": float("nan")}

    def act(self, obs: np.ndarray, noise: float = 0.0, rng: np.random.Generator | None = None) -> np.ndarray:
        """Actions (N, 2) for states (N, STATE_DIM); Gaussian noise (fraction of half range) then per-dim clip."""
        with torch.no_grad():
            a = self.actor(torch.from_numpy(np.asarray(obs, dtype=np.float32))).numpy().astype(np.float64)
        if noise > 0:
            rng = rng or np.random.default_rng()
            scale = self.actor.action_scale.numpy()
            a = a + rng.normal(0.0, 1.0, a.shape) * noise * scale
        return np.clip(a, ACTION_LOW, ACTION_HIGH)

    def update(self, batch: tuple[torch.Tensor, ...]) -> None:
        cfg = self.cfg
        obs, act, rew, next_obs, done = batch
        next_act = smoothed_target_action(self.actor_target, next_obs, cfg.policy_noise, cfg.noise_clip, self.generator)
        with torch.no_grad():
            tq1, tq2 = self.critic_target(next_obs, next_act)
            target = rew + cfg.gamma * (1.0 - done) * torch.minimum(tq1, tq2)
        q1, q2 = self.critic(obs, act)
        critic_loss = F.mse_loss(q1, target) + F.mse_loss(q2, target)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        self.updates += 1
        self.last["critic_loss"] = critic_loss.item()
        self.last["q"] = q1.detach().mean().item()
        if self.updates % cfg.policy_delay == 0:
            actor_loss = -self.critic(obs, self.actor(obs))[0].mean()
            self.actor_opt.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor_opt.step()
            self.last["actor_loss"] = actor_loss.item()
            with torch.no_grad():
                for net, tgt in ((self.actor, self.actor_target), (self.critic, self.critic_target)):
                    for p, tp in zip(net.parameters(), tgt.parameters()):
                        tp.lerp_(p, cfg.tau)

    def state_dict(self) -> dict[str, Any]:
        return {
            "actor": self.actor.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "updates": self.updates,
        }

    def load_state_dict(self, d: dict[str, Any]) -> None:
        for name in ("actor", "actor_target", "critic", "critic_target", "actor_opt", "critic_opt"):
            getattr(self, name).load_state_dict(d[name])
        self.updates = int(d["updates"])


def guide_actions(obs: np.ndarray) -> np.ndarray:
    """A hand-coded controller on the state alone (IR-SIM's HCM idea), used only to pre-fill the replay buffer.

    Turns toward the waypoint, drives when roughly facing it, slows down for whatever is ahead and turns
    toward the freer side when something is close. It succeeds often enough to show the critic what reaching
    a waypoint is worth; the learned policy does not imitate it.
    """
    k = contract.N_SECTORS
    bearing = np.arctan2(obs[:, k + 2], obs[:, k + 1])
    ranges = obs[:, :k] * contract.MAX_RANGE_M
    front = ranges[:, 7:13].min(axis=1)
    right, left = ranges[:, : k // 2].min(axis=1), ranges[:, k // 2 :].min(axis=1)
    w = np.clip(1.5 * bearing, -1.0, 1.0)
    w = np.where(front < 0.7, np.where(left > right, 1.0, -1.0), w)
    v = contract.V_MAX_M_S * np.clip(np.cos(bearing), 0.0, 1.0) ** 2 * np.clip((front - 0.45) / 1.0, 0.0, 1.0)
    return np.c_[v, w]


def load_actor(checkpoint: str | Path) -> tuple[Actor, dict[str, Any]]:
    """The deterministic actor and the run's metadata (config, seed, validation) from a checkpoint file."""
    d = torch.load(checkpoint, map_location="cpu", weights_only=False)
    cfg = configs.from_dict(d["config"])
    actor = Actor(hidden=cfg.td3.hidden)
    actor.load_state_dict(d["agent"]["actor"])
    actor.eval()
    return actor, d


@dataclass
class TrainResult:
    """What :func:`train` hands back."""

    run_dir: Path
    best_checkpoint: Path
    best_validation: dict[str, Any]
    time_to_target_s: float | None
    wall_s: float
    env_steps: int
    updates: int


def _torch_policy(actor: Actor):
    def policy(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return actor(torch.from_numpy(np.asarray(obs, dtype=np.float32))).numpy()

    return policy


def train(cfg: TrainConfig, run_dir: str | Path | None = None, progress: bool = True) -> TrainResult:
    """Train from scratch; writes config.json, curves.csv/png, best.pt and last.pt into the run directory."""
    t_start = time.monotonic()
    torch.set_num_threads(cfg.torch_threads)
    rng = np.random.default_rng([cfg.seed, 7])
    run = Path(run_dir) if run_dir is not None else Path(cfg.out_dir) / f"td3_seed{cfg.seed}_{int(time.time())}"
    run.mkdir(parents=True, exist_ok=True)
    (run / "config.json").write_text(configs.dumps(cfg))

    # TRY NOT TO MODIFY: worlds (training and validation seeds are disjoint from each other and from p3dx-eval)
    train_seeds = [cfg.seed * 100_000 + k for k in range(cfg.n_train_worlds)]
    val_seeds = [configs.VAL_SEED_BASE + cfg.seed * 1000 + k for k in range(cfg.n_val_worlds)]
    atlas = Atlas(training_specs(train_seeds, cfg.sim), cfg.sim, seed=cfg.seed)
    val_atlas = Atlas(training_specs(val_seeds, cfg.sim), cfg.sim, seed=cfg.seed + 1)
    sim = BatchSim(atlas, cfg.sim, cfg.reward, seed=cfg.seed)
    agent = TD3(cfg.td3, seed=cfg.seed)
    buffer = ReplayBuffer(cfg.td3.buffer_size, seed=cfg.seed)
    log.info("worlds built in %.1f s", time.monotonic() - t_start)

    outcomes: deque[int] = deque(maxlen=1000)  # 0 success, 1 collision, 2 timeout
    curves: list[dict[str, Any]] = []
    best_score, best_val = -np.inf, {}
    time_to_target: float | None = None
    last_eval = time.monotonic()
    env_steps = 0
    obs = sim.reset()
    bar = _progress_bar(cfg.total_env_steps, progress)

    def validate() -> EvalResult:
        agent.actor.eval()
        res = run_episodes(_torch_policy(agent.actor), val_atlas, cfg.sim, cfg.val_episodes, seed=cfg.seed + 99)
        agent.actor.train()
        return res

    while env_steps < cfg.total_env_steps:
        # ALGO LOGIC: act, step, store
        if env_steps < cfg.learning_starts:
            # warm-up: uniform random actions in some envs, the noisy hand-coded guide in the others
            actions = rng.uniform(ACTION_LOW, ACTION_HIGH, size=(sim.n, 2))
            guided = np.arange(sim.n) < int(round(cfg.guide_fraction * sim.n))
            noisy = guide_actions(obs) + rng.normal(0.0, 0.2, (sim.n, 2)) * (np.array(ACTION_HIGH) - ACTION_LOW) / 2
            actions[guided] = np.clip(noisy, ACTION_LOW, ACTION_HIGH)[guided]
        else:
            frac = min(1.0, env_steps / max(cfg.td3.noise_decay_steps, 1))
            sigma = cfg.td3.exploration_noise + frac * (cfg.td3.exploration_noise_final - cfg.td3.exploration_noise)
            actions = agent.act(obs, sigma, rng)
        next_obs, reward, term, trunc, info = sim.step(actions)
        buffer.add(obs, actions, reward, info["final_obs"], term.astype(np.float32))
        obs = next_obs
        env_steps += sim.n
        for i in np.flatnonzero(term | trunc):
            outcomes.append(0 if info["success"][i] else 1 if info["collision"][i] else 2)

        # ALGO LOGIC: learn
        if env_steps >= cfg.learning_starts:
            for _ in range(cfg.updates_per_step):
                agent.update(buffer.sample(cfg.td3.batch_size))

        # TRY NOT TO MODIFY: progress, validation, checkpoints
        bar.update(sim.n)
        if outcomes and bar.n % (sim.n * 50) == 0:
            o = np.bincount(np.fromiter(outcomes, dtype=np.int64), minlength=3) / len(outcomes)
            bar.set_postfix(succ=f"{o[0]:.2f}", coll=f"{o[1]:.2f}", q=f"{agent.last['q']:.1f}", upd=agent.updates)
        elapsed = time.monotonic() - t_start
        over = elapsed >= cfg.time_budget_s
        if cfg.eval_every_steps > 0:
            due = env_steps // cfg.eval_every_steps > (env_steps - sim.n) // cfg.eval_every_steps
        else:
            due = time.monotonic() - last_eval >= cfg.eval_every_s
        final = over or env_steps >= cfg.total_env_steps
        if env_steps >= cfg.learning_starts and (due or final):
            res = validate()
            last_eval = time.monotonic()
            o = np.bincount(np.fromiter(outcomes, dtype=np.int64), minlength=3) / max(len(outcomes), 1)
            row = {
                "wall_s": round(time.monotonic() - t_start, 1),
                "env_steps": env_steps,
                "updates": agent.updates,
                "train_success": round(float(o[0]), 4),
                "train_collision": round(float(o[1]), 4),
                "val_success": res.success_rate,
                "val_collision": res.collision_rate,
                "val_timeout": res.timeout_rate,
                "critic_loss": agent.last["critic_loss"],
                "actor_loss": agent.last["actor_loss"],
                "q_mean": agent.last["q"],
            }
            curves.append(row)
            _write_curves(run, curves)
            line = f"[{row['wall_s']:7.1f} s] steps {env_steps} updates {agent.updates}: validation {res.line()}"
            if progress:
                bar.write(line, file=sys.stderr)
            else:
                log.info(line)
            score = res.success_rate - 2 * res.collision_rate
            meta = {"config": configs.to_dict(cfg), "env_steps": env_steps, "wall_s": row["wall_s"]}
            if score > best_score:
                best_score, best_val = score, {**res.as_dict(), "env_steps": env_steps, "wall_s": row["wall_s"]}
                torch.save({**meta, "agent": agent.state_dict(), "validation": best_val}, run / "best.pt")
            hit = res.success_rate >= cfg.target_success and res.collision_rate <= cfg.target_collision
            if hit and time_to_target is None:
                time_to_target = row["wall_s"]
                torch.save({**meta, "agent": agent.state_dict(), "validation": res.as_dict()}, run / "target.pt")
            if hit and cfg.stop_at_target:
                break
        if over:
            break
    bar.close()
    torch.save({"config": configs.to_dict(cfg), "agent": agent.state_dict(), "env_steps": env_steps}, run / "last.pt")
    wall = time.monotonic() - t_start
    summary = {
        "seed": cfg.seed,
        "wall_s": wall,
        "env_steps": env_steps,
        "updates": agent.updates,
        "time_to_target_s": time_to_target,
        "best_validation": best_val,
    }
    (run / "summary.json").write_text(json.dumps(summary, indent=2))
    return TrainResult(run, run / "best.pt", best_val, time_to_target, wall, env_steps, agent.updates)


class _PlainBar:
    """Stand-in for tqdm when it is not installed: a line to stderr every 10 s."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.n, self.total, self.enabled = 0, total, enabled
        self.postfix: dict[str, Any] = {}
        self._last = self._t0 = time.monotonic()

    def update(self, k: int) -> None:
        self.n += k
        now = time.monotonic()
        if self.enabled and now - self._last >= 10.0:
            self._last = now
            extra = " ".join(f"{k}={v}" for k, v in self.postfix.items())
            print(f"{self.n}/{self.total} steps, {self.n / (now - self._t0):.0f} step/s {extra}", file=sys.stderr)

    def set_postfix(self, **kw: Any) -> None:
        self.postfix = kw

    def write(self, line: str, file: Any = None) -> None:
        if self.enabled:
            print(line, file=sys.stderr)

    def close(self) -> None:
        pass


def _progress_bar(total: int, enabled: bool) -> Any:
    """tqdm (the ``train`` dependency) when installed, else :class:`_PlainBar`."""
    try:
        from tqdm import tqdm
    except ImportError:
        return _PlainBar(total, enabled)
    return tqdm(total=total, unit="step", unit_scale=True, disable=not enabled, smoothing=0.05, mininterval=10.0)


def _write_curves(run: Path, rows: list[dict[str, Any]]) -> None:
    """curves.csv and curves.png (validation success/collision and training success vs wall time)."""
    with open(run / "curves.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # plotting is optional (dev extra)
        return
    t = [r["wall_s"] / 60 for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(t, [r["val_success"] for r in rows], "g-o", ms=3, label="validation success")
    ax.plot(t, [r["val_collision"] for r in rows], "r-o", ms=3, label="validation collision")
    ax.plot(t, [r["train_success"] for r in rows], "g--", alpha=0.5, label="training success (noisy policy)")
    ax.axhline(0.95, color="k", lw=0.5, ls=":")
    ax.set_xlabel("wall time (min)")
    ax.set_ylabel("rate")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(loc="center right")
    fig.tight_layout()
    fig.savefig(run / "curves.png", dpi=100)
    plt.close(fig)
