"""The native vector environment (``mpcformer.OffRampVectorEnv``: several episodes stepped in
Rust threads) against real SUMO: the same observations and rewards as ``OffRampEnv`` on the
same case, seed and actions, same-step autoreset, determinism, clear errors, the GIL released
while SUMO computes."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

import mpcformer

ACTIONS = np.array([[0.3, 0.0]] * 5 + [[0.0, -0.9]] * 10, dtype=np.float32)


@pytest.fixture
def warm(tmp_path):
    return str(tmp_path / "warm")


def test_each_environment_equals_the_single_environment_step_by_step(warm):
    v = mpcformer.OffRampVectorEnv(2, warm_states=warm)
    # Cases whose ego insertion succeeds for these seeds (case 6, v/c 0.8, does not always
    # find one yet: issue 24 note), so the comparison tests the vector env, not insertion.
    singles = [mpcformer.OffRampEnv(case=c, warm_states=warm) for c in ("case2", "case4")]
    try:
        obs, info = v.reset(options={"cases": ["case2", "case4"], "seeds": [21, 22]})
        assert list(info["case"]) == ["case2", "case4"] and obs.shape == (2, 29) and obs.dtype == np.float32
        for i, (e, seed) in enumerate(zip(singles, (21, 22))):
            assert np.array_equal(obs[i], e.reset(seed=seed)[0])
        live = [True, True]
        for k in range(1000):
            a = ACTIONS[k % len(ACTIONS)]
            obs, r, term, trunc, infos = v.step(np.stack([a, a]))
            for i, e in enumerate(singles):
                if not live[i]:
                    continue
                o1, r1, te1, tr1, i1 = e.step(a)
                assert r[i] == pytest.approx(r1, abs=1e-12), f"env {i} decision {k}"
                assert (term[i], trunc[i]) == (te1, tr1)
                if te1 or tr1:
                    # Same-step autoreset: the ended episode's last observation and info move to
                    # final_obs / final_info, obs holds the next episode's first one.
                    assert infos["_final_obs"][i]
                    assert np.array_equal(infos["final_obs"][i], o1)
                    assert infos["final_info"][i]["outcome"] == i1["outcome"]
                    assert infos["final_info"][i]["metrics"] == i1["metrics"]
                    assert infos["final_info"][i]["seed"] == (21, 22)[i]
                    live[i] = False
                else:
                    assert np.array_equal(obs[i], o1), f"env {i} decision {k}"
            if not any(live):
                break
        assert not any(live), "both episodes end within their time limit"
        assert len(set(v.sumo_pids)) == 2, "one SUMO per environment"
    finally:
        v.close()
        for e in singles:
            e.close()


def test_prefetched_episodes_equal_reset_ones_over_autoresets_and_explicit_resets(warm):
    """prefetch=True (each environment's next episode prepared on a second SUMO) gives what
    prefetch=False gives, step by step, over several same-step autoresets per environment with
    drawn cases and seeds, a reset without a seed (which takes the prefetched episode) and one
    that reseeds one environment (which drops it)."""
    rng = np.random.default_rng(3)
    actions = np.stack([np.ones(400), rng.choice([-1.0, 1.0], 400)], axis=1).astype(np.float32)
    envs = [mpcformer.OffRampVectorEnv(2, case="all", warm_states=warm, prefetch=p) for p in (True, False)]
    try:
        outs = [e.reset(seed=5) for e in envs]
        assert np.array_equal(outs[0][0], outs[1][0])
        ends = 0
        for k, a in enumerate(actions):
            if k == 150:
                outs = [e.reset() for e in envs]
                assert np.array_equal(outs[0][0], outs[1][0]) and list(outs[0][1]["seed"]) == list(outs[1][1]["seed"])
            if k == 250:
                outs = [e.reset(seed=[None, 77]) for e in envs]
                assert np.array_equal(outs[0][0], outs[1][0]) and list(outs[0][1]["seed"]) == list(outs[1][1]["seed"])
            (o0, r0, te0, tr0, i0), (o1, r1, te1, tr1, i1) = (e.step(np.stack([a, -a])) for e in envs)
            assert np.array_equal(o0, o1), f"decision {k}"
            assert np.array_equal(r0, r1) and np.array_equal(te0, te1) and np.array_equal(tr0, tr1), f"decision {k}"
            assert list(i0["case"]) == list(i1["case"]) and list(i0["seed"]) == list(i1["seed"]), f"decision {k}"
            ends += int(np.sum(te0 | tr0))
        assert ends >= 4, f"only {ends} episodes ended: the prefetched ones were barely used"
        assert all(p is not None for p in envs[0].standby_sumo_pids), envs[0].standby_sumo_pids
        assert envs[1].standby_sumo_pids == [None, None]
        assert not set(envs[0].sumo_pids) & set(envs[0].standby_sumo_pids), "a standby runs its own SUMO"
    finally:
        for e in envs:
            e.close()


def test_same_seed_same_episodes(warm):
    def run(seed: int) -> tuple[np.ndarray, list]:
        v = mpcformer.OffRampVectorEnv(2, warm_states=warm, seed_pool=[1, 2, 3])
        try:
            first, info = v.reset(seed=seed)
            drawn = list(zip(info["case"], info["seed"]))
            total = np.zeros(2)
            for k in range(60):
                _, r, _, _, infos = v.step(np.tile(ACTIONS[k % len(ACTIONS)], (2, 1)))
                total += r
                if "final_info" in infos:
                    drawn += [(f["case"], f["seed"]) for f in infos["final_info"] if f is not None]
            return np.concatenate([first.ravel(), total]), drawn
        finally:
            v.close()

    a, b = run(5), run(5)
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]
    assert all(s in (1, 2, 3) for _, s in a[1]), "seeds come from the pool"


def test_bad_input_is_a_clear_error(warm):
    with pytest.raises(ValueError, match="unknown case"):
        mpcformer.OffRampVectorEnv(2, case="case9", warm_states=warm)
    with pytest.raises(ValueError, match="at least 1"):
        mpcformer.OffRampVectorEnv(0, warm_states=warm)
    v = mpcformer.OffRampVectorEnv(2, warm_states=warm)
    try:
        with pytest.raises(RuntimeError, match="reset"):
            v.step(np.zeros((2, 2)))
        with pytest.raises(ValueError, match="unknown case"):
            v.reset(options={"cases": ["case1", "nope"], "seeds": [1, 2]})
        v.reset(options={"cases": ["case1", "case1"], "seeds": [1, 2]})
        for bad in (np.zeros((3, 2)), np.full((2, 2), 2.0), np.array([[0.0, np.nan], [0.0, 0.0]])):
            with pytest.raises(ValueError, match="outside the action space"):
                v.step(bad)
        v.step(np.zeros((2, 2)))
    finally:
        v.close()


def test_the_gil_is_released_while_the_environments_step(warm):
    """A Python thread keeps running while the main thread is inside the Rust step."""
    v = mpcformer.OffRampVectorEnv(2, warm_states=warm, seed_pool=[1])
    try:
        v.reset(seed=0)
        ticks = 0
        stop = threading.Event()

        def count() -> None:
            nonlocal ticks
            while not stop.is_set():
                ticks += 1
                time.sleep(0)

        t = threading.Thread(target=count)
        inside = 0.0
        t.start()
        before = ticks
        for _ in range(50):
            t0 = time.perf_counter()
            v._core.step(np.zeros((2, 2)))
            inside += time.perf_counter() - t0
        stop.set()
        t.join()
        # With the GIL held for the whole Rust call, the counter would get only the switch
        # interval's slices between calls (5 ms each, at most about one per call).
        assert ticks - before > 200, f"{ticks - before} ticks in {inside * 1e3:.0f} ms inside the Rust step"
    finally:
        v.close()


def test_next_step_autoreset_works_with_gymnasiums_vector_wrappers(warm):
    """autoreset_mode="next_step": the ended episode's real last observation comes back with
    terminated/truncated, the next step resets that environment (reward 0, not done); so
    Gymnasium's vector wrappers, which ask for it, run (main: same-step only, they failed)."""
    import gymnasium as gym
    from gymnasium.vector import AutoresetMode

    # Seeds whose ego insertion succeeds in case 3 (v/c 0.8: not every seed finds room yet,
    # issue 24's note).
    v = mpcformer.OffRampVectorEnv(2, case="case3", warm_states=warm, autoreset_mode="next_step", seed_pool=[1, 2, 5])
    assert v.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    single = mpcformer.OffRampEnv(case="case3", warm_states=warm)
    wrapped = gym.wrappers.vector.NormalizeObservation(v)
    try:
        _, info = wrapped.reset(seed=[1, 2])
        # Full throttle to the right: both episodes end in a collision within a few decisions.
        a = np.array([[1.0, -1.0], [1.0, -1.0]])
        s_obs, _ = single.reset(seed=int(info["seed"][0]))
        ended_at = None
        for k in range(200):
            _, r, term, trunc, infos = wrapped.step(a)
            if ended_at is None:
                s_obs, s_r, s_term, s_trunc, s_info = single.step(a[0].astype(np.float32))
                assert r[0] == pytest.approx(s_r, abs=1e-12) and (term[0], trunc[0]) == (s_term, s_trunc)
                if term[0] or trunc[0]:
                    ended_at = k
                    assert infos["crashed"][0] == s_info["crashed"] and "final_obs" not in infos
            elif k == ended_at + 1:
                assert r[0] == 0.0 and not term[0] and not trunc[0] and infos["decision"][0] == 0
                break
        assert ended_at is not None and k == ended_at + 1, "environment 0's episode ended and was reset on the next step"
    finally:
        wrapped.close()
        single.close()
    with pytest.raises(ValueError, match="autoreset_mode"):
        mpcformer.OffRampVectorEnv(2, warm_states=warm, autoreset_mode="sometimes")


def test_make_vec_uses_the_registered_vector_entry_point(warm):
    import gymnasium as gym

    v = gym.make_vec("mpcformer/OffRamp-v0", num_envs=2, vectorization_mode="vector_entry_point", case="case4", warm_states=warm)
    try:
        assert isinstance(v, mpcformer.OffRampVectorEnv) and v.max_episode_steps == 450
        obs, info = v.reset(seed=3)
        assert obs.shape == (2, 29) and list(info["seed"]) == [3, 4], "an int seed seeds environment i with seed + i"
        _, _, _, _, infos = v.step(np.zeros((2, 2)))
        assert list(infos["case"]) == ["case4", "case4"] and list(infos["decision"]) == [1, 1] and not infos["is_success"].any()
        for bad in (np.array([[0.1j, 0.0], [0.0, 0.0]]), np.array([[True, False], [False, False]])):
            with pytest.raises(ValueError, match="outside the action space"):
                v.step(bad)
    finally:
        v.close()
    with pytest.raises(ValueError, match="max_episode_steps"):
        mpcformer.OffRampVectorEnv(2, warm_states=warm, max_episode_steps=100)
