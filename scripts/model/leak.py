"""How much of an NGSIM test set's ground truth the training part has seen (issue 25).

The errors of `eval-prediction` are measured on each sample's neighbours (slots 1..6). For every
valid future point of a test sample's neighbour (vehicle v at time tau) this reports whether
- v is a training ego (the same NGSIM Vehicle_ID is the ego of a training sample of any of the
  given datasets): the measure quoted before 2026-12-22 (69 % of the subset's test points);
- v at tau lies inside a training sample's window: v is the ego or a neighbour of a training
  sample whose span [t - history, t + horizon] holds tau. That is the leak proper: the same
  stretch of the same trajectory is ground truth in training and in the test.

Datasets need `slot_vehicle_id.npy` and `time_ms.npy` (`mpcformer record --ngsim` /
`--ngsim-scenes` of this version). `--rule recorded` splits each as its manifest says (the time
blocks); `--rule by-ego` applies the rule used until 2026-12-22 to the same samples (the subset by
ego track, the scenes by vehicle after the subset's split, dataset.split_by_reference_vehicles),
to compare.

    python -m scripts.model.leak --data out/ngsim_tb out/ngsim_scenes_tb --rule recorded
"""

import argparse
import json
import os

import numpy as np

from . import dataset

HISTORY_S = 3.8


def _load(directory):
    man = dataset.read_manifest(directory)
    arr = {}
    for name in ("track_id", "slot_vehicle_id", "time_ms", "future_valid"):
        path = os.path.join(directory, name + ".npy")
        if not os.path.exists(path):
            raise SystemExit(f"{path}: missing (record the dataset again with this version)")
        arr[name] = np.load(path, allow_pickle=False)
    return man, arr


def _splits(loaded, rule, seed):
    """(train, val, test) indices of each dataset under `rule`."""
    out = []
    subset_ref = None
    for man, arr in loaded:
        if man["source"] == "ngsim":
            subset_ref = dict(track_id=np.unique(arr["track_id"]).tolist(),
                              vehicle_id=[man["ngsim_track_vehicle_id"][t] for t in np.unique(arr["track_id"])])
    for man, arr in loaded:
        if rule == "recorded":
            out.append(dataset.split(man, arr["track_id"], seed, time_ms=arr["time_ms"]))
        elif man["source"] == "ngsim":
            out.append(dataset.split_by_track(arr["track_id"], seed))
        else:
            if subset_ref is None:
                raise SystemExit("--rule by-ego: the scenes' old split needs the subset's dataset among --data")
            out.append(dataset.split_by_reference_vehicles(arr["track_id"], subset_ref, seed))
    return out


def leak(dirs, rule="recorded", seed=0, train_rule=None):
    """Per dataset: test neighbour points, those on training egos, those inside a training window.
    The test parts follow `rule`, the training parts `train_rule` (default: the same), e.g. to ask
    how much of the time-block test set a model trained under the by-ego rule has seen."""
    loaded = [_load(d) for d in dirs]
    splits = _splits(loaded, rule, seed)
    train_splits = splits if train_rule in (None, rule) else _splits(loaded, train_rule, seed)
    train_egos = set()
    spans = {}  # vehicle id -> list of (start_ms, end_ms) of training windows it is in
    test_egos_trained = {}
    for d, (man, arr), (tr, _, _), (_, _, te) in zip(dirs, loaded, train_splits, splits):
        # Test windows that are themselves training windows (same ego, same time).
        trained = set(zip(arr["track_id"][tr].tolist(), arr["time_ms"][tr].tolist()))
        test_egos_trained[d] = sum((k, t) in trained for k, t in zip(arr["track_id"][te].tolist(), arr["time_ms"][te].tolist()))
        t = arr["time_ms"][tr]
        after_ms = int(round(man["horizon_steps"] * 0.2 * 1000))
        ids = arr["slot_vehicle_id"][tr]
        train_egos.update(ids[:, 0].tolist())
        for j in range(ids.shape[1]):
            for v, s in zip(ids[:, j].tolist(), t.tolist()):
                if v >= 0:
                    spans.setdefault(v, []).append((s - int(HISTORY_S * 1000), s + after_ms))
    merged = {}
    for v, iv in spans.items():
        iv.sort()
        lo, hi = [iv[0][0]], [iv[0][1]]
        for a, b in iv[1:]:
            if a <= hi[-1]:
                hi[-1] = max(hi[-1], b)
            else:
                lo.append(a)
                hi.append(b)
        merged[v] = (np.array(lo), np.array(hi))
    report = {}
    for d, (man, arr), (tr, va, te) in zip(dirs, loaded, splits):
        fv = arr["future_valid"][te]  # [T, N, 7]
        ids = arr["slot_vehicle_id"][te]
        k_idx, s_idx, j_idx = np.nonzero(fv.transpose(1, 0, 2))
        keep = j_idx >= 1
        k_idx, s_idx, j_idx = k_idx[keep], s_idx[keep], j_idx[keep]
        v = ids[s_idx, j_idx]
        tau = arr["time_ms"][te][s_idx] + (k_idx + 1) * 200
        on_ego = np.isin(v, np.array(sorted(train_egos), dtype=np.int64))
        inside = np.zeros(len(v), dtype=bool)
        for vid in np.unique(v):
            if vid not in merged:
                continue
            lo, hi = merged[vid]
            sel = np.flatnonzero(v == vid)
            pos = np.searchsorted(lo, tau[sel], side="right") - 1
            ok = pos >= 0
            inside[sel[ok]] = tau[sel[ok]] <= hi[pos[ok]]
        report[d] = dict(rule=rule, train_rule=train_rule or rule, seed=seed, validation=len(va), test=len(te),
                         test_windows_that_are_training_windows=test_egos_trained[d],
                         test_neighbour_points=int(len(v)), on_training_egos=int(on_ego.sum()),
                         inside_training_windows=int(inside.sum()),
                         share_on_training_egos=float(on_ego.mean()) if len(v) else 0.0,
                         share_inside_training_windows=float(inside.mean()) if len(v) else 0.0)
    return report


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", nargs="+", required=True, help="NGSIM dataset directories (subset and scenes)")
    ap.add_argument("--rule", choices=["recorded", "by-ego"], default="recorded")
    ap.add_argument("--train-rule", choices=["recorded", "by-ego"], help="the training parts' rule (default: --rule)")
    ap.add_argument("--seed", type=int, default=0, help="split seed")
    ap.add_argument("--out", help="write the report as JSON here too")
    args = ap.parse_args(argv)
    rep = leak(args.data, args.rule, args.seed, args.train_rule)
    for d, r in rep.items():
        print(f"{d} (test: {r['rule']}, training: {r['train_rule']}, seed {r['seed']}): {r['validation']} validation / "
              f"{r['test']} test samples, {r['test_windows_that_are_training_windows']} of them training windows; "
              f"{r['test_neighbour_points']} test neighbour points, {r['on_training_egos']} "
              f"({100 * r['share_on_training_egos']:.1f} %) on training egos, {r['inside_training_windows']} "
              f"({100 * r['share_inside_training_windows']:.1f} %) inside a training window")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rep, f, indent=2)
            f.write("\n")


if __name__ == "__main__":
    main()
