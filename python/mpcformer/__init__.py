"""mpcformer for Python: the off-ramp episode of the Rust crate as a Gymnasium environment.

``gymnasium.make("mpcformer/OffRamp-v0", case="case3")`` or ``mpcformer.OffRampEnv(case="case3")``;
``mpcformer.OffRampVectorEnv(num_envs=2)``: several episodes stepped together in Rust threads.
"""

import os

# ONNX Runtime (the Rust side's and the `onnxruntime` package's) records one telemetry event per
# process into ~/.cache/Microsoft/DeveloperTools/.onnxruntime/ unless this is set before it
# starts; set it yourself (to anything) to decide otherwise. README "ONNX Runtime telemetry".
os.environ.setdefault("ORT_DISABLE_TELEMETRY", "1")

from gymnasium.envs.registration import register  # noqa: E402

from mpcformer.env import OffRampEnv  # noqa: E402
from mpcformer.vector import OffRampVectorEnv  # noqa: E402

__all__ = ["OffRampEnv", "OffRampVectorEnv"]

register(id="mpcformer/OffRamp-v0", entry_point="mpcformer.env:OffRampEnv")
