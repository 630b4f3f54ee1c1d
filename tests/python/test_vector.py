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
