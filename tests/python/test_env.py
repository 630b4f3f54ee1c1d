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


# --- Issue 26: the conventions an RL user expects -------------------------------------------


def hold(env, action, seed: int) -> tuple[list[np.ndarray], list[float], list[dict], bool, bool]:
    """Holds `action` from reset(seed) to the end: observations (first included), rewards,
    infos, and the last (terminated, truncated)."""
    obs, info = env.reset(seed=seed)
    seen, rewards, infos = [obs.copy()], [], [info]
    a = np.asarray(action, dtype=np.float32)
    for _ in range(1000):
        obs, r, term, trunc, info = env.step(a)
        seen.append(obs.copy())
        rewards.append(r)
        infos.append(info)
        if term or trunc:
            return seen, rewards, infos, term, trunc
    raise AssertionError("no end within 1000 decisions")


def test_a_time_out_is_truncated_without_penalty_and_its_last_observation_is_real(tmp_path):
    """The issue's case: case 3, seed 11, a[0] = -1 held: a standstill until the time limit.
    main gave -36.8 (worse than a crash) and a last observation with route_dy 0, h_right 0 and
    every slot empty."""
    from mpcformer.env import OBSERVATION_NAMES

    env = mpcformer.OffRampEnv(case="case3", warm_states=str(tmp_path / "warm"))
    try:
        seen, rewards, infos, term, trunc = hold(env, [-1.0, 0.0], seed=11)
        assert trunc and not term and infos[-1]["outcome_detail"] == "failure_timeout"
        assert len(rewards) == env.max_episode_steps == mpcformer.MAX_EPISODE_STEPS
        assert infos[-1]["rewards"]["terminal"] == 0.0
        # At a standstill the last observation is the one before (the ego has not moved),
        # neighbours included, not an empty one.
        last, before = seen[-1], seen[-2]
        np.testing.assert_allclose(last[:5], before[:5], atol=1e-3)
        assert last[OBSERVATION_NAMES.index("route_dy")] < -3.0 and last[OBSERVATION_NAMES.index("y_above_edge")] > 3.0
        assert sum(last[OBSERVATION_NAMES.index(f"{s}_present")] for s in ("FV", "RV", "LFV", "LRV", "RFV", "RRV")) >= 1
        total = sum(rewards)
        assert -env.reward_weights["collision"] < total < -8.0, total
    finally:
        env.close()


