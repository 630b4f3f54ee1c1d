"""Checks that the Gymnasium environment keeps the conventions an RL user expects (issue 26),
against the real environment and real SUMO; prints ``conventions ok`` and exits 0, or names the
first check that failed and exits 1.

    .venv/bin/python scripts/check_env_conventions.py [--warm-states DIR]

What it checks: Gymnasium's ``check_env``; ``is_success`` / ``crashed`` in the final ``info``; a
collision episode's final observation has an occupied neighbour slot; ``spec.max_episode_steps``
is set (and is the scenario's limit); ``render()`` gives an (H, W, 3) uint8 picture of more than
one colour; seed 2**40 works (and is deterministic); SB3's ``make_vec_env(...,
vec_env_cls=SubprocVecEnv)`` with ``import mpcformer`` inside the main guard works;
``OffRampVectorEnv(2).reset(seed=[1, 2])`` works (and gives ``OffRampEnv``'s episodes of seeds 1
and 2); 200 PPO steps on the exported SB3 adapter run. tests/python/test_conventions.py runs each
check as a test.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np

ID = "mpcformer/OffRamp-v0"
# A collision by construction: full throttle and steering right from main lane 3 into dense
# traffic (case 3, v/c 0.8); it ends in a collision at decision 8 on this world.
COLLISION = {"case": "case3", "seed": 1, "action": (1.0, -1.0)}


def run_episode(env, action, seed: int, limit: int = 1000) -> tuple[np.ndarray, dict, int]:
    """Holds `action` from reset(seed) to the episode's end: (last observation, last info, decisions)."""
    env.reset(seed=seed)
    a = np.asarray(action, dtype=np.float32)
    for k in range(1, limit + 1):
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            return obs, info, k
    raise AssertionError(f"the episode did not end within {limit} decisions")


def check_env_passes(warm: str) -> None:
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    import mpcformer  # noqa: F401

    env = gym.make(ID, case="case4", warm_states=warm, render_mode="rgb_array")
    try:
        check_env(env.unwrapped)
    finally:
        env.close()


def check_final_info(warm: str) -> None:
    import mpcformer

    env = mpcformer.OffRampEnv(case="case4", warm_states=warm)
    try:
        _, info, _ = run_episode(env, (0.2, -0.3), seed=7)
        for key in ("is_success", "crashed", "outcome", "rewards", "case", "seed", "vc", "style", "elapsed_s"):
            assert key in info, f"the final info has no {key!r}: {sorted(info)}"
        assert info["is_success"] == (info["outcome"] == "success") and info["crashed"] == (info["outcome"] == "collision"), info
    finally:
        env.close()


def check_collision_final_observation(warm: str) -> None:
    import mpcformer
    from mpcformer.env import OBSERVATION_NAMES

    env = mpcformer.OffRampEnv(case=COLLISION["case"], warm_states=warm)
    try:
        obs, info, k = run_episode(env, COLLISION["action"], seed=COLLISION["seed"])
        assert info["outcome"] == "collision" and info["crashed"], f"expected a collision, got {info['outcome_detail']} after {k} decisions"
        present = [obs[OBSERVATION_NAMES.index(f"{s}_present")] for s in ("FV", "RV", "LFV", "LRV", "RFV", "RRV")]
        assert sum(present) >= 1, f"the collision's final observation has no neighbour: {obs.tolist()}"
        assert obs[0] > 0 and obs[4] != 0, f"the final observation's ego features look empty: {obs[:5].tolist()}"
    finally:
        env.close()


def check_max_episode_steps(warm: str) -> None:
    import gymnasium as gym

    import mpcformer  # noqa: F401

    env = gym.make(ID, case="case4", warm_states=warm)
    try:
        assert env.spec is not None and env.spec.max_episode_steps is not None, "spec.max_episode_steps is not set"
        assert env.spec.max_episode_steps == env.unwrapped.max_episode_steps, (
            f"registered {env.spec.max_episode_steps}, the scenario's limit is {env.unwrapped.max_episode_steps} decisions")
    finally:
        env.close()


def check_render(warm: str) -> None:
    import gymnasium as gym

    import mpcformer  # noqa: F401

    env = gym.make(ID, case="case3", warm_states=warm, render_mode="rgb_array")
    try:
        env.reset(seed=11)
        img = env.render()
        assert isinstance(img, np.ndarray) and img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8, (
            f"render() gave {type(img)} {getattr(img, 'shape', None)} {getattr(img, 'dtype', None)}")
        colours = np.unique(img.reshape(-1, 3), axis=0)
        assert len(colours) > 1, "render() gave a picture of one colour"
    finally:
        env.close()


