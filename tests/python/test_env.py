"""The Gymnasium environment over the Rust episode session, against real SUMO."""

from __future__ import annotations

import os
import signal
import time

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mpcformer

FIXED = [np.array([0.3, 0.0], dtype=np.float32)] * 5 + [np.array([0.0, -0.2], dtype=np.float32)] * 10


@pytest.fixture
def env(tmp_path):
    e = mpcformer.OffRampEnv(case="case4", warm_states=str(tmp_path / "warm"))
    yield e
    e.close()


def run_fixed(env: mpcformer.OffRampEnv, seed: int) -> tuple[np.ndarray, list[float], dict]:
    first, _ = env.reset(seed=seed)
    first = first.copy()
    rewards = []
    info: dict = {}
    # The episode ends by construction within its time limit (90 s = 450 decisions of 0.2 s):
    # at the latest it is truncated there.
    for k in range(1000):
        _, r, term, trunc, info = env.step(FIXED[k % len(FIXED)])
        rewards.append(r)
        if term or trunc:
            break
    assert term or trunc, "the episode did not end within its time limit"
    return first, rewards, info


def test_check_env_passes(env):
    check_env(env, skip_render_check=True)


def test_registered_with_gymnasium():
    e = gym.make("mpcformer/OffRamp-v0", case="case3", warm_states=None)
    try:
        obs, info = e.reset(seed=1)
        assert obs.shape == e.observation_space.shape and obs.dtype == np.float32
        assert info["case"] == "case3"
    finally:
        e.close()


def test_same_seed_same_first_observation_and_outcome(env):
    a = run_fixed(env, 7)
    b = run_fixed(env, 7)
    assert np.array_equal(a[0], b[0])
    assert a[1] == b[1]
    assert a[2]["outcome"] in ("success", "failure", "collision")
    assert a[2]["outcome"] == b[2]["outcome"] and a[2]["metrics"] == b[2]["metrics"]
    c, _ = env.reset(seed=8)
    assert not np.array_equal(a[0], c), "another seed, other traffic"


def test_action_outside_the_space_is_a_clear_error(env):
    env.reset(seed=2)
    for bad in ([2.0, 0.0], [0.0, float("nan")], [0.0]):
        with pytest.raises(ValueError, match="outside the action space"):
            env.step(np.array(bad, dtype=np.float32))
    env.step(np.zeros(2, dtype=np.float32))


def test_a_sumo_that_dies_during_step_raises_and_the_next_reset_works(env):
    env.reset(seed=3)
    os.kill(env.sumo_pid, signal.SIGKILL)
    time.sleep(0.2)
    with pytest.raises(RuntimeError, match="(?i)sumo|connection|closed|socket"):
        for _ in range(20):
            env.step(np.zeros(2, dtype=np.float32))
    obs, _ = env.reset(seed=3)
    assert obs.shape == (29,)
    env.step(np.zeros(2, dtype=np.float32))


def test_vectorised_envs_run_one_sumo_each(tmp_path):
    ws = str(tmp_path / "warm")
    v = gym.vector.SyncVectorEnv([lambda: mpcformer.OffRampEnv(case="case1", warm_states=ws) for _ in range(2)])
    try:
        obs, _ = v.reset(seed=[11, 12])
        assert obs.shape == (2, 29)
        for _ in range(5):
            obs, r, term, trunc, _ = v.step(np.zeros((2, 2), dtype=np.float32))
        assert obs.shape == (2, 29) and r.shape == (2,)
        pids = {e.unwrapped.sumo_pid for e in v.envs}
        assert len(pids) == 2
    finally:
        v.close()


def test_the_metrics_are_a_sweep_rows_metrics(env):
    """info["metrics"] holds exactly the episode metrics a sweep row records (EpisodeMetrics)."""
    from mpcformer import _mpcformer as R

    _, _, info = run_fixed(env, 11)
    m = info["metrics"]
    assert set(m) == set(R.METRIC_FIELDS)
    assert {"outcome", "duration_s", "avg_speed_mps", "headway_mean_s", "headway_band_power", "speed_samples_mps"} <= set(m)
    assert m["outcome"] in ("success", "failure_missed_exit", "failure_timeout", "collision")
    assert m["outcome"].split("_")[0] == info["outcome"]
    assert len(m["headway_band_power"]) == 5 and isinstance(m["duration_s"], float)
