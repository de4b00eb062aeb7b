"""The learned local policy at run time: the state contract and the ONNX runner (onnxruntime only, no torch)."""