def test_the_reward_bound_holds_step_by_step(tmp_path):
    """Every decision's costs stay within reward_bounds' per-decision bound, the lanes to go
    within MAX_LANES_AWAY, under the most costly actions (full throttle and full braking in turn,
    the lateral target swinging), and the return of a standstill beats a crash."""
    from mpcformer.env import MAX_LANES_AWAY, lanes_to_go

    env = mpcformer.OffRampEnv(case="case4", warm_states=str(tmp_path / "warm"))
    try:
        bound = env.reward_bounds()
        assert bound["decision_cost_max"] == pytest.approx(0.06) and bound["episode_cost_max"] == pytest.approx(27.0)
        assert bound["collision_never_pays_below_cost"] == pytest.approx(5.0)
        obs, _ = env.reset(seed=5)
        worst = 0.0
        for k in range(env.max_episode_steps):
            a = np.array([1.0 if (k // 3) % 2 else -1.0, 1.0 if (k // 7) % 2 else -1.0], dtype=np.float32)
            obs, _, term, trunc, info = env.step(a)
            cost = -(info["rewards"]["speed"] + info["rewards"]["comfort"])
            assert 0.0 <= cost <= bound["decision_cost_max"] + 1e-6, (k, info["rewards"])
            assert 0.0 <= lanes_to_go(obs, env._core.lane_width_m) <= MAX_LANES_AWAY + 1e-6
            worst = max(worst, cost)
            if term or trunc:
                break
        assert worst > 0.5 * bound["decision_cost_max"], "the actions did not come near the bound"
    finally:
        env.close()


def test_reward_weights_and_desired_speed_are_options_with_clear_errors(tmp_path):
    ws = str(tmp_path / "warm")
    a = mpcformer.OffRampEnv(case="case4", warm_states=ws)
    b = mpcformer.OffRampEnv(case="case4", warm_states=ws, reward_weights={"comfort": 0.0, "speed": 0.1}, desired_speed_mps=10.0)
    try:
        assert a.reward_weights == dict(mpcformer.env.DEFAULT_REWARD_WEIGHTS)
        a.reset(seed=3)
        b.reset(seed=3)
        for _ in range(10):
            act = np.array([0.5, 0.0], dtype=np.float32)
            oa, _, _, _, ia = a.step(act)
            ob, _, _, _, ib = b.step(act)
            assert np.array_equal(oa, ob), "the reward options do not change the episode"
            assert ia["rewards"]["progress"] == ib["rewards"]["progress"]
            assert ib["rewards"]["comfort"] == 0.0 and ia["rewards"]["comfort"] < 0.0
            assert ia["v_des"] == a._core.speed_limit_mps and ib["v_des"] == 10.0
            assert ib["rewards"]["speed"] == pytest.approx(-0.1 * min(1.0, abs(float(ob[0]) - 10.0) / 10.0))
    finally:
        a.close()
        b.close()
    for bad, match in (({"comfrot": 1.0}, "unknown term"), ({"speed": -1.0}, ">= 0"), ({"collision": float("nan")}, ">= 0"),
                       ({"success": True}, ">= 0")):
        with pytest.raises(ValueError, match=match):
            mpcformer.OffRampEnv(case="case4", warm_states=ws, reward_weights=bad)
    for bad in (0.0, -3.0, float("inf"), "15"):
        with pytest.raises(ValueError, match="desired_speed_mps"):
            mpcformer.OffRampEnv(case="case4", warm_states=ws, desired_speed_mps=bad)


def test_the_reward_uses_the_planners_desired_speed_rule(tmp_path):
    """Issue 28: the reward's v_des is the planners' one rule (RoadFacts::desired_speed_mps in
    Rust): the road's speed limit by default (US-101: 65 mph), the scenario's number where it
    names one, and a constructor's number capped at the limit by the same rule."""
    ws = str(tmp_path / "warm")
    root = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
    text = open(os.path.join(root, "scenarios", "offramp.toml")).read()
    assert 'ego_desired_speed_mps = "limit"' in text
    text = text.replace('world = "us101_world.toml"', f'world = "{os.path.join(root, "scenarios", "us101_world.toml")}"')
    twelve = tmp_path / "twelve.toml"
    twelve.write_text(text.replace('ego_desired_speed_mps = "limit"', "ego_desired_speed_mps = 12.0"))
    envs = {"default": mpcformer.OffRampEnv(case="case4", warm_states=ws),
            "scenario 12": mpcformer.OffRampEnv(case="case4", warm_states=ws, scenario=str(twelve)),
            "option 40": mpcformer.OffRampEnv(case="case4", warm_states=ws, desired_speed_mps=40.0)}
    try:
        for name, e in envs.items():
            _, info = e.reset(seed=3)
            limit = e._core.speed_limit_mps
            assert limit == pytest.approx(65 * 0.44704, abs=0.01), f"{name}: US-101's limit: {limit}"
            want = 12.0 if name == "scenario 12" else limit
            assert info["v_des"] == want, f"{name}: {info['v_des']} != {want}"
            for _ in range(5):
                obs, _, _, _, info = e.step(np.array([0.2, 0.0], dtype=np.float32))
                assert info["v_des"] == want
                weight = mpcformer.env.DEFAULT_REWARD_WEIGHTS["speed"]
                assert info["rewards"]["speed"] == pytest.approx(-weight * min(1.0, abs(float(obs[0]) - want) / want)), name
    finally:
        for e in envs.values():
            e.close()


def test_info_has_the_episode_facts_every_step(env):
    obs, info = env.reset(seed=4)
    keys = {"case", "seed", "sumo_seed", "vc", "style", "mix", "elapsed_s", "decision", "outcome", "is_success", "crashed", "rewards",
            "v_des"}
    assert keys <= set(info) and info["case"] == "case4" and info["vc"] == 0.4 and info["style"] == "normal"
    assert env.unwrapped.current_case == "case4" and env.unwrapped.vc == 0.4 and env.unwrapped.style == "normal"
    for k in range(1, 6):
        _, r, _, _, info = env.step(np.zeros(2, dtype=np.float32))
        assert keys <= set(info) and info["decision"] == k and info["outcome"] is None and not info["is_success"]
        assert info["elapsed_s"] == pytest.approx(0.2 * k) and env.elapsed_s == info["elapsed_s"]
        assert r == pytest.approx(sum(info["rewards"].values()))


def test_seeds_of_the_whole_gymnasium_range_map_into_sumos(env):
    from mpcformer import _mpcformer as R
    from mpcformer.env import sumo_seed

    assert R.MAX_SUMO_SEED == 2**31 - 1
    assert [sumo_seed(s) for s in (0, 5, 2**31 - 1)] == [0, 5, 2**31 - 1], "seeds in SUMO's range are unchanged"
    big = [2**31, 2**31 + 5, 2**40, 2**64 + 3, 10**30]
    mapped = [sumo_seed(s) for s in big]
    assert all(0 <= m <= R.MAX_SUMO_SEED for m in mapped) and len(set(mapped)) == len(big)
    assert mapped == [sumo_seed(s) for s in big], "deterministic"
    with pytest.raises(ValueError, match="negative"):
        sumo_seed(-1)
    _, info = env.reset(seed=2**31 + 5)
    assert info["seed"] == 2**31 + 5 and info["sumo_seed"] == sumo_seed(2**31 + 5)
    # The Rust core refuses what SUMO would (main crashed SUMO: "'2147483653' is not a valid integer").
    with pytest.raises(ValueError, match="outside SUMO's range"):
        env.unwrapped._core.reset("case4", 2**31 + 5)


def test_a_seed_pool_draws_every_unseeded_reset_from_the_pool(tmp_path):
    e = mpcformer.OffRampEnv(case="all", warm_states=str(tmp_path / "warm"), seed_pool=[11, 12])
    try:
        def drawn(seed: int) -> list:
            out = [e.reset(seed=seed)[1]]
            out += [e.reset()[1] for _ in range(4)]
            return [(i["case"], i["seed"]) for i in out]

        a, b = drawn(3), drawn(3)
        assert a == b and {s for _, s in a} <= {11, 12} and len({c for c, _ in a}) > 1
    finally:
        e.close()
    with pytest.raises(ValueError, match="empty"):
        mpcformer.OffRampEnv(case="case4", warm_states=None, seed_pool=[])


def test_the_observation_layout_is_exported_and_normalisation_uses_the_shipped_policys_scales(tmp_path):
    import json

    import onnx

    from mpcformer import _mpcformer as R

    names = mpcformer.OBSERVATION_NAMES
    assert len(names) == R.OBS_LEN == 29 and len(set(names)) == 29
    assert names[:5] == ("v", "psi", "route_dy", "to_exit", "y_above_edge") and names[5:9] == ("FV_present", "FV_ds", "FV_dy", "FV_dv")
    assert "ego(v, psi, route_dy, to_exit, y_above_edge) + 6 slots(present, ds, dy, dv)" in R.OBSERVATION_LAYOUT
    meta = json.loads({p.key: p.value for p in onnx.load(os.path.join(os.path.dirname(__file__), "..", "..", "models", "ns_ppo.onnx")).metadata_props}["mpcformer"])
    ws = str(tmp_path / "warm")
    raw = mpcformer.OffRampEnv(case="case4", warm_states=ws)
    scaled = gym.make("mpcformer/OffRamp-v0", case="case4", warm_states=ws, normalize_obs=True)
    try:
        assert raw.observation_names == names and scaled.unwrapped.observation_names == names
        scale = mpcformer.env.observation_scale(raw._core.lane_width_m)
        np.testing.assert_allclose(scale, np.array(meta["observation_scale"], dtype=np.float32), rtol=1e-6)
        o1, _ = raw.reset(seed=2)
        o2, _ = scaled.reset(seed=2)
        np.testing.assert_allclose(o2, o1 / scale, rtol=1e-6)
    finally:
        raw.close()
        scaled.close()


def test_complex_and_bool_actions_are_refused(env):
    env.reset(seed=2)
    for bad in (np.array([0.1 + 0j, 0.0]), np.array([True, False]), [0.1j, 0.0], np.array(["0.1", "0"])):
        with pytest.raises(ValueError, match="outside the action space"):
            env.step(bad)
    env.step(np.array([0, 0], dtype=np.int64))  # integers are real numbers


def test_render_rgb_array_draws_the_ego_its_neighbours_lanes_and_the_exit(tmp_path):
    from mpcformer import render as P

    env = mpcformer.OffRampEnv(case="case3", warm_states=str(tmp_path / "warm"), render_mode="rgb_array")
    try:
        env.reset(seed=11)
        img = env.render()
        assert img.shape == (P.HEIGHT_PX, P.WIDTH_PX, 3) and img.dtype == np.uint8
        colours = {tuple(c) for c in np.unique(img.reshape(-1, 3), axis=0)}
        assert {P.GRASS, P.ASPHALT, P.LINE, P.EGO, P.SLOT, P.OTHER} <= colours, colours
        # The ego at its place: BEHIND_M from the left, in the middle row band.
        cy, cx = P.HEIGHT_PX // 2, int(P.BEHIND_M * P.PX_PER_M)
        assert tuple(img[cy, cx]) == P.EGO
        # The shipped NS policy drives to the ramp: the picture of the episode's last step
        # shows the ego on the off-ramp lane (drawn in its own colour) and the ramp's start.
        from stable_baselines3 import PPO

        policy = PPO.load(os.path.join(os.path.dirname(__file__), "..", "..", "models", "ns_ppo.zip"), device="cpu")
        for seed in (22, 23, 25):  # case 4 seeds the policy brings to the ramp
            obs, _ = env.reset(seed=seed, options={"case": "case4"})
            for _ in range(1000):
                obs, _, term, trunc, info = env.step(policy.predict(obs, deterministic=True)[0])
                if term or trunc:
                    break
            if info["is_success"]:
                break
        assert info["is_success"] and not info["crashed"], "the NS policy reached the ramp in none of 3 seeds"
        last = env.render()
        is_colour = lambda c: (last == np.array(c, dtype=np.uint8)).all(axis=2)  # noqa: E731
        assert is_colour(P.EGO).any() and is_colour(P.OFF_RAMP).any() and is_colour(P.EXIT).any()
    finally:
        env.close()
    with pytest.raises(ValueError, match="render_mode"):
        mpcformer.OffRampEnv(case="case3", warm_states=None, render_mode="ascii")


def test_human_render_without_a_display_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ValueError, match="needs a display"):
        mpcformer.OffRampEnv(case="case3", warm_states=None, render_mode="human")


def test_the_warm_state_cache_lives_in_the_user_cache_directory_and_is_capped(tmp_path, monkeypatch):
    from mpcformer.env import WarmCache

    monkeypatch.delenv("MPCFORMER_WARM_STATES", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    e = mpcformer.OffRampEnv(case="case4")
    try:
        for s in (1, 2, 3):
            e.reset(seed=s)
    finally:
        e.close()
    d = tmp_path / "xdg" / "mpcformer" / "warm_states"
    states = sorted(d.glob("*.state.xml.gz"))
    assert len(states) == 3 and len(list(d.glob("*.key"))) == 3, sorted(p.name for p in d.iterdir())
    # Oldest first: make the first one the oldest.
    os.utime(states[0], (1, 1))
    oldest = states[0]
    size = sum(p.stat().st_size for p in d.iterdir())
    cache = WarmCache(str(d), max_mb=(size - 1) / 1e6, min_age_s=0.0)
    assert cache.trim() >= 1
    assert not oldest.exists() and not oldest.with_name(oldest.name.replace(".state.xml.gz", ".key")).exists()
    assert cache.size_bytes() <= 0.9 * cache.max_bytes
    # Overridable: MPCFORMER_WARM_STATES names another directory, "off" none.
    monkeypatch.setenv("MPCFORMER_WARM_STATES", str(tmp_path / "mine"))
    assert mpcformer.env._default_warm_states() == str(tmp_path / "mine")
    monkeypatch.setenv("MPCFORMER_WARM_STATES", "off")
    assert mpcformer.env._default_warm_states() is None
    with pytest.raises(ValueError, match="cache_max_mb"):
        WarmCache(str(d), max_mb=0)
    monkeypatch.setenv("MPCFORMER_WARM_STATES_MAX_MB", "lots")
    with pytest.raises(ValueError, match="MPCFORMER_WARM_STATES_MAX_MB"):
        mpcformer.env.default_cache_max_mb()
