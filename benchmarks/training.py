"""Local-policy figures as one JSON object.

    python benchmarks/training.py                       # simulator throughput and ONNX single-state latency
    python benchmarks/training.py --full --seeds 1 2 3  # plus wall time from scratch to the >= 95 % model

Keys carry their units. ``batch_sim_env_steps_per_s`` steps ``--envs`` environments with uniform random
actions over 16 procedural worlds (auto-resets included). ``policy_inference_ms_per_state`` is the median
of single-state ``OnnxPolicy`` calls (1 intra-op thread) on the shipped model, or on an untrained export of
the same architecture when none is shipped. ``--full`` trains each seed with ``stop_at_target`` and
reports ``train_to_95pct_wall_s`` per seed (null where the budget ran out first); it needs torch.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from explorer.policy import state as contract  # noqa: E402
from explorer.train.batch_sim import Atlas, BatchSim, training_specs  # noqa: E402
from explorer.train.config import SimConfig  # noqa: E402


def bench_sim(n_envs: int, steps: int) -> dict[str, float]:
    cfg = SimConfig(n_envs=n_envs)
    atlas = Atlas(training_specs([900_000 + k for k in range(16)], cfg), cfg, seed=0)
    sim = BatchSim(atlas, cfg, seed=0)
    sim.reset()
    rng = np.random.default_rng(0)
    low, high = (0.0, -contract.W_MAX_RAD_S), (contract.V_MAX_M_S, contract.W_MAX_RAD_S)
    actions = [rng.uniform(low, high, size=(n_envs, 2)) for _ in range(steps)]
    for a in actions[:5]:
        sim.step(a)
    t = time.perf_counter()
    for a in actions:
        sim.step(a)
    dt = time.perf_counter() - t
    return {"batch_sim_env_steps_per_s": round(n_envs * steps / dt), "batch_sim_ms_per_batch_step": round(1e3 * dt / steps, 2)}


def bench_policy(model: Path | None) -> dict[str, object]:
    from explorer.policy.onnx_policy import OnnxPolicy

    source = "shipped"
    if model is None or not model.is_file():
        from explorer.train.export import export
        from explorer.train.td3 import Actor

        tmp = Path(tempfile.mkdtemp())
        export(Actor(), tmp)
        model, source = tmp / "td3_actor.onnx", "untrained export of the same architecture"
    pol = OnnxPolicy(model)
    s = np.random.default_rng(0).random(contract.STATE_DIM, dtype=np.float32)
    for _ in range(200):
        pol(s)
    samples = []
    for _ in range(20):
        t = time.perf_counter()
        for _ in range(200):
            pol(s)
        samples.append((time.perf_counter() - t) / 200)
    return {"policy_inference_ms_per_state": round(1e3 * statistics.median(samples), 4), "policy_model": source}


def bench_full(seeds: list[int], minutes: float) -> dict[str, object]:
    from explorer.train.config import TrainConfig
    from explorer.train.td3 import train

    out: dict[str, object] = {}
    for seed in seeds:
        cfg = TrainConfig(
            seed=seed, total_env_steps=10**9, time_budget_s=minutes * 60, stop_at_target=True, out_dir="runs/bench"
        )
        res = train(cfg, progress=False)
        out[str(seed)] = res.time_to_target_s
    return {"train_to_95pct_wall_s": out, "train_budget_s": minutes * 60}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=512, help="environments per batch step")
    ap.add_argument("--steps", type=int, default=40, help="timed batch steps")
    ap.add_argument("--model", type=Path, default=Path("models/td3_actor.onnx"))
    ap.add_argument("--full", action="store_true", help="also train to >= 95 %% success per seed")
    ap.add_argument("--seeds", type=int, nargs="*", default=[1, 2, 3])
    ap.add_argument("--minutes", type=float, default=30.0, help="budget per seed for --full")
    args = ap.parse_args()
    result: dict[str, object] = {"n_envs": args.envs, "beams_per_scan": 181}
    result.update(bench_sim(args.envs, args.steps))
    result.update(bench_policy(args.model))
    if args.full:
        result.update(bench_full(args.seeds, args.minutes))
    result.update(cpu_count=os.cpu_count(), load_avg_1min=round(os.getloadavg()[0], 2), python=platform.python_version())
    print(json.dumps(result))


if __name__ == "__main__":
    main()
