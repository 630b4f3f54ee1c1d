"""Python half of mpcformer: the socially-aware encoder-decoder (paper Section II.C), its training
through the explicit social interaction dynamics (eq. 13, Algorithm 2) and its ONNX export.

Modules: contract (the constants of models/README.md), dataset (reading/checking dataset
directories, split), synthetic (SYNTHETIC test data), dynamics (eq. 13 in torch),
reference_dynamics (independent numpy eq. 13 for fixtures), network (the model), train, export,
bench (onnxruntime latency), make_fixtures (shared test assets). Run from the repository root:
`python -m scripts.model.<module> --help`.
"""

import os

# ONNX Runtime records a telemetry event per process unless this is set before it starts
# (README "ONNX Runtime telemetry"); set it yourself to decide otherwise.
os.environ.setdefault("ORT_DISABLE_TELEMETRY", "1")
