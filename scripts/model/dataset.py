"""Reading and checking a dataset directory (models/README.md "Dataset"), and the track-id split."""

import json
import os

import numpy as np

from . import contract as K


class DatasetError(Exception):
    """A dataset directory that does not follow the contract; the message names file and field."""


MANIFEST = "manifest.json"


def _expect(cond, where, msg):
    if not cond:
        raise DatasetError(f"{where}: {msg}")


def read_manifest(directory):
    path = os.path.join(directory, MANIFEST)
    try:
        with open(path) as f:
            man = json.load(f)
    except FileNotFoundError:
        raise DatasetError(f"{path}: missing (a dataset directory needs {MANIFEST})") from None
    except json.JSONDecodeError as e:
        raise DatasetError(f"{path}: line {e.lineno}: invalid JSON: {e.msg}") from None
    _expect(isinstance(man, dict), path, "top level must be an object")
    expected = {
        "schema": K.DATASET_SCHEMA,
        "schema_version": K.DATASET_SCHEMA_VERSION,
        "num_vehicles": K.NUM_VEHICLES,
        "history_steps": K.HISTORY_STEPS,
        "vehicle_order": list(K.VEHICLES),
        "state_features": list(K.STATE_FEATURES),
        "control_features": list(K.CONTROL_FEATURES),
        "traj_features": list(K.TRAJ_FEATURES),
        "map_features": list(K.MAP_FEATURES),
        "map_lanes": list(K.MAP_LANES),
    }
    for key, value in expected.items():
        _expect(key in man, path, f"field '{key}' missing")
        _expect(man[key] == value, path, f"field '{key}' is {man[key]!r}, expected {value!r}")
    for key in ("dt", "horizon_steps", "num_samples", "l_f", "l_r", "source"):
        _expect(key in man, path, f"field '{key}' missing")
    _expect(abs(float(man["dt"]) - K.DT) < 1e-9, path, f"field 'dt' is {man['dt']}, expected {K.DT}")
    _expect(abs(float(man["l_f"]) - K.L_F) < 1e-9 and abs(float(man["l_r"]) - K.L_R) < 1e-9, path,
            f"fields 'l_f'/'l_r' are {man['l_f']}/{man['l_r']}, expected {K.L_F}/{K.L_R}")
    _expect(isinstance(man["horizon_steps"], int) and man["horizon_steps"] >= 1, path,
            "field 'horizon_steps' must be a positive integer")
    _expect(isinstance(man["num_samples"], int) and man["num_samples"] >= 0, path,
            "field 'num_samples' must be a non-negative integer")
    return man


def load(directory, check_controls=True):
    """Load and validate every array; returns (manifest, dict name -> np.ndarray).

    Raises DatasetError naming the file and the field or sample that breaks the contract.
    """
    man = read_manifest(directory)
    s, n = man["num_samples"], man["horizon_steps"]
    arrays = {}
    for name, (dtype, shape) in K.DATASET_ARRAYS.items():
        path = os.path.join(directory, name + ".npy")
        try:
            a = np.load(path, allow_pickle=False)
        except FileNotFoundError:
            raise DatasetError(f"{path}: missing (array '{name}' is required)") from None
        except ValueError as e:
            raise DatasetError(f"{path}: not a readable .npy file: {e}") from None
        want = tuple(s if d == "S" else n if d == "N" else d for d in shape)
        _expect(a.dtype == np.dtype(dtype), path, f"dtype is {a.dtype}, expected {dtype}")
        _expect(a.shape == want, path, f"shape is {a.shape}, expected {want}")
        if a.dtype.kind == "f":
            bad = ~np.isfinite(a)
            if bad.any():
                idx = tuple(int(i) for i in np.argwhere(bad)[0])
                raise DatasetError(f"{path}: non-finite value at index {idx}")
        arrays[name] = a
    where = directory
    mask = arrays["mask"]
    if s:
        bad = np.flatnonzero(~mask[:, 0])
        _expect(bad.size == 0, os.path.join(where, "mask.npy"),
                f"ego slot (0) must be present in every sample; sample {bad[:1].tolist()} is not")
        bad = np.argwhere(~arrays["future_valid"][:, :, 0])
        _expect(bad.size == 0, os.path.join(where, "future_valid.npy"),
                f"the ego's future must be valid at every step; (sample, step) {bad[:1].tolist()} is not")
        fv_masked = arrays["future_valid"] & ~mask[:, None, :]
        bad = np.argwhere(fv_masked)
        _expect(bad.size == 0, os.path.join(where, "future_valid.npy"),
                f"future_valid set for a masked slot at (sample, step, slot) {bad[:1].tolist()}")
        valid = arrays["traj"][..., 5]
        _expect(np.all((valid == 0) | (valid == 1)), os.path.join(where, "traj.npy"),
                "feature 5 (valid) must be 0 or 1")
        bad = np.argwhere(valid[:, :, -1] != mask)
        _expect(bad.size == 0, os.path.join(where, "traj.npy"),
                f"valid flag at the current step (index {K.HISTORY_STEPS - 1}) must equal mask; (sample, slot) "
                f"{bad[:1].tolist()} differs")
        inval = (valid == 0)[..., None] & (arrays["traj"] != 0)
        bad = np.argwhere(inval)
        _expect(bad.size == 0, os.path.join(where, "traj.npy"),
                f"a history step with valid = 0 must be all zeros; (sample, slot, step, feature) {bad[:1].tolist()} is not")
        empty = ~mask
        for name in ("map", "x_now", "x_prev", "x_future"):
            a = arrays[name]
            if name == "map":
                nz = np.abs(a).reshape(s, K.NUM_VEHICLES, -1).sum(-1) != 0
            elif name == "x_future":
                nz = (np.abs(a).reshape(s, n, K.NUM_VEHICLES, 4).sum(-1) != 0).any(1)
            else:
                nz = np.abs(a).reshape(s, K.NUM_VEHICLES, 4).sum(-1) != 0
            bad = np.argwhere(nz & empty)
            _expect(bad.size == 0, os.path.join(where, name + ".npy"),
                    f"an empty slot (mask false) must be all zeros; (sample, slot) {bad[:1].tolist()} is not")
    if check_controls and s:
        check_u_ego(arrays, os.path.join(where, "u_ego.npy"))
    return man, arrays