def check_large_seed(warm: str) -> None:
    import mpcformer

    env = mpcformer.OffRampEnv(case="case4", warm_states=warm)
    try:
        a, info = env.reset(seed=2**40)
        assert info["seed"] == 2**40 and 0 <= info["sumo_seed"] < 2**31, info
        b, _ = env.reset(seed=2**40)
        assert np.array_equal(a, b), "seed 2**40 twice gave two first observations"
        env.step(np.zeros(2, dtype=np.float32))
    finally:
        env.close()


SUBPROC_SCRIPT = """
import numpy as np

if __name__ == "__main__":
    import mpcformer  # inside the main guard: the workers never run this line
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    env = make_vec_env({env_id!r}, n_envs=2, seed=3, vec_env_cls=SubprocVecEnv, vec_env_kwargs={vec_kwargs!r},
                       env_kwargs={{"case": "case4", "warm_states": {warm!r}}})
    obs = env.reset()
    assert obs.shape == (2, 29), obs.shape
    for _ in range(3):
        obs, rewards, dones, infos = env.step(np.zeros((2, 2), dtype=np.float32))
    env.close()
    print("subproc ok")
"""


def check_subproc_vec_env(warm: str, start_method: str = "forkserver") -> None:
    """SB3's SubprocVecEnv with ``import mpcformer`` inside the main guard: forkserver (SB3's
    default) with the plain id; spawn with the module-prefixed id (Gymnasium 1.x has no plugin
    entry points)."""
    env_id = ID if start_method == "forkserver" else f"mpcformer:{ID}"
    code = SUBPROC_SCRIPT.format(env_id=env_id, vec_kwargs={"start_method": start_method}, warm=warm)
    with tempfile.TemporaryDirectory() as d:
        script = Path(d) / "train.py"
        script.write_text(textwrap.dedent(code))
        # The child finds the same mpcformer as this process.
        pkg = str(Path(sys.modules["mpcformer"].__file__).resolve().parents[1]) if "mpcformer" in sys.modules else None
        # As a user's shell has it: no MPCFORMER_VENV (the package finds its own environment).
        env = {k: v for k, v in os.environ.items() if k != "MPCFORMER_VENV"}
        if pkg:
            env["PYTHONPATH"] = pkg + os.pathsep + env.get("PYTHONPATH", "")
        r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=d, env=env)
    assert r.returncode == 0 and "subproc ok" in r.stdout, f"SubprocVecEnv ({start_method}) failed:\n{r.stdout}\n{r.stderr[-3000:]}"


def check_vector_list_seeds(warm: str) -> None:
    import mpcformer

    v = mpcformer.OffRampVectorEnv(2, case="case4", warm_states=warm)
    single = mpcformer.OffRampEnv(case="case4", warm_states=warm)
    try:
        obs, info = v.reset(seed=[1, 2])
        assert obs.shape == (2, 29) and list(info["seed"]) == [1, 2], info
        for i, s in enumerate((1, 2)):
            assert np.array_equal(obs[i], single.reset(seed=s)[0]), f"environment {i} with seed {s} differs from OffRampEnv's"
        v.step(np.zeros((2, 2)))
    finally:
        v.close()
        single.close()


def check_ppo_on_adapter(warm: str) -> None:
    from stable_baselines3 import PPO

    from mpcformer.sb3 import OffRampSb3VecEnv

    venv = OffRampSb3VecEnv(2, case="case4", warm_states=warm, seed_pool=[1, 2, 3])
    try:
        model = PPO("MlpPolicy", venv, n_steps=50, batch_size=50, n_epochs=1, seed=0, device="cpu", verbose=0)
        model.learn(total_timesteps=200)
        assert model.num_timesteps >= 200, model.num_timesteps
    finally:
        venv.close()


CHECKS = [
    ("check_env", check_env_passes),
    ("is_success / crashed in the final info", check_final_info),
    ("a collision's final observation has a neighbour", check_collision_final_observation),
    ("spec.max_episode_steps", check_max_episode_steps),
    ("render() rgb_array", check_render),
    ("seed 2**40", check_large_seed),
    ("SubprocVecEnv, import inside the main guard", check_subproc_vec_env),
    ("OffRampVectorEnv(2).reset(seed=[1, 2])", check_vector_list_seeds),
    ("200 PPO steps on mpcformer.sb3.OffRampSb3VecEnv", check_ppo_on_adapter),
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warm-states", help="warm-state directory (default: a fresh temporary one)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        warm = args.warm_states or str(Path(tmp) / "warm")
        for name, check in CHECKS:
            try:
                check(warm)
            except Exception as e:  # noqa: BLE001 - report which check failed, then fail
                print(f"FAILED: {name}: {type(e).__name__}: {e}", file=sys.stderr)
                return 1
            print(f"ok: {name}", flush=True)
    print("conventions ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
