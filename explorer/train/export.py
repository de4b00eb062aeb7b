"""ONNX export of the deterministic actor (state -> (v, w), scaling included) and its model card.

The export is checked against torch on 1,000 states before anything is written over the shipped model:
``max |onnxruntime - torch| <= 1e-5``. The card (``td3_actor.json``) records the state contract, the
action scaling, the training configuration and seed, evaluation figures and the sha256 of the ONNX file,
which :class:`explorer.policy.onnx_policy.OnnxPolicy` verifies on load.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from explorer.policy import state as contract
from explorer.train.td3 import Actor

#: Opset of the exported graph.
OPSET = 17
#: Parity tolerance between onnxruntime and torch (max abs difference, m/s and rad/s).
PARITY_TOL = 1e-5
#: Card format tag, checked by the runtime loader.
CARD_FORMAT = "p3dx-explore/td3-actor/1"


def sha256_of(path: str | Path) -> str:
    """Hex sha256 of a file."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def random_states(n: int, seed: int = 0) -> np.ndarray:
    """``n`` states spread over the contract's whole range (laser, distance, unit bearing, previous action)."""
    rng = np.random.default_rng(seed)
    s = np.empty((n, contract.STATE_DIM), dtype=np.float32)
    k = contract.N_SECTORS
    s[:, :k] = rng.uniform(0.0, 1.0, (n, k))
    s[:, k] = rng.uniform(0.0, 1.0, n)
    b = rng.uniform(-np.pi, np.pi, n)
    s[:, k + 1], s[:, k + 2] = np.cos(b), np.sin(b)
    s[:, k + 3] = rng.uniform(0.0, 1.0, n)
    s[:, k + 4] = rng.uniform(-1.0, 1.0, n)
    return s


def export_onnx(actor: Actor, onnx_path: str | Path) -> None:
    """Write the actor as ONNX (input ``state`` (batch, STATE_DIM) float32, output ``action`` (batch, 2))."""
    actor = actor.eval()
    dummy = torch.zeros(1, contract.STATE_DIM)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            actor,
            (dummy,),
            str(onnx_path),
            input_names=["state"],
            output_names=["action"],
            dynamic_axes={"state": {0: "batch"}, "action": {0: "batch"}},
            opset_version=OPSET,
            dynamo=False,
        )


def parity(actor: Actor, onnx_path: str | Path, n: int = 1000, seed: int = 0) -> float:
    """Max abs difference between onnxruntime and torch over ``n`` contract-range states."""
    import onnxruntime as ort

    states = random_states(n, seed)
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    got = sess.run(None, {"state": states})[0]
    with torch.no_grad():
        want = actor.eval()(torch.from_numpy(states)).numpy()
    return float(np.max(np.abs(got - want)))


def write_card(card_path: str | Path, onnx_path: str | Path, **fields: Any) -> dict[str, Any]:
    """Write the model card for ``onnx_path``; ``fields`` add or override entries (training, evaluation...)."""
    card: dict[str, Any] = {
        "format": CARD_FORMAT,
        "model_file": Path(onnx_path).name,
        "sha256": sha256_of(onnx_path),
        "opset": OPSET,
        "input": {"name": "state", "shape": ["batch", contract.STATE_DIM], "dtype": "float32"},
        "output": {"name": "action", "shape": ["batch", 2], "dtype": "float32", "layout": ["v_m_s", "w_rad_s"]},
        "state_dim": contract.STATE_DIM,
        "state_layout": list(contract.STATE_LAYOUT),
        "state_constants": {
            "n_sectors": contract.N_SECTORS,
            "fov_rad": contract.FOV_RAD,
            "max_range_m": contract.MAX_RANGE_M,
            "goal_dist_clip_m": contract.GOAL_DIST_CLIP_M,
        },
        "v_max_m_s": contract.V_MAX_M_S,
        "w_max_rad_s": contract.W_MAX_RAD_S,
        "action_scaling": "v = (a0 + 1) / 2 * v_max = (a0 + 1) / 4, w = a1 * w_max, a = tanh(...) (inside the graph)",
        "control_period_s": 0.1,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    card.update(fields)
    Path(card_path).write_text(json.dumps(card, indent=2, sort_keys=False) + "\n")
    return card


def export(actor: Actor, out_dir: str | Path, name: str = "td3_actor", **card_fields: Any) -> dict[str, Any]:
    """Export, verify parity (raises ``RuntimeError`` above :data:`PARITY_TOL`), and write ``<name>.onnx/.json``.

    The ONNX file is written to a temporary name first, so a failed check leaves a shipped model untouched.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    final, tmp = out / f"{name}.onnx", out / f".{name}.onnx.tmp"
    export_onnx(actor, tmp)
    diff = parity(actor, tmp)
    if not diff <= PARITY_TOL:
        tmp.unlink(missing_ok=True)
        raise RuntimeError(f"ONNX export differs from torch by {diff:.3g} > {PARITY_TOL}")
    tmp.replace(final)
    return write_card(out / f"{name}.json", final, parity_max_abs_diff=diff, **card_fields)