def recover_controls_np(x_now, x_future, dt=K.DT):
    """numpy twin of dynamics.recover_controls: [S, 28], [S, N, 28] -> [S, N, 7, 2] (float64)."""
    nv = K.NUM_VEHICLES
    now = x_now.astype(np.float64).reshape(-1, 1, nv, 4)
    fut = x_future.astype(np.float64).reshape(x_future.shape[0], -1, nv, 4)
    seq = np.concatenate([now, fut], axis=1)
    accel = (seq[:, 1:, :, 1] - seq[:, :-1, :, 1]) / dt
    v_lin = np.maximum(now[..., 1], K.RECOVERY_MIN_SPEED)
    steer = np.clip((seq[:, 1:, :, 3] - seq[:, :-1, :, 3]) / dt * K.WHEELBASE / v_lin,
                    -K.RECOVERY_MAX_STEER, K.RECOVERY_MAX_STEER)
    return np.stack([accel, steer], axis=-1)


def check_u_ego(arrays, where, atol_a=1e-3, atol_steer=1e-4):
    """u_ego must equal the recovery formula applied to the ego's x_now / x_future."""
    rec = recover_controls_np(arrays["x_now"], arrays["x_future"])[:, :, 0, :]
    diff = np.abs(rec - arrays["u_ego"].astype(np.float64))
    bad = np.argwhere((diff[..., 0] > atol_a) | (diff[..., 1] > atol_steer))
    if bad.size:
        si, k = (int(v) for v in bad[0])
        raise DatasetError(
            f"{where}: sample {si} step {k}: u_ego {arrays['u_ego'][si, k].tolist()} differs from the recovery "
            f"formula {rec[si, k].tolist()} (models/README.md 'Controls')")


def split_by_track(track_id, seed, fractions=(0.7, 0.1, 0.2)):
    """Indices (train, val, test): unique track ids, shuffled with `seed`, cut 70/10/20."""
    ids = np.unique(track_id)
    rng = np.random.default_rng(seed)
    ids = ids[rng.permutation(len(ids))]
    n_train = int(round(fractions[0] * len(ids)))
    n_val = int(round(fractions[1] * len(ids)))
    groups = (ids[:n_train], ids[n_train:n_train + n_val], ids[n_train + n_val:])
    return tuple(np.flatnonzero(np.isin(track_id, g)) for g in groups)


def split_by_reference_vehicles(vehicle_id, reference, seed, fractions=(0.7, 0.1, 0.2)):
    """Indices (train, val, test) of samples whose ego is the NGSIM vehicle `vehicle_id[i]`, split
    by vehicle after a reference dataset (the manifest's `split_reference`: the reference's ego
    `track_id`s and the `vehicle_id` of each): the reference's own split of its track ids
    (split_by_track, same seed) gives each of its vehicles a part (test over validation over train
    where a vehicle has several tracks), so a vehicle held out there is held out here; vehicles the
    reference does not have are split among themselves by split_by_track."""
    vehicle_id = np.asarray(vehicle_id, dtype=np.int64)
    ref_tracks = np.asarray(reference["track_id"], dtype=np.int64)
    ref_vehicles = np.asarray(reference["vehicle_id"], dtype=np.int64)
    if ref_tracks.shape != ref_vehicles.shape:
        raise DatasetError(f"split_reference: {ref_tracks.size} track ids but {ref_vehicles.size} vehicle ids")
    part_of = {}
    for p, idx in enumerate(split_by_track(ref_tracks, seed, fractions)):
        for v in ref_vehicles[idx].tolist():
            part_of[v] = max(part_of.get(v, 0), p)
    part = np.array([part_of.get(v, -1) for v in vehicle_id.tolist()], dtype=np.int64)
    rest = np.flatnonzero(part < 0)
    if rest.size:
        for p, idx in enumerate(split_by_track(vehicle_id[rest], seed, fractions)):
            part[rest[idx]] = p
    return tuple(np.flatnonzero(part == p) for p in range(3))


