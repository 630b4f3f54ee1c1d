"""mpcformer for Python: the off-ramp episode of the Rust crate as a Gymnasium environment.

``gymnasium.make("mpcformer/OffRamp-v0", case="case3")`` or ``mpcformer.OffRampEnv(case="case3")``;
``mpcformer.OffRampVectorEnv(num_envs=2)`` (also ``gymnasium.make_vec("mpcformer/OffRamp-v0",
num_envs=2)``, the registered vector entry point): several episodes stepped together in Rust
threads; ``mpcformer.sb3.OffRampSb3VecEnv``: the same as a stable-baselines3 ``VecEnv``.

Importing the package registers ``mpcformer/OffRamp-v0`` (with ``max_episode_steps``, the
scenario's time limit in decisions) and asks multiprocessing's forkserver to import it too, so
``SubprocVecEnv`` / ``AsyncVectorEnv`` workers (forkserver, SB3's default start method) know the
id whatever the import order in the main script. Gymnasium 1.x has no plugin entry points
(``gymnasium.envs`` was dropped in 1.0), so a worker started by ``spawn`` needs the module-prefixed
id, ``"mpcformer:mpcformer/OffRamp-v0"``, which imports the package itself.
"""

import multiprocessing
import os
import sys
from pathlib import Path

# ONNX Runtime (the Rust side's and the `onnxruntime` package's) records one telemetry event per
# process into ~/.cache/Microsoft/DeveloperTools/.onnxruntime/ unless this is set before it
# starts; set it yourself (to anything) to decide otherwise. README "ONNX Runtime telemetry".
os.environ.setdefault("ORT_DISABLE_TELEMETRY", "1")


def _this_environment_for_sumo() -> None:
    """Tells the Rust side (and the processes this one starts) which Python environment holds
    SUMO: this interpreter's, ``sys.prefix``, where its site-packages has the ``eclipse-sumo``
    binary and ``MPCFORMER_VENV`` is not set. Without it the Rust side looks for ``.venv`` from the
    working directory upwards, which a script run from elsewhere (or a SubprocVecEnv worker in a
    temporary folder) does not have."""
    if "MPCFORMER_VENV" in os.environ:
        return
    for sumo in Path(sys.prefix).glob("lib/python*/site-packages/sumo/bin/sumo"):
        if sumo.is_file():
            os.environ["MPCFORMER_VENV"] = sys.prefix
            return


_this_environment_for_sumo()

from gymnasium.envs.registration import register  # noqa: E402

from mpcformer.env import OBSERVATION_NAMES, OffRampEnv  # noqa: E402
from mpcformer.vector import OffRampVectorEnv  # noqa: E402

__all__ = ["OBSERVATION_NAMES", "OffRampEnv", "OffRampVectorEnv", "MAX_EPISODE_STEPS"]

#: Decisions of the shipped scenario's time limit (90 s / 0.2 s); tests/python/test_env.py checks
#: it against the scenario (``EpisodeCore.max_decisions``).
MAX_EPISODE_STEPS = 450

register(id="mpcformer/OffRamp-v0", entry_point="mpcformer.env:OffRampEnv", vector_entry_point="mpcformer.vector:OffRampVectorEnv",
         max_episode_steps=MAX_EPISODE_STEPS)


def _forkserver_preload() -> None:
    """Adds this package to the forkserver's preload list (before the server starts; a
    documented multiprocessing setting), keeping whatever else is listed there."""
    try:
        from multiprocessing import forkserver

        current = list(getattr(forkserver._forkserver, "_preload_modules", ["__main__"]))
        if __name__ not in current:
            multiprocessing.set_forkserver_preload(current + [__name__])
    except (ImportError, AttributeError, ValueError):  # no forkserver on this platform
        pass


_forkserver_preload()
