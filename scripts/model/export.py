"""ONNX export of the socially-aware encoder-decoder (models/README.md "ONNX model").

    python -m scripts.model.export --checkpoint out/run1/model.pt --out models/mpcformer.onnx
    python -m scripts.model.export --random-init --model tiny --seed 0 --out /tmp/tiny.onnx
    python -m scripts.model.export --random-init --model tiny --zero-heads --accel-prior-tau 0.3 --out /tmp/prior.onnx

The last form is the acceleration prior on its own (models/README.md section 4): every head outputs
zero, so C = B = 0 and the reactions are the prior, rolled out through eq. 13 like a trained model
(a diagnostic: `eval-prediction` then separates what the prior gives from what training adds).

The exported graph is `network.SharedSceneGraph` (schema version 2): one scene (`traj`, `map`,
`mask` with leading dim 1) and a batch of candidate plans `u_ego [batch, n, 2]`; the scene is
encoded once and only the reaction decoder runs per plan. Dynamic axes: batch (any size >= 1) and
horizon n (1..N_max = 25; the C/B outputs for step k do not depend on n, the reaction means/sigmas
for step k depend only on u_ego[:, :k+1]). Opset 18, one self-contained file (no external data).
The model's metadata (the JSON of `model_metadata`) is stored in the ONNX metadata_props under key
"mpcformer" and next to the file as <out>.json.
"""

import argparse
import json
import logging
import os
import warnings

import onnx
import torch

from . import contract as K
from . import network


def model_metadata(model, extra=None):
    cfg = model.cfg
    meta = {
        "schema": K.MODEL_SCHEMA,
        "schema_version": K.MODEL_SCHEMA_VERSION,
        "dataset_schema_version": K.DATASET_SCHEMA_VERSION,
        "dt": K.DT,
        "history_steps": K.HISTORY_STEPS,
        "horizon_max": cfg.horizon_max,
        "num_modes": cfg.modes,
        "l_f": K.L_F,
        "l_r": K.L_R,
        "linearisation": "current-speed",
        "vehicle_order": list(K.VEHICLES),
        "inputs": list(K.ONNX_INPUTS),
        "outputs": list(K.ONNX_OUTPUTS),
        "opset": K.ONNX_OPSET,
        "config": cfg.to_dict(),
    }
    if extra:
        meta.update(extra)
    return meta


def example_inputs(batch=2, horizon=K.HORIZON_STEPS, seed=0, masked=()):
    """Random inputs in plausible physical ranges (float32, mask bool). `masked`: (b, slot) pairs."""
    g = torch.Generator().manual_seed(seed)
    traj = torch.randn(batch, K.NUM_VEHICLES, K.HISTORY_STEPS, K.TRAJ_DIM, generator=g)
    traj[..., 0] *= 30.0
    traj[..., 1] *= 3.0
    traj[..., 2] = 15.0 + 5.0 * traj[..., 2]
    traj[..., 3] *= 0.03
    traj[..., 4] *= 1.0
    traj[..., 5] = 1.0
    mp = torch.rand(batch, K.NUM_VEHICLES, 3, 10, K.MAP_DIM, generator=g)
    mp[..., 0] = torch.tensor(K.MAP_WAYPOINTS_AHEAD_M)
    mp[..., 1] = (mp[..., 1] - 0.5) * 8.0
    mp[..., 2] = (mp[..., 2] > 0.2).float()
    mp[..., 3] *= 200.0
    mp[..., 4] = (mp[..., 4] > 0.8).float()
    mask = torch.ones(batch, K.NUM_VEHICLES, dtype=torch.bool)
    for b, s in masked:
        mask[b, s] = False
        traj[b, s] = 0.0
        mp[b, s] = 0.0
    u = torch.randn(batch, horizon, K.CONTROL_DIM, generator=g)
    u[..., 0] *= 1.0
    u[..., 1] *= 0.02
    return traj, mp, mask, u


def export(model, path, extra_meta=None):
    """Write `model` (eval mode) to `path` as ONNX (one shared scene, dynamic batch of plans and
    horizon); returns metadata."""
    model = model.eval()
    traj, mp, mask, u = example_inputs(batch=2, horizon=model.cfg.horizon_max)
    args = (traj[:1], mp[:1], mask[:1], u)
    batch = torch.export.Dim("batch", min=1, max=65536)
    horizon = torch.export.Dim("horizon", min=1, max=model.cfg.horizon_max)
    dyn = {"traj": None, "map": None, "mask": None, "u_ego": {0: batch, 1: horizon}}
    logging.getLogger("torch.onnx._internal.exporter._registration").setLevel(logging.ERROR)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*axis name.*will not be used.*")
        prog = torch.onnx.export(network.SharedSceneGraph(model).eval(), args, input_names=list(K.ONNX_INPUTS), output_names=list(K.ONNX_OUTPUTS),
                                 opset_version=K.ONNX_OPSET, dynamo=True, external_data=False, dynamic_shapes=dyn,
                                 optimize=True, verbose=False, report=False)
    meta = model_metadata(model, extra_meta)
    save_with_metadata(prog.model_proto, meta, path, "mpcformer scripts/model/export.py")
    return meta


def save_with_metadata(proto, meta: dict, path: str, producer: str) -> None:
    """Saves an exported ONNX graph with `meta` as its one `mpcformer` metadata entry (the
    exporter's per-node debug info, stack traces with local paths, removed), checks the file,
    and writes `meta` beside it as `path + ".json"`."""
    for node in proto.graph.node:
        del node.metadata_props[:]
    del proto.metadata_props[:]
    entry = proto.metadata_props.add()
    entry.key = "mpcformer"
    entry.value = json.dumps(meta, sort_keys=True)
    proto.producer_name = producer
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    onnx.save_model(proto, path)
    onnx.checker.check_model(path)
    with open(path + ".json", "w") as f:
        json.dump(meta, f, indent=2, sort_keys=True)
        f.write("\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description="Export the encoder-decoder to ONNX.")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", help="model.pt written by scripts.model.train")
    src.add_argument("--random-init", action="store_true", help="untrained weights (tests, timing, the prior alone)")
    ap.add_argument("--model", choices=sorted(network.PRESETS), default="default", help="size for --random-init")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--accel-prior-tau", type=float, default=0.0,
                    help="with --random-init: the acceleration prior's time constant (s; 0 = off)")
    ap.add_argument("--zero-heads", action="store_true",
                    help="with --random-init: zero output heads (no social blocks; reactions = the prior)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    if a.checkpoint:
        from .train import load_checkpoint
        model, ckpt = load_checkpoint(a.checkpoint)
        extra = {"trained_on": ckpt["dataset_manifest"].get("source"), "train_args": ckpt["train_args"]}
    else:
        if not (a.accel_prior_tau >= 0.0):
            ap.error(f"--accel-prior-tau {a.accel_prior_tau}: must be 0 (off) or a positive number of seconds")
        torch.manual_seed(a.seed)
        overrides = dict(accel_prior_tau_s=a.accel_prior_tau)
        if a.zero_heads:
            overrides["init_gain"] = 0.0
        model = network.build(a.model, **overrides)
        note = "random initialisation, not trained"
        if a.zero_heads:
            note = f"not trained: zero heads, so C = B = 0 and the reactions are the acceleration prior (tau {a.accel_prior_tau} s)"
        extra = {"trained_on": None, "note": note}
    meta = export(model, a.out, extra)
    print(f"wrote {a.out} ({os.path.getsize(a.out)} bytes), opset {meta['opset']}")


if __name__ == "__main__":
    main()
