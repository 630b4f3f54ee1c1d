"""ONNX export: interface names and dynamic axes, onnxruntime 1.31.1 vs PyTorch, the shipped tiny model."""

import hashlib
import json
import os

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from scripts.model import contract as K
from scripts.model import export, make_fixtures

TINY = os.path.join(make_fixtures.ROOT, "models", "test", "tiny.onnx")
TINY_IO = os.path.join(make_fixtures.ROOT, "tests", "fixtures", "onnx_tiny_io.json")


def session(path):
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    return ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])


def feeds(traj, mp, mask, u):
    return {"traj": traj.numpy(), "map": mp.numpy(), "mask": mask.numpy(), "u_ego": u.numpy()}


def one_scene(plans, n, seed, masked_slots=()):
    """One scene (leading dim 1, `masked_slots` empty) and `plans` candidate plans of n steps."""
    traj, mp, mask, u = export.example_inputs(plans, n, seed=seed, masked=[(0, s) for s in masked_slots])
    return traj[:1], mp[:1], mask[:1], u


def per_plan_reference(model, traj, mp, mask, u):
    """The ordinary forward pass with the one scene repeated for every plan (what the shared-scene
    graph must equal)."""
    b = u.shape[0]
    with torch.no_grad():
        return model(traj.expand(b, -1, -1, -1), mp.expand(b, -1, -1, -1, -1), mask.expand(b, -1), u)


def test_onnxruntime_version_matches_rust_side():
    assert ort.__version__ == "1.31.1"


def test_interface_names_types_and_dynamic_axes(tiny_onnx):
    _, path = tiny_onnx
    m = onnx.load(path)
    assert [d.version for d in m.opset_import if d.domain in ("", "ai.onnx")] == [K.ONNX_OPSET]
    assert not any(t.data_location == onnx.TensorProto.EXTERNAL for t in m.graph.initializer)
    ins = {i.name: i for i in m.graph.input}
    assert list(ins) == list(K.ONNX_INPUTS)
    assert [o.name for o in m.graph.output] == list(K.ONNX_OUTPUTS)
    def dims(v):
        return [d.dim_param or d.dim_value for d in v.type.tensor_type.shape.dim]
    assert dims(ins["traj"]) == [1, 7, 20, 6]
    assert dims(ins["map"]) == [1, 7, 3, 10, 5]
    assert dims(ins["mask"]) == [1, 7]
    assert dims(ins["u_ego"]) == ["batch", "horizon", 2]
    assert ins["mask"].type.tensor_type.elem_type == onnx.TensorProto.BOOL
    assert ins["traj"].type.tensor_type.elem_type == onnx.TensorProto.FLOAT
    outs = {o.name: dims(o) for o in m.graph.output}
    assert outs["C"] == ["batch", "horizon", 7, 7, 4, 4]
    assert outs["mu"] == ["batch", 3, "horizon", 6, 2]
    assert outs["prob"] == ["batch", 3]
    meta = json.loads({p.key: p.value for p in m.metadata_props}["mpcformer"])
    assert meta["schema"] == K.MODEL_SCHEMA and meta["schema_version"] == 2 and meta["num_modes"] == 3 and meta["horizon_max"] == 25
    assert meta["linearisation"] == "current-speed" and meta["l_f"] == 1.4 and meta["dt"] == 0.2
    with open(path + ".json") as f:
        assert json.load(f) == meta
    s = session(path)
    assert [i.name for i in s.get_inputs()] == list(K.ONNX_INPUTS)
    assert [o.name for o in s.get_outputs()] == list(K.ONNX_OUTPUTS)


@pytest.mark.parametrize("plans,n,masked", [(1, 25, []), (3, 5, [1, 6, 3]), (2, 1, [4]), (5, 17, range(1, 7))])
def test_onnxruntime_matches_pytorch(tiny_onnx, plans, n, masked):
    """The exported shared-scene graph equals the ordinary forward pass on the scene repeated per plan."""
    model, path = tiny_onnx
    inputs = one_scene(plans, n, seed=100 + plans, masked_slots=masked)
    ref = per_plan_reference(model, *inputs)
    got = session(path).run(list(K.ONNX_OUTPUTS), feeds(*inputs))
    for name, r, g in zip(K.ONNX_OUTPUTS, ref, got):
        assert g.shape == tuple(r.shape), name
        np.testing.assert_allclose(g, r.numpy(), rtol=0, atol=1e-4, err_msg=name)


@pytest.mark.parametrize("preset,prior_tau", [("default", 0.0), ("tiny", 0.3)])
def test_default_size_and_acceleration_prior_exports_match_pytorch(tmp_path, preset, prior_tau):
    from scripts.model import network

    torch.manual_seed(3)
    model = network.build(preset, init_gain=1.0, accel_prior_tau_s=prior_tau).eval()
    path = str(tmp_path / f"{preset}.onnx")
    export.export(model, path)
    inputs = one_scene(3, 25, seed=21, masked_slots=[2, 5])
    ref = per_plan_reference(model, *inputs)
    got = session(path).run(list(K.ONNX_OUTPUTS), feeds(*inputs))
    for name, r, g in zip(K.ONNX_OUTPUTS, ref, got):
        np.testing.assert_allclose(g, r.numpy(), rtol=0, atol=1e-4, err_msg=name)


