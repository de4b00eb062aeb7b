"""Training the local policy: batch simulator, TD3, ONNX export and evaluation (torch is needed only here)."""
