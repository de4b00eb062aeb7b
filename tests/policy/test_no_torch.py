"""The robot-side policy code and the ONNX evaluation path never import torch."""

from __future__ import annotations

import subprocess
import sys


def test_policy_and_eval_path_do_not_import_torch() -> None:
    code = (
        "import sys\n"
        "import explorer.policy.state, explorer.policy.onnx_policy\n"
        "import explorer.train.batch_sim, explorer.train.evaluate, explorer.train.cli\n"
        "assert 'torch' not in sys.modules, 'torch imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
