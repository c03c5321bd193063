"""export: a pose model into PT2 or ONNX with its JSON sidecar (``fsnet export``)."""
