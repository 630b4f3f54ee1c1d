"""The dataset directory contract: the synthetic writer, the loader's checks and the track split."""

import json
import os
import shutil

import numpy as np
import pytest

from scripts.model import contract as K
from scripts.model import dataset


def copy(src, tmp_path):
    dst = tmp_path / "ds"
    shutil.copytree(src, dst)
    return str(dst)


def test_synthetic_dataset_loads_with_contract_shapes(synthetic_dir):
    man, a = dataset.load(synthetic_dir)
    s = man["num_samples"]
    assert man["source"] == "synthetic" and man["synthetic"] is True
    assert s == 160 and man["horizon_steps"] == K.HORIZON_STEPS
    assert a["traj"].shape == (s, 7, 20, 6) and a["map"].shape == (s, 7, 3, 10, 5)
    assert a["x_future"].shape == (s, 25, 28) and a["u_ego"].shape == (s, 25, 2)
    assert a["mask"].dtype == np.bool_ and a["track_id"].dtype == np.int64
    assert a["mask"][:, 0].all() and (~a["mask"][:, 1:]).any()


def rewrite_array(d, name, value):
    np.save(os.path.join(d, name + ".npy"), value)


def edit_manifest(d, **fields):
    p = os.path.join(d, "manifest.json")
    with open(p) as f:
        m = json.load(f)
    m.update(fields)
    with open(p, "w") as f:
        json.dump(m, f)


@pytest.mark.parametrize("breakage,expect", [
    (lambda d, a: rewrite_array(d, "traj", a["traj"].astype(np.float64)), "traj.npy: dtype is float64"),
    (lambda d, a: rewrite_array(d, "map", a["map"][:, :, :2]), "map.npy: shape is"),
    (lambda d, a: os.remove(os.path.join(d, "x_prev.npy")), "x_prev.npy: missing"),
    (lambda d, a: rewrite_array(d, "mask", np.where(np.arange(7) == 0, False, a["mask"])), "ego slot (0)"),
    (lambda d, a: rewrite_array(d, "u_ego", a["u_ego"] + np.float32(0.5)), "u_ego.npy: sample 0 step 0"),
    (lambda d, a: rewrite_array(d, "x_now", np.where(np.arange(28) == 3, np.nan, a["x_now"]).astype(np.float32)),
     "x_now.npy: non-finite value at index (0, 3)"),
    (lambda d, a: edit_manifest(d, dt=0.1), "field 'dt' is 0.1"),
    (lambda d, a: rewrite_array(d, "x_prev", np.where(~np.repeat(a["mask"], 4, axis=1), np.float32(3.0),
                                                      a["x_prev"])), "x_prev.npy: an empty slot (mask false)"),
    (lambda d, a: edit_manifest(d, vehicle_order=["ego", "RV", "FV", "LFV", "LRV", "RFV", "RRV"]),
     "field 'vehicle_order'"),
    (lambda d, a: edit_manifest(d, schema_version=99), "field 'schema_version' is 99"),
])
def test_loader_names_file_and_field_of_bad_input(synthetic_dir, tmp_path, breakage, expect):
    d = copy(synthetic_dir, tmp_path)
    _, a = dataset.load(d)
    breakage(d, a)
    with pytest.raises(dataset.DatasetError) as e:
        dataset.load(d)
    assert expect in str(e.value)
    assert d in str(e.value)


def test_invalid_manifest_json_reports_line(synthetic_dir, tmp_path):
    d = copy(synthetic_dir, tmp_path)
    with open(os.path.join(d, "manifest.json"), "w") as f:
        f.write('{\n "schema": "mpcformer-dataset",\n oops\n}')
    with pytest.raises(dataset.DatasetError, match="line 3"):
        dataset.load(d)


def test_split_is_by_track_disjoint_deterministic_and_70_10_20():
    track = np.repeat(np.arange(100), 3)
    tr, va, te = dataset.split_by_track(track, seed=4)
    assert (len(np.unique(track[tr])), len(np.unique(track[va])), len(np.unique(track[te]))) == (70, 10, 20)
    assert not set(track[tr]) & set(track[va]) and not set(track[tr]) & set(track[te])
    assert sorted(np.concatenate([tr, va, te]).tolist()) == list(range(300))
    tr2, _, _ = dataset.split_by_track(track, seed=4)
    tr3, _, _ = dataset.split_by_track(track, seed=5)
    assert np.array_equal(tr, tr2) and not np.array_equal(tr, tr3)
