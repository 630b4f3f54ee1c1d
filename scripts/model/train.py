"""Training of the socially-aware encoder-decoder through the explicit dynamics (Algorithm 2).

    python -m scripts.model.train --data DIR --out out/run1 [--preset paper|cpu-fast] [--device cuda] [--seed 0]

Per batch: U_ego is the ego's recorded future controls (dataset u_ego, i.e. the plan that follows
the ground-truth ego states), the model predicts C, B_ego, B_surr and the U_surr mixture, the
states are rolled out with eq. 13 using the selected mode's means, and the loss of eq. 46
    L = lambda1 * SmoothL1(X - X_gt)  +  lambda2 * (log sigma_sel - log p_sel)
is minimised with Adam. Validation ADE/FDE (m) are over the (s, y) positions of present
neighbours, given the ego's true future, with the most probable mode (as at planning time).
"""

import argparse
import json
import math
import os
import sys
import time

import numpy as np
import torch

from . import contract as K
from . import dataset
from . import dynamics
from . import network

PRESETS = {
    # The paper's defaults (Section III.A.3): 25 epochs, lr 1e-3, batch 256.
    "paper": dict(epochs=25, lr=1e-3, batch=256, model="default"),
    # Minutes on two CPU cores: a tiny network, few epochs.
    "cpu-fast": dict(epochs=4, lr=2e-3, batch=64, model="tiny"),
}


def to_tensors(arrays, device):
    """Dataset arrays -> float32/bool tensors with s and y shifted to the ego's current position."""
    nv = K.NUM_VEHICLES
    ref = np.zeros((arrays["x_now"].shape[0], 1, nv, 4), dtype=np.float64)
    ref[..., 0] = arrays["x_now"][:, None, None, 0]
    ref[..., 2] = arrays["x_now"][:, None, None, 2]

    def shift(x):
        s = x.shape
        return (x.astype(np.float64).reshape(s[0], -1, nv, 4) - ref).reshape(s).astype(np.float32)

    t = {
        "traj": arrays["traj"], "map": arrays["map"], "mask": arrays["mask"],
        "x_now": shift(arrays["x_now"]), "x_prev": shift(arrays["x_prev"]),
        "x_future": shift(arrays["x_future"]), "future_valid": arrays["future_valid"],
        "u_ego": arrays["u_ego"],
    }
    return {k: torch.from_numpy(np.ascontiguousarray(v)).to(device) for k, v in t.items()}


def select_mode(prob, mu, how, rollouts=None, x_future=None, valid=None):
    """Index [B] of the mode used in the rollout: 'most-probable' (argmax prob), or 'best-of-m'
    (the mode whose rollout has the smallest SV position error, winner-takes-all)."""
    if how == "most-probable":
        return prob.argmax(dim=1)
    errs = []
    for x in rollouts:
        e = (x - x_future).reshape(x.shape[0], x.shape[1], K.NUM_VEHICLES, 4)[:, :, 1:, [0, 2]]
        errs.append((e.norm(dim=-1) * valid[:, :, 1:]).sum(dim=(1, 2)))
    return torch.stack(errs, dim=1).argmin(dim=1)


def forward_loss(model, b, args):
    """Loss of eq. 46 and the pieces needed for metrics."""
    C, B_ego, B_surr, mu, sigma, prob = model(b["traj"], b["map"], b["mask"], b["u_ego"])
    bsz = mu.shape[0]
    ar = torch.arange(bsz, device=mu.device)

    def roll(mode):
        return dynamics.rollout(b["x_now"], b["x_prev"], C, B_ego, B_surr, b["u_ego"], mu[ar, mode], b["mask"])

    if args.mode_selection == "best-of-m":
        with torch.no_grad():
            rolls = [roll(torch.full((bsz,), m, device=mu.device, dtype=torch.long)) for m in range(mu.shape[1])]
        sel = select_mode(prob, mu, "best-of-m", rolls, b["x_future"], b["future_valid"].float())
    else:
        sel = select_mode(prob, mu, "most-probable")
    x = roll(sel)
    valid = b["future_valid"].float()  # [B, n, 7]
    err = (x - b["x_future"]).reshape(bsz, -1, K.NUM_VEHICLES, 4)
    w = torch.tensor(args.state_weights, device=x.device)
    sl1 = torch.nn.functional.smooth_l1_loss(err, torch.zeros_like(err), reduction="none", beta=args.loss_beta) * w
    l_veh = (sl1 * valid[..., None]).sum() / (valid.sum() * 4).clamp(min=1.0)
    present_sv = b["mask"][:, 1:].float()  # [B, 6]
    log_sig = torch.log(sigma[ar, sel])  # [B, n, 6, 2]
    l_sigma = (log_sig * present_sv[:, None, :, None]).sum(dim=(1, 2, 3)) / (
        present_sv.sum(1) * log_sig.shape[1] * 2).clamp(min=1.0)
    l_gmm = (l_sigma - torch.log(prob[ar, sel].clamp(min=1e-9))).mean()
    loss = args.lambda1 * l_veh + args.lambda2 * l_gmm
    return loss, x, l_veh.detach(), l_gmm.detach()


