"""Small hand-built ONNX files that break the model contract on purpose, for the Rust loader tests.

    python -m scripts.model.make_bad_models      # writes models/test/nan.onnx, mismatch.onnx and the bounds models

They are NOT networks: each output is a constant tensor shaped from the inputs' dynamic axes
(ConstantOfShape over Concat(batch, horizon, fixed dims)), built with onnx.helper.

- nan.onnx: follows models/README.md section 3 exactly (names, dtypes, dynamic batch/horizon,
  metadata) but its output `C` is NaN everywhere (B_ego, B_surr, mu 0, sigma 1, prob 1/3). The
  Rust loader must accept it and every run must fail with a non-finite-output error.
- out_of_bounds_C.onnx, out_of_bounds_B_ego.onnx, negative_sigma.onnx, zero_prob.onnx: follow
  the contract's interface like nan.onnx, with finite outputs outside its bounds (models/README.md
  section 3: |C|, |B| <= 0.5, sigma > 0, prob summing to 1): C = 1e30, B_ego = 1e30, sigma = -1,
  prob = 0. The Rust side must refuse each output, naming it (issue 27, probe 3).
- mismatch.onnx: breaks the contract in known places: input `traj` has 5 features instead of 6,
  input `mask` has a fixed batch of 1, output `C` is called `C_blocks`, `mu`/`sigma`/`prob` have
  M = 2 modes, and the metadata says dt = 0.1 and has no `linearisation`. The Rust loader must
  reject it and name each of these.
"""

import json
import os

import onnx
from onnx import TensorProto, helper

HERE = os.path.dirname(os.path.abspath(__file__))
OUT_DIR = os.path.join(HERE, "..", "..", "models", "test")


def metadata(**changes):
    meta = {
        "schema": "mpcformer-social-model",
        "schema_version": 1,
        "dataset_schema_version": 1,
        "dt": 0.2,
        "history_steps": 20,
        "horizon_max": 25,
        "num_modes": 3,
        "l_f": 1.4,
        "l_r": 1.4,
        "linearisation": "current-speed",
        "vehicle_order": ["ego", "FV", "RV", "LFV", "LRV", "RFV", "RRV"],
        "inputs": ["traj", "map", "mask", "u_ego"],
        "outputs": ["C", "B_ego", "B_surr", "mu", "sigma", "prob"],
        "opset": 18,
        "config": None,
        "trained_on": None,
        "note": "hand-built contract-test model (scripts/model/make_bad_models.py), not a network",
    }
    for k, v in changes.items():
        if v is None:
            meta.pop(k, None)
        else:
            meta[k] = v
    return meta


def build(path, *, traj_features=6, mask_batch="batch", c_name="C", modes=3, c_value=0.0, b_value=0.0, sigma_value=1.0, prob_value=None,
          meta=None):
    B, N = "batch", "horizon"
    inputs = [
        helper.make_tensor_value_info("traj", TensorProto.FLOAT, [B, 7, 20, traj_features]),
        helper.make_tensor_value_info("map", TensorProto.FLOAT, [B, 7, 3, 10, 5]),
        helper.make_tensor_value_info("mask", TensorProto.BOOL, [mask_batch, 7]),
        helper.make_tensor_value_info("u_ego", TensorProto.FLOAT, [B, N, 2]),
    ]
    nodes = [
        helper.make_node("Shape", ["u_ego"], ["b"], start=0, end=1),
        helper.make_node("Shape", ["u_ego"], ["n"], start=1, end=2),
    ]
    inits = []
    outputs = []

    def const_out(name, dims, value):
        # dims: list of "b", "n" or ints
        parts = []
        for i, d in enumerate(dims):
            if d in ("b", "n"):
                parts.append(d)
            else:
                cname = f"{name}_d{i}"
                inits.append(helper.make_tensor(cname, TensorProto.INT64, [1], [d]))
                parts.append(cname)
        nodes.append(helper.make_node("Concat", parts, [f"{name}_shape"], axis=0))
        nodes.append(helper.make_node(
            "ConstantOfShape", [f"{name}_shape"], [name],
            value=helper.make_tensor(f"{name}_value", TensorProto.FLOAT, [1], [value])))
        shape = [B if d == "b" else N if d == "n" else d for d in dims]
        outputs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, shape))

    const_out(c_name, ["b", "n", 7, 7, 4, 4], c_value)
    const_out("B_ego", ["b", "n", 7, 4, 2], b_value)
    const_out("B_surr", ["b", "n", 7, 7, 4, 2], 0.0)
    const_out("mu", ["b", modes, "n", 6, 2], 0.0)
    const_out("sigma", ["b", modes, "n", 6, 2], sigma_value)
    const_out("prob", ["b", modes], 1.0 / modes if prob_value is None else prob_value)
    graph = helper.make_graph(nodes, "contract_test", inputs, outputs, initializer=inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)], producer_name="mpcformer-make_bad_models")
    model.ir_version = 8
    text = json.dumps(meta, sort_keys=True)
    model.metadata_props.append(onnx.StringStringEntryProto(key="mpcformer", value=text))
    onnx.checker.check_model(model)
    onnx.save(model, path)
    print(f"wrote {path}")


def main():
    os.makedirs(OUT_DIR, exist_ok=True)
    build(os.path.join(OUT_DIR, "nan.onnx"), c_value=float("nan"), meta=metadata())
    build(os.path.join(OUT_DIR, "out_of_bounds_C.onnx"), c_value=1e30, meta=metadata())
    build(os.path.join(OUT_DIR, "out_of_bounds_B_ego.onnx"), b_value=1e30, meta=metadata())
    build(os.path.join(OUT_DIR, "negative_sigma.onnx"), sigma_value=-1.0, meta=metadata())
    build(os.path.join(OUT_DIR, "zero_prob.onnx"), prob_value=0.0, meta=metadata())
    build(os.path.join(OUT_DIR, "mismatch.onnx"), traj_features=5, mask_batch=1, c_name="C_blocks", modes=2,
          meta=metadata(dt=0.1, linearisation=None, num_modes=2))


if __name__ == "__main__":
    main()
