"""OnnxPolicy: loads a model + card, and refuses missing/corrupt files, sha256 and input-size mismatches with
one-line PolicyErrors. Graphs are built with the onnx helper, so no torch is needed here."""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

from explorer.policy import state as sc  # noqa: E402
from explorer.policy.onnx_policy import OnnxPolicy  # noqa: E402
from p3dx_driver.errors import PolicyError  # noqa: E402
from p3dx_driver.lasers.scan import Scan  # noqa: E402


def linear_model(path: Path, width: int = sc.STATE_DIM, seed: int = 0) -> np.ndarray:
    """action = state @ W (+ nothing): a stand-in actor of the right signature."""
    w = np.random.default_rng(seed).normal(0, 0.1, (width, 2)).astype(np.float32)
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["state", "W"], ["action"])],
        "actor",
        [helper.make_tensor_value_info("state", TensorProto.FLOAT, ["batch", width])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", 2])],
        [numpy_helper.from_array(w, "W")],
    )
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), str(path))
    return w


def card_for(path: Path, **extra) -> Path:
    card = {"sha256": hashlib.sha256(path.read_bytes()).hexdigest(), "state_dim": sc.STATE_DIM, "v_max_m_s": 0.5, "w_max_rad_s": 1.0}
    card.update(extra)
    out = path.with_suffix(".json")
    out.write_text(json.dumps(card))
    return out


def test_loads_and_infers(tmp_path: Path) -> None:
    model = tmp_path / "m.onnx"
    w = linear_model(model)
    card_for(model)
    pol = OnnxPolicy(model)
    s = np.random.default_rng(1).random((10, sc.STATE_DIM), dtype=np.float32)
    np.testing.assert_allclose(pol(s), s @ w, atol=1e-6)
    np.testing.assert_allclose(pol(s[0]), s[0] @ w, atol=1e-6)
    angles = np.radians(np.arange(-90, 91, 1.0))
    scan = Scan(0.0, angles, np.full(angles.size, 2.0), 0.15, 12.0)
    v, om = pol.act(scan, np.zeros(3), np.array([2.0, 1.0]), np.zeros(2))
    want = sc.state_from_scan(scan, np.zeros(3), np.array([2.0, 1.0]), np.zeros(2)) @ w
    assert (v, om) == pytest.approx(tuple(want), abs=1e-6)


def test_single_state_latency(tmp_path: Path) -> None:
    model = tmp_path / "m.onnx"
    linear_model(model)
    card_for(model)
    pol = OnnxPolicy(model)
    s = np.zeros(sc.STATE_DIM, dtype=np.float32)
    for _ in range(50):
        pol(s)
    t = time.perf_counter()
    for _ in range(500):
        pol(s)
    assert (time.perf_counter() - t) / 500 < 2e-3  # generous on a loaded CI box; the benchmark reports the figure


def one_line(exc: pytest.ExceptionInfo) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_missing_model(tmp_path: Path) -> None:
    with pytest.raises(PolicyError, match="missing") as e:
        OnnxPolicy(tmp_path / "nope.onnx")
    one_line(e)


def test_missing_card(tmp_path: Path) -> None:
    model = tmp_path / "m.onnx"
    linear_model(model)
    with pytest.raises(PolicyError, match="card .* missing") as e:
        OnnxPolicy(model)
    one_line(e)


def test_corrupt_model(tmp_path: Path) -> None:
    model = tmp_path / "m.onnx"
    model.write_bytes(b"\x08\x07garbage, not a protobuf" * 10)
    card_for(model)  # the card matches the bytes, so the sha256 check passes and the parse fails
    with pytest.raises(PolicyError, match="corrupt") as e:
        OnnxPolicy(model)
    one_line(e)


def test_corrupt_card(tmp_path: Path) -> None:
    model = tmp_path / "m.onnx"
    linear_model(model)
    model.with_suffix(".json").write_text("{not json")
    with pytest.raises(PolicyError, match="not valid JSON") as e:
        OnnxPolicy(model)
    one_line(e)


def test_sha256_mismatch(tmp_path: Path) -> None:
    model = tmp_path / "m.onnx"
    linear_model(model, seed=0)
    card_for(model)
    linear_model(model, seed=1)  # the file changed after the card was written
    with pytest.raises(PolicyError, match="sha256") as e:
        OnnxPolicy(model)
    one_line(e)


def test_input_size_mismatch(tmp_path: Path) -> None:
    model = tmp_path / "m.onnx"
    linear_model(model, width=24)
    card_for(model)
    with pytest.raises(PolicyError, match="takes 24 inputs, the state contract has 25") as e:
        OnnxPolicy(model)
    one_line(e)


def test_card_scaling_mismatch(tmp_path: Path) -> None:
    model = tmp_path / "m.onnx"
    linear_model(model)
    card_for(model, v_max_m_s=1.0)
    with pytest.raises(PolicyError, match="v_max_m_s"):
        OnnxPolicy(model)