def displacement(x, x_future, valid):
    """Sum of SV (s, y) displacement over valid points, their count, FDE sum and count."""
    e = (x - x_future).reshape(x.shape[0], x.shape[1], K.NUM_VEHICLES, 4)[:, :, 1:, [0, 2]].norm(dim=-1)
    v = valid[:, :, 1:].float()
    return (e * v).sum().item(), v.sum().item(), (e[:, -1] * v[:, -1]).sum().item(), v[:, -1].sum().item()


@torch.no_grad()
def evaluate(model, data, idx, args):
    """Loss, ADE, FDE (m) of the model and ADE/FDE of the physics-only baseline on samples idx."""
    model.eval()
    tot = dict(loss=0.0, n=0, ade=0.0, ade_n=0.0, fde=0.0, fde_n=0.0, p_ade=0.0, p_fde=0.0)
    sel_args = argparse.Namespace(**{**vars(args), "mode_selection": "most-probable"})
    for start in range(0, len(idx), args.batch):
        j = idx[start:start + args.batch]
        b = {k: v[j] for k, v in data.items()}
        loss, x, _, _ = forward_loss(model, b, sel_args)
        tot["loss"] += loss.item() * len(j)
        tot["n"] += len(j)
        a, an, f, fn = displacement(x, b["x_future"], b["future_valid"])
        tot["ade"] += a
        tot["ade_n"] += an
        tot["fde"] += f
        tot["fde_n"] += fn
        z = torch.zeros
        bsz, n = b["u_ego"].shape[:2]
        dev = x.device
        xp = dynamics.rollout(b["x_now"], b["x_prev"], z(bsz, n, 7, 7, 4, 4, device=dev), z(bsz, n, 7, 4, 2, device=dev),
                              z(bsz, n, 7, 7, 4, 2, device=dev), b["u_ego"], z(bsz, n, 6, 2, device=dev), b["mask"])
        a, _, f, _ = displacement(xp, b["x_future"], b["future_valid"])
        tot["p_ade"] += a
        tot["p_fde"] += f
    model.train()
    an, fn = max(tot["ade_n"], 1.0), max(tot["fde_n"], 1.0)
    return dict(loss=tot["loss"] / max(tot["n"], 1), ade=tot["ade"] / an, fde=tot["fde"] / fn,
                physics_ade=tot["p_ade"] / an, physics_fde=tot["p_fde"] / fn)


