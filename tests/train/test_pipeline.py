"""ONNX export parity with torch, and a smoke run of the whole pipeline: train briefly, export, load with
onnxruntime through OnnxPolicy, evaluate a few episodes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnx")

from explorer.policy import state as sc  # noqa: E402
from explorer.policy.onnx_policy import OnnxPolicy  # noqa: E402
from explorer.train import config as configs  # noqa: E402
from explorer.train.batch_sim import Atlas, procedural_world  # noqa: E402
from explorer.train.evaluate import run_episodes  # noqa: E402
from explorer.train.export import PARITY_TOL, export, random_states, sha256_of  # noqa: E402
from explorer.train.td3 import Actor, load_actor, train  # noqa: E402


def test_onnx_matches_torch_on_1000_states(tmp_path: Path) -> None:
    torch.manual_seed(0)
    actor = Actor(hidden=(64, 64))
    with torch.no_grad():  # make the output layer matter (its default init is tiny)
        actor.net[-1].weight.normal_(0, 0.5)
    card = export(actor, tmp_path, seed=0)
    assert card["parity_max_abs_diff"] <= PARITY_TOL
    assert card["sha256"] == sha256_of(tmp_path / "td3_actor.onnx")
    pol = OnnxPolicy(tmp_path / "td3_actor.onnx")
    s = random_states(1000, seed=3)
    with torch.no_grad():
        want = actor(torch.from_numpy(s)).numpy()
    assert np.abs(pol(s) - want).max() <= PARITY_TOL
    assert np.ptp(want[:, 1]) > 0.1  # not a trivially constant actor
    import onnx

    model = onnx.load(str(tmp_path / "td3_actor.onnx"))
    assert model.opset_import[0].version >= 17


def test_smoke_train_export_evaluate(tmp_path: Path) -> None:
    sim = configs.SimConfig(n_envs=32, world_size_m=(5.0, 6.0, 5.0, 6.0), pairs_per_world=64, max_steps=120)
    cfg = configs.TrainConfig(
        seed=3,
        total_env_steps=32 * 250,
        time_budget_s=40.0,
        learning_starts=32 * 50,
        updates_per_step=1,
        n_train_worlds=2,
        n_val_worlds=1,
        val_episodes=16,
        eval_every_steps=0,
        eval_every_s=1e9,  # one validation, at the end
        sim=sim,
        td3=configs.TD3Config(hidden=(32, 32), batch_size=64, buffer_size=20_000),
    )
    result = train(cfg, tmp_path / "run", progress=False)
    assert result.env_steps == 32 * 250 and result.updates > 0
    assert (tmp_path / "run" / "last.pt").exists() and (tmp_path / "run" / "config.json").exists()
    assert configs.from_dict(json.loads((tmp_path / "run" / "config.json").read_text())) == cfg
    actor, meta = load_actor(tmp_path / "run" / "last.pt")
    card = export(actor, tmp_path / "models", training=meta["config"], seed=cfg.seed)
    assert card["state_dim"] == sc.STATE_DIM and card["training"]["seed"] == 3
    policy = OnnxPolicy(tmp_path / "models" / "td3_actor.onnx")
    atlas = Atlas([procedural_world(configs.EVAL_SEED_BASE, sim)], sim, seed=0)
    res = run_episodes(policy, atlas, sim, 8, seed=0)
    assert res.episodes == 8 and res.success + res.collision + res.timeout == 8


def test_training_is_deterministic_for_a_seed(tmp_path: Path) -> None:
    sim = configs.SimConfig(n_envs=16, world_size_m=(5.0, 6.0, 5.0, 6.0), pairs_per_world=32, max_steps=60)
    cfg = configs.TrainConfig(
        seed=5,
        total_env_steps=16 * 60,
        learning_starts=16 * 20,
        updates_per_step=1,
        n_train_worlds=1,
        n_val_worlds=1,
        val_episodes=4,
        sim=sim,
        td3=configs.TD3Config(hidden=(16, 16), batch_size=32, buffer_size=5_000),
    )
    a = train(cfg, tmp_path / "a", progress=False)
    b = train(cfg, tmp_path / "b", progress=False)
    wa = torch.load(a.run_dir / "last.pt", weights_only=False)["agent"]["actor"]
    wb = torch.load(b.run_dir / "last.pt", weights_only=False)["agent"]["actor"]
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