PARTS = ("train", "validation", "test")


def split_by_time_blocks(time_ms, rule, seed):
    """Indices (train, val, test) by time block of NGSIM's clock (the manifest's `split_rule`,
    src/dataset/split.rs TimeBlocks): block b = floor(t / block_s) is in part
    pattern[(b + seed) % len(pattern)]; a window with current time t is in a part when
    [t - window_before_s - guard_s / 2, t + window_after_s + guard_s / 2] lies in blocks of that
    part only, else in none (so windows of two parts share no instant and are guard_s apart)."""
    t = np.asarray(time_ms, dtype=np.int64)
    block_ms = int(round(float(rule["block_s"]) * 1000))
    half_guard = float(rule["guard_s"]) / 2
    lo = np.floor_divide(t - int(round((float(rule["window_before_s"]) + half_guard) * 1000)), block_ms)
    hi = np.floor_divide(t + int(round((float(rule["window_after_s"]) + half_guard) * 1000)), block_ms)
    pattern = np.array([PARTS.index(p) for p in rule["pattern"]], dtype=np.int64)
    of_block = lambda b: pattern[(b + seed) % len(pattern)]  # noqa: E731
    part = of_block(lo)
    for k in range(1, int((hi - lo).max(initial=0)) + 1):
        b = np.minimum(lo + k, hi)
        part = np.where(of_block(b) == part, part, -1)
    return tuple(np.flatnonzero(part == p) for p in range(3))


def split(man, track_id, seed, fractions=(0.7, 0.1, 0.2), time_ms=None):
    """Indices (train, val, test) of a dataset (models/README.md "Split"): by time block of
    NGSIM's clock where the manifest has a `split_rule` (the NGSIM datasets; `time_ms`, the
    samples' times, needed); by NGSIM vehicle after the manifest's `split_reference` where it has
    one (complete-scene datasets recorded before 2026-12-22); else by track id."""
    rule = man.get("split_rule")
    if rule is not None:
        if rule.get("rule") != "time-blocks":
            raise DatasetError(f"split_rule: unknown rule {rule.get('rule')!r} (this version knows 'time-blocks')")
        if time_ms is None:
            raise DatasetError("split_rule 'time-blocks' needs the samples' times (time_ms.npy)")
        return split_by_time_blocks(time_ms, rule, seed)
    reference = man.get("split_reference")
    if reference is None:
        return split_by_track(track_id, seed, fractions)
    return split_by_reference_vehicles(track_id, reference, seed, fractions)


def load_times(directory, man):
    """The samples' times (time_ms.npy, int64 [S]) where the manifest's split rule needs them, else None."""
    rule = man.get("split_rule")
    if rule is None:
        return None
    return _load_sample_int64(directory, rule.get("time_array", "time_ms"), man, "the manifest's split_rule needs it")


def _load_sample_int64(directory, name, man, why):
    """`name`.npy of a dataset directory, one int64 per sample; a missing file is an error saying `why` it is needed."""
    path = os.path.join(directory, name + ".npy")
    try:
        a = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise DatasetError(f"{path}: missing ({why})") from None
    _expect(a.dtype == np.int64 and a.shape == (man["num_samples"],), path,
            f"dtype/shape is {a.dtype}/{a.shape}, expected int64/({man['num_samples']},)")
    return a


def split_directory(directory, seed):
    """split() of a dataset directory, reading only its manifest and track_id.npy (what the Rust
    evaluation calls, src/dataset/split.rs)."""
    man = read_manifest(directory)
    track_id = _load_sample_int64(directory, "track_id", man, "array 'track_id' is required")
    return split(man, track_id, seed, time_ms=load_times(directory, man))


def write(directory, arrays, source, extra=None):
    """Write arrays + manifest in the contract's layout (used by the synthetic generator)."""
    os.makedirs(directory, exist_ok=True)
    s, n = arrays["x_future"].shape[:2]
    for name, (dtype, _) in K.DATASET_ARRAYS.items():
        np.save(os.path.join(directory, name + ".npy"), np.ascontiguousarray(arrays[name].astype(dtype)))
    man = {
        "schema": K.DATASET_SCHEMA,
        "schema_version": K.DATASET_SCHEMA_VERSION,
        "source": source,
        "num_samples": int(s),
        "dt": K.DT,
        "history_steps": K.HISTORY_STEPS,
        "horizon_steps": int(n),
        "num_vehicles": K.NUM_VEHICLES,
        "vehicle_order": list(K.VEHICLES),
        "state_features": list(K.STATE_FEATURES),
        "control_features": list(K.CONTROL_FEATURES),
        "traj_features": list(K.TRAJ_FEATURES),
        "map_features": list(K.MAP_FEATURES),
        "map_lanes": list(K.MAP_LANES),
        "map_waypoints_ahead_m": list(K.MAP_WAYPOINTS_AHEAD_M),
        "l_f": K.L_F,
        "l_r": K.L_R,
    }
    if extra:
        man.update(extra)
    with open(os.path.join(directory, MANIFEST), "w") as f:
        json.dump(man, f, indent=2)
        f.write("\n")