def load_datasets(dirs, split_seed, train_every=(1,)):
    """Loads every dataset directory and splits each 70/10/20 by its own track ids (so mixing
    NGSIM and SUMO data keeps each held-out set intact), the complete NGSIM scenes by vehicle after
    their split reference, the subset's dataset (dataset.split: a subset vehicle held out there is
    held out in the scenes); of dataset i's training part only every
    train_every[i]-th sample is kept (one value: for all). Returns (manifests, arrays
    concatenated, {name: (train, val, test) indices into the concatenation})."""
    if len(train_every) not in (1, len(dirs)) or min(train_every) < 1:
        raise SystemExit(f"--train-every: give one positive value for all datasets or one per --data ({len(dirs)}), "
                         f"got {list(train_every)}")
    mans, parts, splits, offset = [], [], {}, 0
    for i, d in enumerate(dirs):
        man, arrays = dataset.load(d)
        if man["horizon_steps"] > K.HORIZON_STEPS:
            raise SystemExit(f"{d}: horizon_steps {man['horizon_steps']} exceeds the model maximum {K.HORIZON_STEPS}")
        if mans and man["horizon_steps"] != mans[0]["horizon_steps"]:
            raise SystemExit(f"{d}: horizon_steps {man['horizon_steps']} differs from {dirs[0]} ({mans[0]['horizon_steps']})")
        tr, va, te = dataset.split(man, arrays["track_id"], split_seed, time_ms=dataset.load_times(d, man))
        tr = tr[::train_every[0] if len(train_every) == 1 else train_every[i]]
        if len(tr) == 0 or (len(va) == 0 and "split_rule" not in man):
            raise SystemExit(f"{d}: too few track ids ({len(np.unique(arrays['track_id']))}) for a 70/10/20 split")
        if len(tr) == 0:
            raise SystemExit(f"{d}: no training samples in its split")
        name = f"{os.path.basename(os.path.normpath(d))} ({man['source']})"
        splits[name] = (tr + offset, va + offset, te + offset)
        offset += man["num_samples"]
        mans.append(man)
        parts.append(arrays)
    arrays = {k: np.concatenate([a[k] for a in parts]) for k in K.DATASET_ARRAYS}
    return mans, arrays, splits


def lr_at(args, epoch):
    """Learning rate of `epoch` (1-based): constant, or cosine from lr to lr/100 over the epochs."""
    if args.schedule == "cosine" and args.epochs > 1:
        t = (epoch - 1) / (args.epochs - 1)
        return args.lr * (0.01 + 0.99 * 0.5 * (1.0 + math.cos(math.pi * t)))
    return args.lr


# Arguments that must match for --resume to continue a run instead of starting another.
# More epochs than the interrupted run asked for extend it, unless the schedule depends on them.
RESUME_KEYS = ("data", "train_every", "model", "lr", "batch", "seed", "split_seed", "lambda1", "lambda2", "state_weights",
               "mode_selection", "grad_clip", "schedule", "loss_beta", "accel_prior_tau")
# What a run saved before an argument existed was trained with.
RESUME_DEFAULTS = {"loss_beta": 1.0, "accel_prior_tau": 0.0}


