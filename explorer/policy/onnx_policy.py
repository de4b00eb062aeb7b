"""Run the exported local policy with onnxruntime (no torch on the robot).

:class:`OnnxPolicy` loads ``td3_actor.onnx`` together with its card ``td3_actor.json`` and refuses, with one
:class:`~p3dx_driver.errors.PolicyError` line, a model file that is missing or corrupt, a card whose sha256
does not match the file, and a model whose input width is not the state contract's
(:data:`explorer.policy.state.STATE_DIM`). The session runs on one intra-op thread, sequentially: a single
state is a few small matmuls, and extra threads only add wake-up latency next to the control loop.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from explorer.policy import state as contract
from p3dx_driver.errors import PolicyError

#: The shipped model, in the checkout's top-level models/ (found from this file, whatever the working directory).
DEFAULT_MODEL = Path(__file__).resolve().parents[2] / "models" / "td3_actor.onnx"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def parse_card(text: str, card_file: Path) -> dict:
    """A model card's JSON, checked against the state contract (pure: ``card_file`` only names it).

    :raises PolicyError: not a JSON object, or a field of the wrong kind, or one the contract disagrees with.
    """
    try:
        card = json.loads(text)
    except ValueError as exc:
        raise PolicyError(f"model card {card_file} is not valid JSON ({exc})") from None
    if not isinstance(card, dict):
        raise PolicyError(f"model card {card_file} is not valid JSON (not a JSON object)")
    if not isinstance(card.get("sha256", ""), str):
        raise PolicyError(f"model card {card_file}: sha256 must be a string")
    state_dim = card.get("state_dim", contract.STATE_DIM)
    if state_dim != contract.STATE_DIM or isinstance(state_dim, bool):
        raise PolicyError(f"model card {card_file} declares state_dim {state_dim!r}, the contract has {contract.STATE_DIM}")
    for key, value in (("v_max_m_s", contract.V_MAX_M_S), ("w_max_rad_s", contract.W_MAX_RAD_S)):
        if key not in card:
            continue
        given = card[key]
        if isinstance(given, bool) or not isinstance(given, (int, float)) or abs(float(given) - value) > 1e-9:
            raise PolicyError(f"model card {card_file} has {key} {given!r}, the contract has {value}")
    return card


class OnnxPolicy:
    """The deterministic actor: state(s) -> (v m/s, w rad/s).

    :param model_path: the ``.onnx`` file; its card is the same path with ``.json`` unless ``card_path`` is given.
    :param verify_sha256: check the file against the card (on by default; off only for tests of other checks).
    :raises PolicyError: missing/corrupt model or card, sha256 mismatch, input size mismatch.
    """

    def __init__(self, model_path: str | Path = DEFAULT_MODEL, card_path: str | Path | None = None, *, verify_sha256: bool = True) -> None:
        import onnxruntime as ort

        path = Path(model_path)
        card_file = Path(card_path) if card_path is not None else path.with_suffix(".json")
        if not path.is_file():
            raise PolicyError(f"policy model {path} is missing")
        if not card_file.is_file():
            raise PolicyError(f"model card {card_file} for {path.name} is missing")
        try:
            text = card_file.read_text(encoding="utf-8")
        except (OSError, ValueError) as exc:
            raise PolicyError(f"model card {card_file} cannot be read ({exc})") from None
        card = parse_card(text, card_file)
        if verify_sha256:
            want, got = str(card.get("sha256", "")), _sha256(path)
            if want != got:
                raise PolicyError(f"policy model {path} sha256 {got[:12]}... does not match its card ({want[:12] or 'none'}...)")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.log_severity_level = 3
        try:
            self.session = ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types for unreadable graphs
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise PolicyError(f"policy model {path} is corrupt: {first[:160]}") from None
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        width = inputs[0].shape[-1] if inputs and inputs[0].shape else None
        if len(inputs) != 1 or width != contract.STATE_DIM:
            raise PolicyError(f"policy model {path} takes {width} inputs, the state contract has {contract.STATE_DIM}")
        out_width = outputs[0].shape[-1] if outputs and outputs[0].shape else None
        if out_width != 2:
            raise PolicyError(f"policy model {path} outputs {out_width} values, expected (v, w)")
        self.path, self.card_path, self.card = path, card_file, card
        self._input = inputs[0].name
        self._buf = np.zeros((1, contract.STATE_DIM), dtype=np.float32)

    def __call__(self, states: np.ndarray) -> np.ndarray:
        """Actions (N, 2) float32 for states (N, STATE_DIM); a single (STATE_DIM,) state gives (2,)."""
        s = np.asarray(states, dtype=np.float32)
        if s.ndim == 1:
            self._buf[0] = s
            return self.session.run(None, {self._input: self._buf})[0][0]
        return self.session.run(None, {self._input: np.ascontiguousarray(s)})[0]

    def act(self, scan: Any, pose: np.ndarray, waypoint: np.ndarray, prev_action: np.ndarray) -> tuple[float, float]:
        """(v, w) for one :class:`~p3dx_driver.lasers.scan.Scan`, base pose and waypoint (the state contract)."""
        a = self(contract.state_from_scan(scan, pose, waypoint, prev_action))
        return float(a[0]), float(a[1])

    @property
    def info(self) -> dict[str, Any]:
        """The model card."""
        return dict(self.card)
