"""Shared pytest setup: repository root on sys.path, one torch thread (the CI machine has 2 cores)."""

import os
import sys

import pytest

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
# The package of this checkout (python/, its extension built there by scripts/setup), before
# whatever another checkout installed into the venv.
PACKAGE_DIR = os.path.join(ROOT, "python")
if PACKAGE_DIR not in sys.path[:1]:
    sys.path.insert(0, PACKAGE_DIR)

import torch  # noqa: E402

torch.set_num_threads(1)

import mpcformer  # noqa: E402

if not os.path.abspath(mpcformer.__file__).startswith(PACKAGE_DIR + os.sep):
    raise RuntimeError(f"the tests would run {mpcformer.__file__}, not this checkout's package under {PACKAGE_DIR}")


@pytest.fixture(scope="session")
def synthetic_dir(tmp_path_factory):
    """A small synthetic dataset written in the contract's layout (40 tracks x 4 windows)."""
    from scripts.model import dataset, synthetic

    d = tmp_path_factory.mktemp("synthetic")
    dataset.write(str(d), synthetic.generate(episodes=40, windows=4, seed=5), "synthetic", {"synthetic": True})
    return str(d)


@pytest.fixture(scope="session")
def tiny_onnx(tmp_path_factory):
    """The tiny network with seeded random weights, exported to ONNX; (torch model, path)."""
    from scripts.model import export, make_fixtures

    model = make_fixtures.tiny_model()
    path = str(tmp_path_factory.mktemp("onnx") / "tiny.onnx")
    export.export(model, path)
    return model, path