def train(args, log=print):
    """Trains, evaluating on every dataset's validation part after each epoch; keeps the best
    checkpoint (lowest mean validation ADE over the datasets) as model.pt and the last epoch's
    full state (model, optimiser, RNG) as last.pt, from which --resume continues bit for bit."""
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    device = torch.device(args.device)
    dirs = args.data if isinstance(args.data, list) else [args.data]
    mans, arrays, splits = load_datasets(dirs, args.split_seed, args.train_every)
    man = mans[0] if len(mans) == 1 else dict(mans[0], source="+".join(m["source"] for m in mans), parts=mans)
    tr = np.concatenate([s[0] for s in splits.values()])
    te_all = {name: s[2] for name, s in splits.items()}
    data = to_tensors(arrays, device)
    model = network.build(args.model, accel_prior_tau_s=args.accel_prior_tau).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=lr_at(args, 1))
    for name, (a, b, c) in splits.items():
        log(f"data {name}: {len(a)} train / {len(b)} val / {len(c)} test samples")
    log(f"N={man['horizon_steps']}; model '{args.model}' {sum(p.numel() for p in model.parameters())} parameters; "
        f"device {device}")
    os.makedirs(args.out, exist_ok=True)
    gen = torch.Generator().manual_seed(args.seed)
    history = []
    best = math.inf
    first_epoch = 1
    last_path = os.path.join(args.out, "last.pt")
    if args.resume and os.path.exists(last_path):
        last = torch.load(last_path, map_location=device, weights_only=False)
        keys = RESUME_KEYS + (("epochs",) if args.schedule == "cosine" else ())
        differ = [k for k in keys if last["train_args"].get(k, RESUME_DEFAULTS.get(k)) != getattr(args, k)]
        if differ:
            raise SystemExit(f"--resume: {last_path} was trained with other {', '.join(differ)}; use a new --out")
        model.load_state_dict(last["state_dict"])
        opt.load_state_dict(last["optimizer"])
        gen.set_state(last["generator"])
        torch.set_rng_state(last["torch_rng"])
        history, best, first_epoch = last["history"], last["best"], last["epoch"] + 1
        log(f"resuming {last_path} after epoch {last['epoch']}")
    t0 = time.time() - (history[-1]["elapsed_s"] if history else 0.0)
    nb = math.ceil(len(tr) / args.batch)
    last_epoch = min(args.epochs, args.stop_after_epoch or args.epochs)
    for epoch in range(first_epoch, last_epoch + 1):
        for g in opt.param_groups:
            g["lr"] = lr_at(args, epoch)
        perm = torch.from_numpy(tr)[torch.randperm(len(tr), generator=gen)].to(device)
        run = dict(loss=0.0, veh=0.0, gmm=0.0)
        for bi in range(nb):
            j = perm[bi * args.batch:(bi + 1) * args.batch]
            b = {k: v[j] for k, v in data.items()}
            loss, _, l_veh, l_gmm = forward_loss(model, b, args)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), args.grad_clip)
            opt.step()
            run["loss"] += loss.item()
            run["veh"] += l_veh.item()
            run["gmm"] += l_gmm.item()
            if args.progress and (bi + 1) % max(1, nb // 10) == 0:
                log(f"  epoch {epoch} batch {bi + 1}/{nb} loss {run['loss'] / (bi + 1):.4f} "
                    f"({time.time() - t0:.0f} s)")
        # A dataset split by time blocks may have no validation time (the complete scenes span
        # less than 3 minutes): it is left out of the validation mean.
        vals = {name: evaluate(model, data, s[1], args) for name, s in splits.items() if len(s[1])}
        val = {k: float(np.mean([v[k] for v in vals.values()])) for k in next(iter(vals.values()))}
        row = dict(epoch=epoch, lr=lr_at(args, epoch), train_loss=run["loss"] / nb, train_state_loss=run["veh"] / nb,
                   train_gmm_loss=run["gmm"] / nb, **{f"val_{k}": v for k, v in val.items()},
                   val_per_dataset=vals, elapsed_s=time.time() - t0)
        history.append(row)
        per = "; ".join(f"{name} ADE {v['ade']:.3f} (physics-only {v['physics_ade']:.3f})" for name, v in vals.items())
        log(f"epoch {epoch}/{args.epochs} train loss {row['train_loss']:.4f} (state {row['train_state_loss']:.4f}, "
            f"gmm {row['train_gmm_loss']:.4f}) | val loss {val['loss']:.4f} ADE {val['ade']:.3f} m FDE {val['fde']:.3f} m "
            f"(physics-only ADE {val['physics_ade']:.3f} FDE {val['physics_fde']:.3f}) | {per} | {row['elapsed_s']:.0f} s")
        if val["ade"] < best:
            best = val["ade"]
            save(model, args, man, history, os.path.join(args.out, "model.pt"))
        tmp = last_path + ".tmp"
        torch.save(dict(state_dict=model.state_dict(), optimizer=opt.state_dict(), generator=gen.get_state(),
                        torch_rng=torch.get_rng_state(), history=history, best=best, epoch=epoch,
                        train_args=vars(args)), tmp)
        os.replace(tmp, last_path)
    ckpt = torch.load(os.path.join(args.out, "model.pt"), map_location=device, weights_only=False)
    model.load_state_dict(ckpt["state_dict"])
    result = dict(history=history, best_val_ade=best)
    if any(len(t) for t in te_all.values()):
        tests = {name: evaluate(model, data, t, args) for name, t in te_all.items() if len(t)}
        result["test_per_dataset"] = tests
        result["test"] = {k: float(np.mean([v[k] for v in tests.values()])) for k in next(iter(tests.values()))}
        for name, test in tests.items():
            log(f"test {name} (best-val checkpoint): ADE {test['ade']:.3f} m FDE {test['fde']:.3f} m "
                f"(physics-only ADE {test['physics_ade']:.3f} FDE {test['physics_fde']:.3f})")
    with open(os.path.join(args.out, "metrics.json"), "w") as f:
        json.dump(result, f, indent=2)
    return model, result


def save(model, args, man, history, path):
    torch.save(dict(config=model.cfg.to_dict(), state_dict=model.state_dict(), train_args=vars(args),
                    dataset_manifest=man, history=history), path)


def load_checkpoint(path, device="cpu"):
    ckpt = torch.load(path, map_location=device, weights_only=False)
    model = network.SociallyAwareEncoderDecoder(network.ModelConfig.from_dict(ckpt["config"]))
    model.load_state_dict(ckpt["state_dict"])
    return model, ckpt


def parser():
    ap = argparse.ArgumentParser(description="Train the MPCFormer socially-aware encoder-decoder (Algorithm 2).")
    ap.add_argument("--data", required=True, nargs="+",
                    help="dataset directories (models/README.md); several are mixed, each split 70/10/20 by its own track ids")
    ap.add_argument("--out", required=True, help="output directory for model.pt and metrics.json")
    ap.add_argument("--preset", choices=sorted(PRESETS), default="paper")
    ap.add_argument("--epochs", type=int)
    ap.add_argument("--lr", type=float)
    ap.add_argument("--batch", type=int)
    ap.add_argument("--model", choices=sorted(network.PRESETS), help="network size preset")
    ap.add_argument("--device", default="cpu", help="cpu or cuda")
    ap.add_argument("--seed", type=int, default=0, help="seed of the initialisation and the batch order")
    ap.add_argument("--split-seed", type=int, default=0,
                    help="seed of the 70/10/20 split by track id (the same for every training seed, so all are tested on "
                         "the same held-out vehicles; `mpcformer eval-prediction --seed` must match)")
    ap.add_argument("--train-every", type=int, nargs="+", default=[1],
                    help="keep every K-th training sample in dataset order (thins the overlapping windows of densely sampled "
                         "recordings): one K for all datasets or one per --data; validation and test keep all")
    ap.add_argument("--schedule", choices=["constant", "cosine"], default="constant",
                    help="learning rate over the epochs: constant, or cosine decay to lr/100")
    ap.add_argument("--stop-after-epoch", type=int,
                    help="stop after this epoch of the --epochs schedule (the learning rates stay those of --epochs; "
                         "--resume continues the same run later); reproduces a run interrupted there")
    ap.add_argument("--resume", action="store_true",
                    help="continue from OUT/last.pt (written after every epoch) if it exists; refuses other settings")
    ap.add_argument("--lambda1", type=float, default=1.0, help="weight of the state loss (eq. 46)")
    ap.add_argument("--lambda2", type=float, default=0.1, help="weight of the GMM loss (eq. 46)")
    ap.add_argument("--state-weights", type=float, nargs=4, default=[1.0, 1.0, 1.0, 1.0],
                    help="per-component weights of the smooth L1 on (s, v, y, psi)")
    ap.add_argument("--loss-beta", type=float, default=1.0,
                    help="SmoothL1 threshold of the state loss (m): quadratic below, linear above; smaller weighs "
                         "the short horizons' small errors more (eq. 46 with beta 1 is the default)")
    ap.add_argument("--accel-prior-tau", type=float, default=0.0,
                    help="s; > 0: the neighbours' predicted accelerations start from their present ones, decaying "
                         "with this time constant, and the network learns the rest (0: from zero)")
    ap.add_argument("--mode-selection", choices=["most-probable", "best-of-m"], default="most-probable")
    ap.add_argument("--grad-clip", type=float, default=1.0)
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch default)")
    ap.add_argument("--no-progress", dest="progress", action="store_false")
    return ap


def resolve(args):
    if not args.accel_prior_tau >= 0.0:
        raise SystemExit(f"--accel-prior-tau {args.accel_prior_tau}: must be >= 0 s (0 turns the prior off)")
    for k, v in PRESETS[args.preset].items():
        if getattr(args, k) is None:
            setattr(args, k, v)
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        raise SystemExit("--device cuda: no CUDA device is available")
    if args.threads:
        torch.set_num_threads(args.threads)
    return args


def main(argv=None):
    args = resolve(parser().parse_args(argv))
    try:
        train(args, log=lambda m: print(m, flush=True))
    except dataset.DatasetError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
