"""``p3dx-train`` (train TD3 from scratch and export the shipped model) and ``p3dx-eval`` (evaluate an ONNX
policy in worlds never trained on).

``p3dx-train`` with no options reproduces the shipped model: the defaults are its configuration and the
seed recorded in ``models/td3_actor.json``. ``p3dx-eval`` drives the ONNX policy through
:class:`explorer.policy.onnx_policy.OnnxPolicy` and the same state function the simulator uses.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from pathlib import Path

import typer

from p3dx_driver.cli_support import one_line_errors, run_app, setup_logging

log = logging.getLogger(__name__)

#: Where the shipped model lives.
MODELS_DIR = Path("models")
#: Procedural evaluation worlds (seeds from config.EVAL_SEED_BASE, disjoint from training and validation).
EVAL_PROCEDURAL_WORLDS = 16


def _default_map_dir() -> Path | None:
    """The bundled dev map worlds (:data:`p3dx_driver.sim.world_spec.BUNDLED_WORLDS`)."""
    from p3dx_driver.sim.world_spec import BUNDLED_WORLDS

    return BUNDLED_WORLDS if any(BUNDLED_WORLDS.glob("*.yaml")) else None


def _portable(path: Path) -> str:
    """``path`` as the card records it: relative to the installed package root when it lies inside it
    (the bundled worlds), so a card names no machine's absolute path."""
    root = Path(__file__).resolve().parents[2]
    try:
        return str(path.resolve().relative_to(root))
    except ValueError:
        return str(path)


def evaluate_onnx(
    model: Path, episodes: int, seed: int, map_dir: Path | None, n_procedural: int = EVAL_PROCEDURAL_WORLDS, n_envs: int = 128
) -> dict[str, object]:
    """Evaluate an ONNX model over ``episodes`` episodes spread evenly over unseen worlds."""
    from explorer.policy.onnx_policy import OnnxPolicy
    from explorer.train.batch_sim import Atlas
    from explorer.train.config import EVAL_SEED_BASE, SimConfig, from_dict
    from explorer.train.evaluate import eval_specs, run_episodes

    policy = OnnxPolicy(model)
    sim_cfg = SimConfig(n_envs=n_envs)
    if "training" in policy.card and "sim" in policy.card["training"]:
        sim_cfg = dataclasses.replace(from_dict(policy.card["training"]).sim, n_envs=n_envs)
    specs = eval_specs(sim_cfg, n_procedural, map_dir, seed)
    atlas = Atlas(specs, sim_cfg, seed=seed)
    t0 = time.monotonic()
    result = run_episodes(policy, atlas, sim_cfg, episodes, seed=seed)
    out = result.as_dict()
    out.update(
        worlds=atlas.names,
        seed=seed,
        procedural_seed_base=EVAL_SEED_BASE,
        map_dir=_portable(map_dir) if map_dir else None,
        wall_s=round(time.monotonic() - t0, 1),
    )
    return out


train_app = typer.Typer(add_completion=False, help="Train the TD3 local policy from scratch and export it to models/.")