def test_zero_heads_export_is_the_acceleration_prior_alone(tmp_path):
    """`--random-init --zero-heads --accel-prior-tau T`: C = B = 0 and every mode's mean
    acceleration is the neighbour's present one decaying as exp(-t_k / T), t_k = (k + 1) dt."""
    path = str(tmp_path / "prior.onnx")
    export.main(["--random-init", "--model", "tiny", "--zero-heads", "--accel-prior-tau", "0.3", "--out", path])
    traj, mp, mask, u = one_scene(2, 25, seed=5)
    got = dict(zip(K.ONNX_OUTPUTS, session(path).run(list(K.ONNX_OUTPUTS), feeds(traj, mp, mask, u))))
    assert np.all(got["C"] == 0.0) and np.all(got["B_ego"] == 0.0) and np.all(got["B_surr"] == 0.0)
    a0 = np.where(mask[0, 1:].numpy(), traj[0, 1:, -1, 4].numpy(), 0.0)  # [6] present accelerations
    t = K.DT * (np.arange(25) + 1)
    want = np.clip(a0, -4.75, 4.75)[None, :] * np.exp(-t / 0.3)[:, None]  # [n, 6]
    mu = got["mu"]  # [plans, M, n, 6, 2]
    assert mu.shape == (2, 3, 25, 6, 2), mu.shape
    for plan in range(2):
        for mode in range(3):
            np.testing.assert_allclose(mu[plan, mode, :, :, 0], want, atol=1e-5)
            assert np.all(mu[plan, mode, :, :, 1] == 0.0), "zero steering"
    with pytest.raises(SystemExit):
        export.main(["--random-init", "--accel-prior-tau", "nan", "--out", str(tmp_path / "x.onnx")])


def fixture_tensor(t):
    dtype = np.bool_ if t["dtype"] == "bool" else np.float32
    return np.array(t["data"], dtype=dtype).reshape(t["shape"])


def test_shipped_tiny_model_reproduces_fixture_outputs():
    with open(TINY_IO) as f:
        io = json.load(f)
    with open(TINY, "rb") as f:
        assert hashlib.sha256(f.read()).hexdigest() == io["model_sha256"]
    s = session(TINY)
    assert len(io["cases"]) == 2
    for case in io["cases"]:
        inp = {k: fixture_tensor(v) for k, v in case["inputs"].items()}
        got = s.run(list(K.ONNX_OUTPUTS), inp)
        for name, g in zip(K.ONNX_OUTPUTS, got):
            want = fixture_tensor(case["outputs"][name])
            np.testing.assert_allclose(g, want, rtol=0, atol=io["tolerance_abs"], err_msg=f"{case['name']} {name}")


def test_shipped_tiny_model_is_this_code():
    """The shipped test model equals the seeded tiny network of make_fixtures (torch vs fixture outputs)."""
    with open(TINY_IO) as f:
        io = json.load(f)
    model = make_fixtures.tiny_model()
    for case in io["cases"]:
        inp = [torch.from_numpy(fixture_tensor(case["inputs"][k])) for k in K.ONNX_INPUTS]
        ref = per_plan_reference(model, *inp)
        for name, r in zip(K.ONNX_OUTPUTS, ref):
            want = fixture_tensor(case["outputs"][name])
            np.testing.assert_allclose(r.numpy(), want, rtol=0, atol=1e-4, err_msg=f"{case['name']} {name}")
        assert fixture_tensor(case["outputs"]["C"]).std() > 1e-2  # the parity check is not over zeros


def test_trained_checkpoint_exports_and_matches(synthetic_dir, tmp_path):
    from scripts.model import train

    out = str(tmp_path / "run")
    train.main(["--data", synthetic_dir, "--out", out, "--preset", "cpu-fast", "--epochs", "1", "--no-progress"])
    onnx_path = str(tmp_path / "trained.onnx")
    export.main(["--checkpoint", os.path.join(out, "model.pt"), "--out", onnx_path])
    model, _ = train.load_checkpoint(os.path.join(out, "model.pt"))
    model.eval()
    inputs = one_scene(2, 25, seed=31, masked_slots=[3])
    ref = per_plan_reference(model, *inputs)
    got = session(onnx_path).run(list(K.ONNX_OUTPUTS), feeds(*inputs))
    for name, r, g in zip(K.ONNX_OUTPUTS, ref, got):
        np.testing.assert_allclose(g, r.numpy(), rtol=0, atol=1e-4, err_msg=name)
    with open(onnx_path + ".json") as f:
        assert json.load(f)["trained_on"] == "synthetic"
