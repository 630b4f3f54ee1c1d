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


SCENES_FIXTURE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "fixtures", "ngsim_scenes_dataset")
EXCERPTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "fixtures", "shared", "ngsim")


def excerpt_vehicles(name, column):
    """The Vehicle_IDs of an NGSIM excerpt file (column `column` of its CSV rows)."""
    with open(os.path.join(EXCERPTS, name)) as f:
        return {int(line.split(",")[column]) for line in list(f)[1:]}


def test_the_complete_scenes_load_and_split_by_time_block():
    """The complete-scene dataset `mpcformer record --ngsim-scenes` writes from the excerpt
    (tests/fixtures/ngsim_scenes_dataset, kept current by tests/ngsim_scenes.rs): it loads under
    the contract, its track ids are the egos' Vehicle_IDs, and its split follows the manifest's
    time blocks of NGSIM's clock (split_directory reads time_ms.npy for it)."""
    man, a = dataset.load(SCENES_FIXTURE)
    assert man["source"] == "ngsim-scenes" and man["num_samples"] == len(a["track_id"]) >= 8
    scene_ids = excerpt_vehicles("us101_scenes/tracks.csv", 1)
    assert set(a["track_id"].tolist()) <= scene_ids
    # Egos with 3 s of history (16 rows), some without the oldest rows.
    valid = a["traj"][:, 0, :, 5]
    assert (valid[:, -16:] == 1).all() and (valid[:, 0] == 0).any()
    # The extra slot_vehicle_id array: the ego's Vehicle_ID in slot 0, a vehicle of the scene in
    # every present slot, -1 in the empty ones.
    slots = np.load(os.path.join(SCENES_FIXTURE, "slot_vehicle_id.npy"), allow_pickle=False)
    assert slots.shape == (man["num_samples"], 7) and (slots[:, 0] == a["track_id"]).all()
    assert ((slots >= 0) == a["mask"]).all() and set(slots[a["mask"]].tolist()) <= scene_ids
    # time_ms: the scenes' start (scenes.csv t0_global_time_ms) plus whole 100 ms frames.
    t = dataset.load_times(SCENES_FIXTURE, man)
    assert man["split_rule"]["rule"] == "time-blocks" and (t % 100 == 0).all()
    assert ((t >= 1118847000400) & (t <= 1118847148600)).all()
    in_some = 0
    for seed in range(10):
        parts = dataset.split_directory(SCENES_FIXTURE, seed)
        assert [p.tolist() for p in parts] == [p.tolist() for p in dataset.split_by_time_blocks(t, man["split_rule"], seed)]
        assert len(set(np.concatenate(parts).tolist())) == len(np.concatenate(parts))
        in_some += len(np.concatenate(parts))
    assert in_some > 0
    with pytest.raises(dataset.DatasetError, match="needs the samples' times"):
        dataset.split(man, a["track_id"], 0)


def test_the_time_blocks_keep_windows_of_two_parts_apart():
    """split_by_time_blocks: a window is in the part of every block its span (plus half the guard
    each side) touches, or in none; windows of two parts are at least the window length plus the
    guard apart; the seed rotates the pattern, and over the 10 rotations every block is test twice."""
    rule = {"rule": "time-blocks", "block_s": 30.0, "guard_s": 8.0, "window_before_s": 3.8, "window_after_s": 5.0,
            "pattern": ["train", "train", "train", "test", "test", "train", "train", "validation", "train", "train"]}
    t = np.arange(0, 1200_000, 100, dtype=np.int64) + 1118846978900
    test_count = np.zeros(len(t), dtype=int)
    for seed in range(10):
        parts = dataset.split_by_time_blocks(t, rule, seed)
        part = np.full(len(t), -1)
        for p, idx in enumerate(parts):
            assert (part[idx] == -1).all()
            part[idx] = p
        test_count[parts[2]] += 1
        for p in range(3):
            for q in range(3):
                if p != q and len(parts[p]) and len(parts[q]):
                    gap = np.abs(t[parts[p]][:, None] - t[parts[q]][None, ::50]).min()
                    assert gap > (3.8 + 5.0 + 8.0) * 1000, (seed, p, q, gap)
        # The shares: 7 / 1 / 2 of the blocks, less what the boundaries cost.
        share = np.array([len(x) for x in parts]) / len(t)
        assert 0.5 < share[0] < 0.7 and 0.0 < share[1] < 0.1 and 0.05 < share[2] < 0.2, share
        assert (part == -1).mean() < 0.3
    # Each time far from a boundary is a test window under exactly 2 of the 10 rotations.
    assert test_count.max() == 2


def test_a_split_reference_with_a_vehicle_in_two_parts_holds_it_out():
    """A reference vehicle with two tracks (a gap: `id`, `id#1`) in different parts is held out
    (test over validation over train), so none of its windows can be trained on."""
    ref = {"track_id": list(range(10)), "vehicle_id": [100 + i for i in range(9)] + [100]}
    for seed in range(30):
        parts = dataset.split_by_track(np.arange(10), seed)
        p_first = next(p for p, idx in enumerate(parts) if 0 in idx)
        p_gap = next(p for p, idx in enumerate(parts) if 9 in idx)
        scene_parts = dataset.split_by_reference_vehicles(np.array([100, 100, 555]), ref, seed)
        got = {p for p, idx in enumerate(scene_parts) if 0 in idx}
        assert got == {max(p_first, p_gap)}, (seed, p_first, p_gap, got)
    with pytest.raises(dataset.DatasetError, match="3 track ids but 2 vehicle ids"):
        dataset.split_by_reference_vehicles(np.array([1]), {"track_id": [0, 1, 2], "vehicle_id": [5, 6]}, 0)
