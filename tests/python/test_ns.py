"""The NS baseline across the Rust/Python boundary: the shipped policy's ONNX file run by the Rust
`ns` planner against the Python (stable-baselines3) policy it was exported from, the
observation the planner sees in a sweep's episode against the environment's, and the export
path of scripts/model/train_ns.py. Real SUMO, real ONNX Runtime (through `ort`), real files."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

import mpcformer
from mpcformer import _mpcformer as R

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
POLICY_ONNX = os.path.join(ROOT, "models", "ns_ppo.onnx")
POLICY_ZIP = os.path.join(ROOT, "models", "ns_ppo.zip")


def observations(n: int, seed: int) -> np.ndarray:
    """Observations from real episodes (case 3, a fixed action sequence) plus random ones around them."""
    env = mpcformer.OffRampEnv(case="case3", warm_states=None)
    try:
        obs, _ = env.reset(seed=seed)
        rows = [obs]
        rng = np.random.default_rng(seed)
        while len(rows) < n // 2:
            obs, _, term, trunc, _ = env.step(rng.uniform(-1, 1, size=2).astype(np.float32))
            rows.append(obs)
            if term or trunc:
                obs, _ = env.reset(seed=seed + len(rows))
                rows.append(obs)
    finally:
        env.close()
    real = np.stack(rows)
    noisy = real + rng.normal(0.0, 1.0, size=real.shape).astype(np.float32) * np.abs(real).mean(axis=0)
    return np.concatenate([real, noisy]).astype(np.float32)


def test_rust_ns_planner_and_python_policy_give_the_same_action():
    from stable_baselines3 import PPO

    obs = observations(120, seed=21)
    rust = R.NsPolicy(POLICY_ONNX).act(obs.ravel().tolist()).reshape(-1, 2)
    python, _ = PPO.load(POLICY_ZIP, device="cpu").predict(obs, deterministic=True)
    assert rust.shape == python.shape == (len(obs), 2)
    np.testing.assert_allclose(rust, python, atol=1e-5, rtol=0)
    assert np.ptp(python[:, 0]) > 1e-3, "the policy answers differently to different observations"


def test_export_writes_the_contract_and_the_rust_side_reads_it(tmp_path):
    from stable_baselines3 import PPO

    from scripts.model import train_ns

    out = str(tmp_path / "p.onnx")
    meta = train_ns.export(POLICY_ZIP, out, {"trained_on": "test"})
    assert meta["schema"] == R.POLICY_SCHEMA and meta["observation"] == R.OBSERVATION_LAYOUT
    with open(out + ".json") as f:
        assert json.load(f)["action"] == R.ACTION_LAYOUT
    obs = observations(20, seed=5)
    got = R.NsPolicy(out).act(obs.ravel().tolist()).reshape(-1, 2)
    want, _ = PPO.load(POLICY_ZIP, device="cpu").predict(obs, deterministic=True)
    np.testing.assert_allclose(got, want, atol=1e-5, rtol=0)


def test_a_file_that_is_not_a_policy_is_refused_with_the_mismatches_named():
    with pytest.raises(ValueError, match=r"does not match the contract \(models/README.md section 8\)(.|\n)*input `obs`: missing"):
        R.NsPolicy(os.path.join(ROOT, "models", "test", "tiny.onnx"))
    with pytest.raises(ValueError, match="no such file"):
        R.NsPolicy(os.path.join(ROOT, "models", "absent.onnx"))


def test_environment_observation_equals_what_the_ns_planner_sees_in_a_sweep_episode(tmp_path):
    """The sweep's episode (EpisodeRunner::run with the ns planner) and the environment stepped
    with the same policy's actions on the same seed: the same observations, bit for bit, and
    the same outcome."""
    ws = str(tmp_path / "warm")
    core = R.EpisodeCore(os.path.join(ROOT, "scenarios", "offramp.toml"), ws)
    try:
        seen, metrics = core.run_ns_planner("case2", 77, POLICY_ONNX)
    finally:
        core.close()
    assert len(seen) > 5
    policy = R.NsPolicy(POLICY_ONNX)
    env = mpcformer.OffRampEnv(case="case2", warm_states=ws)
    try:
        obs, _ = env.reset(seed=77)
        got = [obs.copy()]
        info: dict = {}
        done = False
        while not done:
            obs, _, term, trunc, info = env.step(policy.act(obs.tolist()))
            done = term or trunc
            if not done:
                got.append(obs.copy())
    finally:
        env.close()
    assert len(got) == len(seen)
    for k, (a, b) in enumerate(zip(got, seen)):
        assert np.array_equal(a, np.asarray(b, dtype=np.float32)), f"decision {k}: env {a} != planner {b}"
    assert info["metrics"] == metrics


def test_training_checkpoints_and_resumes(tmp_path):
    """A run stopped after its budget resumes from its checkpoint to a larger one (real SUMO)."""
    from stable_baselines3 import PPO

    from scripts.model import train_ns

    out = tmp_path / "run"
    common = ["--out", str(out), "--n-steps", "64", "--batch-size", "32", "--n-epochs", "1", "--eval-every", "1000000000",
              "--checkpoint-every", "64", "--warm-states", str(tmp_path / "warm"), "--seed-pool", "3"]
    train_ns.main(common + ["--timesteps", "128"])
    assert PPO.load(str(out / "latest.zip"), device="cpu").num_timesteps == 128
    train_ns.main(common + ["--timesteps", "256"])
    assert PPO.load(str(out / "latest.zip"), device="cpu").num_timesteps == 256
    runs = json.loads((out / "run.json").read_text())
    assert len(runs) == 2 and runs[1]["args"]["timesteps"] == 256
    assert any((out / "tb").iterdir()), "TensorBoard logs written"


def test_training_stops_cleanly_and_resumes_with_two_native_environments(tmp_path):
    """--stop-at in the past stops at once with a checkpoint; a run started --init-from another
    run's checkpoint keeps its step count; --envs 2 (OffRampVectorEnv) resumes it with the same
    samples per update (real SUMO)."""
    from stable_baselines3 import PPO

    from scripts.model import train_ns

    first, second = tmp_path / "first", tmp_path / "second"
    common = ["--n-steps", "64", "--batch-size", "32", "--n-epochs", "1", "--eval-every", "1000000000",
              "--checkpoint-every", "64", "--warm-states", str(tmp_path / "warm"), "--seed-pool", "3"]
    train_ns.main(["--out", str(first), "--timesteps", "64"] + common)
    train_ns.main(["--out", str(second), "--init-from", str(first / "latest.zip"), "--envs", "2", "--timesteps", "192"] + common)
    m = PPO.load(str(second / "latest.zip"), device="cpu")
    assert m.num_timesteps == 192 and m.n_envs == 2 and m.n_steps == 32
    # A deadline already past: stops at the first step and saves the checkpoint it reached.
    train_ns.main(["--out", str(second), "--envs", "2", "--timesteps", "100000", "--stop-at", "2000-01-01T00:00:00"] + common)
    assert PPO.load(str(second / "latest.zip"), device="cpu").num_timesteps <= 194

