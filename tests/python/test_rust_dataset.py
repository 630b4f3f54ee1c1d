"""The Python loader on a dataset written by the Rust `dataset` layer.

tests/fixtures/rust_dataset/ comes from tests/dataset_windows.rs (`rust_written_fixture_is_current`):
a constructed recording on the US-101 corridor, ego `e` in main lane 2 accelerating at 0.5 m/s^2,
samples at t = 4, 5, 6 s. Needs numpy only.
"""

import os

import numpy as np

from scripts.model import dataset as D

HERE = os.path.dirname(os.path.abspath(__file__))
FIXTURE = os.path.join(HERE, "..", "fixtures", "rust_dataset")


def test_rust_written_dataset_loads_and_means_what_rust_says():
    man, a = D.load(FIXTURE)
    assert man["source"] == "constructed" and man["num_samples"] == 3 and man["horizon_steps"] == 25
    # Ego controls: a = 0.5 m/s^2, no steering (the loader already checked the recovery formula).
    np.testing.assert_allclose(a["u_ego"][..., 0], 0.5, atol=1e-3)
    assert np.all(a["u_ego"][..., 1] == 0.0)
    # Sample 0 has all six neighbours; the leaver (slot 4, LRV) has ground truth for 9 steps.
    assert a["mask"][0].all()
    assert a["future_valid"][0, :, 4].tolist() == [True] * 9 + [False] * 16
    # Sample 2: the leaver is gone, its slot is empty.
    assert not a["mask"][2, 4]
    # History is relative to the ego now; the current step's ds is 0 for the ego.
    assert a["traj"][0, 0, 19, 0] == 0.0 and a["traj"][0, 0, 19, 5] == 1.0
    # The extra length array the Rust side writes is ignored by the loader but present.
    assert np.load(os.path.join(FIXTURE, "length_m.npy")).shape == (3, 7)
    tr, va, te = D.split_by_track(a["track_id"], 0)
    assert len(tr) + len(va) + len(te) == 3