@train_app.command()
def train_cmd(
    seed: int = typer.Option(1, help="Run seed (numpy, torch, worlds); 1 is the shipped model's (see its card)."),
    env_steps: int = typer.Option(5_000_000, help="Environment steps to train for."),
    minutes: float = typer.Option(30.0, help="Wall-time limit in minutes (the training bar: a run converges within 30 min on 2 cores)."),
    n_envs: int = typer.Option(128, help="Environments per batch."),
    updates_per_step: int = typer.Option(4, help="Gradient steps per batched simulator step."),
    stop_at_target: bool = typer.Option(True, help="Stop at the first validation with >= 95 % success and <= 2 % collisions."),
    out_dir: Path = typer.Option(Path("runs"), help="Run directory root (checkpoints, curves)."),
    export: bool = typer.Option(True, help="Export the best checkpoint to models/ and evaluate it."),
    models_dir: Path = typer.Option(MODELS_DIR, help="Where --export writes td3_actor.onnx/.json."),
    eval_episodes: int = typer.Option(500, help="Final evaluation episodes (with --export)."),
    progress: bool = typer.Option(True, help="Show the progress bar."),
    verbose: bool = typer.Option(False, "--verbose", "-v"),
) -> None:
    """Train, keep the best validation checkpoint, export it to ONNX with its model card, evaluate it."""
    setup_logging(verbose)
    with one_line_errors("p3dx-train"):
        from explorer.train import config as configs
        from explorer.train.export import export as export_model
        from explorer.train.td3 import load_actor, train

        cfg = configs.TrainConfig(
            seed=seed,
            total_env_steps=env_steps,
            time_budget_s=minutes * 60.0,
            updates_per_step=updates_per_step,
            stop_at_target=stop_at_target,
            out_dir=str(out_dir),
            sim=configs.SimConfig(n_envs=n_envs),
        )
        result = train(cfg, progress=progress)
        typer.echo(
            f"run {result.run_dir}: {result.env_steps} env steps, {result.updates} updates in {result.wall_s:.0f} s; "
            f"time to target: {result.time_to_target_s if result.time_to_target_s is not None else 'not reached'}"
        )
        if not export:
            return
        actor, meta = load_actor(result.best_checkpoint)
        card = export_model(
            actor,
            models_dir,
            training=meta["config"],
            seed=seed,
            checkpoint="best validation checkpoint of the run (score = success - 2 x collision)",
            checkpoint_env_steps=meta.get("env_steps"),
            checkpoint_wall_s=meta.get("wall_s"),
            run={
                "wall_s": round(result.wall_s, 1),
                "env_steps": result.env_steps,
                "updates": result.updates,
                "time_to_target_s": result.time_to_target_s,
            },
            validation=meta.get("validation"),
        )
        typer.echo(f"exported {models_dir / card['model_file']} (parity {card['parity_max_abs_diff']:.2g})")
        ev = evaluate_onnx(models_dir / card["model_file"], eval_episodes, seed=0, map_dir=_default_map_dir())
        _store_evaluation(models_dir / "td3_actor.json", ev)
        typer.echo(_eval_line(ev))


def _eval_line(ev: dict[str, object]) -> str:
    return (
        f"{ev['episodes']} episodes in {len(ev['worlds'])} unseen worlds: success {100 * float(ev['success_rate']):.1f} %, "
        f"collision {100 * float(ev['collision_rate']):.1f} %, timeout {100 * float(ev['timeout_rate']):.1f} %"
    )


def _store_evaluation(card_path: Path, ev: dict[str, object]) -> None:
    card = json.loads(card_path.read_text())
    card["evaluation"] = ev
    card_path.write_text(json.dumps(card, indent=2) + "\n")


eval_app = typer.Typer(add_completion=False, help="Evaluate an ONNX policy in worlds it was never trained on.")


@eval_app.command()
def eval_cmd(
    model: Path = typer.Option(MODELS_DIR / "td3_actor.onnx", help="ONNX model (its card is the .json next to it)."),
    episodes: int = typer.Option(500, min=1, help="Episodes, spread evenly over the worlds."),
    seed: int = typer.Option(0, help="Episode and sensor-noise seed."),
    maps: Path | None = typer.Option(None, help="Directory of map_server maps to add (default: the bundled dev worlds)."),
    no_maps: bool = typer.Option(False, "--no-maps", help="Procedural worlds only."),
    procedural: int = typer.Option(EVAL_PROCEDURAL_WORLDS, min=0, help="Procedural evaluation worlds."),
    write_card: bool = typer.Option(False, help="Store the result in the model card's 'evaluation' field."),
    as_json: bool = typer.Option(False, "--json", help="Print the full result as JSON."),
    verbose: bool = typer.Option(False, "--verbose", "-v"),
) -> None:
    """Print success / collision / timeout rates of the policy over N episodes."""
    setup_logging(verbose)
    with one_line_errors("p3dx-eval"):
        map_dir = None if no_maps else (maps or _default_map_dir())
        ev = evaluate_onnx(model, episodes, seed, map_dir, procedural)
        if write_card:
            _store_evaluation(model.with_suffix(".json"), ev)
        typer.echo(json.dumps(ev, indent=2) if as_json else _eval_line(ev))
        if not as_json:
            for name, w in ev["per_world"].items():  # type: ignore[union-attr]
                if not name.startswith("proc:"):
                    typer.echo(f"  {name}: {w['success']}/{w['episodes']} success, {w['collision']} collisions")


def train_main() -> None:
    """Console script ``p3dx-train``."""
    run_app(train_app, "p3dx-train")


def eval_main() -> None:
    """Console script ``p3dx-eval``."""
    run_app(eval_app, "p3dx-eval")
