"""Deterministic evaluation of a policy over fixed episode counts, without torch.

Used by validation during training (torch actor) and by ``p3dx-eval`` (ONNX policy through
:mod:`explorer.policy.onnx_policy`): a policy is any function ``(N, STATE_DIM) states -> (N, 2) (v, w)``.

Each environment is pinned to one world and counts only its first ``k`` episodes, so short episodes are
not over-represented (counting the first N finishers of a batch would favour quick successes).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from explorer.train.batch_sim import Atlas, BatchSim, WorldSpec, map_world, procedural_world
from explorer.train.config import EVAL_SEED_BASE, SimConfig

Policy = Callable[[np.ndarray], np.ndarray]


@dataclass
class EvalResult:
    """Outcome counts of an evaluation."""

    episodes: int = 0
    success: int = 0
    collision: int = 0
    timeout: int = 0
    collision_person: int = 0
    mean_success_steps: float = float("nan")
    per_world: dict[str, dict[str, int]] = field(default_factory=dict)

    @property
    def success_rate(self) -> float:
        return self.success / max(self.episodes, 1)

    @property
    def collision_rate(self) -> float:
        return self.collision / max(self.episodes, 1)

    @property
    def timeout_rate(self) -> float:
        return self.timeout / max(self.episodes, 1)

    def as_dict(self) -> dict[str, object]:
        d = dataclasses.asdict(self)
        d.update(success_rate=self.success_rate, collision_rate=self.collision_rate, timeout_rate=self.timeout_rate)
        return d

    def line(self) -> str:
        return (
            f"{self.episodes} episodes: success {100 * self.success_rate:.1f} %, "
            f"collision {100 * self.collision_rate:.1f} %, timeout {100 * self.timeout_rate:.1f} %"
        )


def run_episodes(policy: Policy, atlas: Atlas, config: SimConfig, n_episodes: int, seed: int) -> EvalResult:
    """Run ``n_episodes`` deterministic episodes spread evenly over the atlas's worlds."""
    per_env = max(1, math.ceil(n_episodes / max(config.n_envs, 1)))
    n_envs = math.ceil(n_episodes / per_env)
    cfg = dataclasses.replace(config, n_envs=n_envs)
    worlds = np.arange(n_envs) % len(atlas.names)
    sim = BatchSim(atlas, cfg, seed=seed, worlds=worlds)
    obs = sim.reset()
    quota = np.full(n_envs, per_env)
    quota[: n_envs * per_env - n_episodes] -= 1  # exactly n_episodes in total
    counted = np.zeros(n_envs, dtype=np.int64)
    result = EvalResult()
    steps_ok: list[int] = []
    for name in atlas.names:
        result.per_world.setdefault(name, {"episodes": 0, "success": 0, "collision": 0, "timeout": 0})
    while (counted < quota).any():
        obs, _, term, trunc, info = sim.step(policy(obs))
        ended = (term | trunc) & (counted < quota)
        for i in np.flatnonzero(ended):
            kind = "success" if info["success"][i] else "collision" if info["collision"][i] else "timeout"
            setattr(result, kind, getattr(result, kind) + 1)
            w = result.per_world[atlas.names[int(info["world"][i])]]
            w["episodes"] += 1
            w[kind] += 1
            if kind == "collision" and info["collision_person"][i]:
                result.collision_person += 1
            if kind == "success":
                steps_ok.append(int(info["episode_steps"][i]))
        counted += ended
    result.episodes = int(counted.sum())
    if steps_ok:
        result.mean_success_steps = float(np.mean(steps_ok))
    return result


def eval_specs(config: SimConfig, n_procedural: int, map_dir: str | Path | None, seed: int) -> list[WorldSpec]:
    """Worlds never trained on: procedural seeds from ``EVAL_SEED_BASE`` up, plus every map in ``map_dir``."""
    specs = [procedural_world(EVAL_SEED_BASE + k, config) for k in range(n_procedural)]
    if map_dir is not None and Path(map_dir).is_dir():
        for k, yaml_path in enumerate(sorted(Path(map_dir).glob("*.yaml"))):
            specs.append(map_world(yaml_path, n_people=config.n_people_max, seed=seed + k))
    return specs
