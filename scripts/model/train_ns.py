"""Train the NS baseline: stable-baselines3 PPO on ``mpcformer/OffRamp-v0`` over the six cases,
then export the policy to ONNX for the Rust ``ns`` planner (models/NS_MODEL_CARD.md).

    python -m scripts.model.train_ns --out out/ns_train --timesteps 400000
    python -m scripts.model.train_ns --out out/ns_train --timesteps 600000   # resumes, trains on
    python -m scripts.model.train_ns --out out/ns_train --export models/ns_ppo.onnx

What it writes under ``--out``: ``latest.zip`` (the PPO checkpoint, saved every
``--checkpoint-every`` steps and at the end, atomically: a run killed at any moment resumes from
its last checkpoint), ``best.zip`` (the checkpoint with the best held-out score, success rate
minus collision rate, ties to the later one), ``eval.csv`` (held-out success / failure /
collision rates against training steps), ``curve.png`` (that curve), ``tb/`` (TensorBoard logs:
``tensorboard --logdir OUT/tb``), ``run.json`` (the arguments and the world it trained on).

Training episodes draw their case uniformly from the scenario's six and their seed from a pool
of ``--seed-pool`` seeds per run (1_000_000 + k), so warm states are reused; held-out episodes
use seeds 2_000_000 + k, which training never sees, ``--eval-episodes`` per case, with the
deterministic policy. Seeded: the same ``--seed`` and arguments give the same run from scratch
(a resumed run continues from the checkpoint's weights and optimiser but not from the exact
random state of the interrupted one).

Observation scaling lives inside the network (``ScaledObservation``, fixed constants), so the
exported ONNX graph takes the raw observation the Rust planner builds.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from torch import nn

ROOT = Path(__file__).resolve().parents[2]
TRAIN_SEED_BASE = 1_000_000
HELD_OUT_SEED_BASE = 2_000_000
# Observation scales (ns-obs-v1): ego v, psi, route dy, distance to the exit, height above the
# right edge; per slot present, ds, dy, dv. The lateral ones (LANE) are the road's lane width,
# from Rust (EpisodeCore.lane_width_m), never a constant here.
LANE = "lane width"
EGO_SCALE = [30.0, 0.1, LANE, 500.0, 10.0]
SLOT_SCALE = [1.0, 100.0, LANE, 10.0]


def observation_scale(lane_width_m: float | None = None) -> np.ndarray:
    """The observation's scales with the road's lane width (m) for the lateral entries. Without
    one, those entries are unset (NaN): only for rebuilding a saved policy, whose checkpoint
    holds its scales (older checkpoints' networks call this without arguments on load)."""
    from mpcformer._mpcformer import SLOTS

    if lane_width_m is None:
        lane_width_m = float("nan")
    elif not (np.isfinite(lane_width_m) and lane_width_m > 0):
        raise ValueError(f"observation_scale: the lane width must be a positive number of metres (EpisodeCore.lane_width_m), not {lane_width_m!r}")
    return np.array([lane_width_m if s == LANE else s for s in EGO_SCALE + SLOT_SCALE * SLOTS], dtype=np.float32)


def model_observation_scale(model) -> np.ndarray:
    """The scales inside a loaded PPO model's network (what its ONNX export divides by)."""
    scale = model.policy.pi_features_extractor.scale.detach().cpu().numpy().astype(np.float32)
    if not np.isfinite(scale).all():
        raise ValueError("the policy's observation scale is not set: build new policies with lane_width_m (EpisodeCore.lane_width_m)")
    return scale


def make_extractor_class():
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    class ScaledObservation(BaseFeaturesExtractor):
        """Divides the raw observation by fixed scales (part of the exported graph)."""

        def __init__(self, observation_space: gym.spaces.Box, lane_width_m: float | None = None) -> None:
            super().__init__(observation_space, features_dim=int(observation_space.shape[0]))
            # Without a lane width (rebuilding a saved policy) the lateral scales are unset until
            # the checkpoint's saved buffer replaces them on load.
            self.register_buffer("scale", torch.from_numpy(observation_scale(lane_width_m)))

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            return obs / self.scale

    return ScaledObservation


class TrainingSeeds(gym.Wrapper):
    """Each reset: a case drawn uniformly from the scenario's and a seed from the training pool."""

    def __init__(self, env: gym.Env, pool: int, seed: int) -> None:
        super().__init__(env)
        self.pool = pool
        self.rng = np.random.default_rng(seed)
        self.cases = list(env.unwrapped._core.cases)

    def reset(self, *, seed=None, options=None):
        case = self.cases[int(self.rng.integers(len(self.cases)))]
        s = TRAIN_SEED_BASE + int(self.rng.integers(self.pool))
        return self.env.reset(seed=s, options={"case": case})


def make_vec_env(num_envs: int, pool: int, warm: str):
    """``num_envs`` training episodes stepped together in Rust threads as a stable-baselines3
    VecEnv (the package's adapter, ``mpcformer.sb3.OffRampSb3VecEnv``): each reset draws a case
    uniformly and a seed from the training pool, as ``TrainingSeeds`` does for one environment."""
    from mpcformer.sb3 import OffRampSb3VecEnv

    return OffRampSb3VecEnv(num_envs, case="all", warm_states=warm, seed_pool=range(TRAIN_SEED_BASE, TRAIN_SEED_BASE + pool))


def world_description() -> dict:
    """Which world the policy trained on: hashes of the scenario and world files."""
    files = ["scenarios/offramp.toml", "scenarios/us101_world.toml"]
    out = {}
    for f in files:
        p = ROOT / f
        if p.is_file():
            out[f] = hashlib.sha256(p.read_bytes()).hexdigest()[:16]
    try:
        import subprocess

        out["git_commit"] = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    except OSError:
        pass
    return out


def evaluate(model, env, cases, episodes_per_case: int, per_case: dict | None = None, first: int = 0) -> dict:
    """Deterministic policy on held-out seeds (2_000_000 + 1000 x case index + k, k from `first`);
    rates in [0, 1] over the episodes run, mean episode length and return (the env's reward),
    and `not_run`: seeds whose ego SUMO could not insert (dense cases, issue 24), left out as a
    sweep leaves them out. `per_case`, when given, receives each case's counts."""
    counts = {"success": 0, "failure": 0, "collision": 0}
    steps = 0
    total_return = 0.0
    not_run = 0
    for ci, case in enumerate(cases):
        mine = {"success": 0, "failure": 0, "collision": 0}
        for k in range(first, first + episodes_per_case):
            try:
                obs, _ = env.reset(seed=HELD_OUT_SEED_BASE + 1000 * ci + k, options={"case": case})
            except RuntimeError as e:
                if "no room for the ego" not in str(e):
                    raise
                not_run += 1
                continue
            done = False
            info: dict = {}
            while not done:
                action, _ = model.predict(obs, deterministic=True)
                obs, r, term, trunc, info = env.step(action)
                total_return += r
                steps += 1
                done = term or trunc
            counts[info["outcome"]] += 1
            mine[info["outcome"]] += 1
        if per_case is not None:
            per_case[case] = mine
    n = max(1, sum(counts.values()))
    return {f"{k}_rate": v / n for k, v in counts.items()} | {"episodes": sum(counts.values()), "mean_decisions": steps / n,
                                                             "mean_return": total_return / n, "not_run": not_run}


def plot_curve(csv_path: Path, png_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(open(csv_path)))
    if not rows:
        return
    t = [int(r["timesteps"]) for r in rows]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for key, colour in (("success_rate", "tab:green"), ("collision_rate", "tab:red"), ("failure_rate", "tab:grey")):
        ax.plot(t, [100 * float(r[key]) for r in rows], marker="o", ms=3, color=colour, label=key.replace("_rate", ""))
    ax.set_xlabel("training steps (decisions of 0.2 s)")
    ax.set_ylabel("held-out episodes (%)")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.legend(loc="center right")
    ax.set_title(f"NS (PPO) on held-out seeds, {rows[-1]['episodes']} episodes per point")
    fig.tight_layout()
    fig.savefig(png_path, dpi=120)
    plt.close(fig)


def atomic_save(model, path: Path) -> None:
    tmp = path.with_suffix(".tmp.zip")
    model.save(str(tmp))
    os.replace(tmp, path)


def make_callback(args, out: Path, eval_env, cases):
    from stable_baselines3.common.callbacks import BaseCallback

    class EvalAndCheckpoint(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_eval = 0
            self.next_ckpt = 0
            self.best = -np.inf
            best_file = out / "best.json"
            if best_file.is_file():
                self.best = json.loads(best_file.read_text())["score"]

        def _on_training_start(self) -> None:
            t = self.model.num_timesteps
            self.next_eval = (t // args.eval_every + 1) * args.eval_every if t else args.eval_every
            self.next_ckpt = t + args.checkpoint_every
            if args.eval_at_start and not (out / "eval.csv").is_file():
                self.run_eval(t)

        def _on_step(self) -> bool:
            t = self.model.num_timesteps
            if STOP.requested or (args.stop_at is not None and time.time() >= args.stop_at):
                print(f"stopping at {t} steps ({STOP.requested or 'the --stop-at deadline'}); saving {out / 'latest.zip'}", flush=True)
                return False
            if t >= self.next_ckpt:
                atomic_save(self.model, out / "latest.zip")
                self.next_ckpt = t + args.checkpoint_every
            if t >= self.next_eval:
                self.next_eval += args.eval_every
                self.run_eval(t)
            return True

        def run_eval(self, t: int) -> None:
            t0 = time.time()
            r = evaluate(self.model, eval_env, cases, args.eval_episodes)
            for k in ("success_rate", "failure_rate", "collision_rate", "mean_decisions"):
                self.logger.record(f"held_out/{k}", r[k])
            path = out / "eval.csv"
            new = not path.is_file()
            with open(path, "a", newline="") as f:
                w = csv.writer(f)
                if new:
                    w.writerow(["timesteps", "success_rate", "failure_rate", "collision_rate", "episodes", "mean_decisions", "wall_s"])
                w.writerow([t, f"{r['success_rate']:.4f}", f"{r['failure_rate']:.4f}", f"{r['collision_rate']:.4f}", r["episodes"],
                            f"{r['mean_decisions']:.1f}", f"{time.time() - START:.0f}"])
            plot_curve(path, out / "curve.png")
            score = r["success_rate"] - r["collision_rate"]
            atomic_save(self.model, out / "latest.zip")
            if score >= self.best:
                self.best = score
                atomic_save(self.model, out / "best.zip")
                (out / "best.json").write_text(json.dumps({"score": score, "timesteps": t, **r}, indent=2) + "\n")
            print(f"[eval] steps={t} success={r['success_rate']:.2f} failure={r['failure_rate']:.2f} "
                  f"collision={r['collision_rate']:.2f} decisions/ep={r['mean_decisions']:.0f} ({time.time() - t0:.0f} s)", flush=True)

    return EvalAndCheckpoint()


START = time.time()


class StopRequest:
    """Set by SIGTERM / SIGINT: training stops at the next step and saves ``latest.zip``."""

    requested: str = ""

    def install(self) -> None:
        import signal

        def handler(signum, _frame) -> None:
            self.requested = signal.Signals(signum).name

        signal.signal(signal.SIGTERM, handler)
        signal.signal(signal.SIGINT, handler)


STOP = StopRequest()


def parse_stop_at(text: str) -> float:
    """``HH:MM`` (UTC, today, or tomorrow if already past) or an ISO time -> Unix seconds."""
    import datetime as dt

    now = dt.datetime.now(dt.timezone.utc)
    try:
        if len(text) <= 5 and ":" in text:
            h, m = (int(x) for x in text.split(":"))
            t = now.replace(hour=h, minute=m, second=0, microsecond=0)
            if t <= now:
                t += dt.timedelta(days=1)
        else:
            t = dt.datetime.fromisoformat(text)
            t = t if t.tzinfo else t.replace(tzinfo=dt.timezone.utc)
    except ValueError as e:
        raise SystemExit(f"--stop-at {text!r}: expected HH:MM (UTC) or an ISO time ({e})") from None
    return t.timestamp()


def train(args) -> None:
    import mpcformer  # noqa: F401  (registers the environment)
    from stable_baselines3 import PPO
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.utils import set_random_seed

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(args.threads)
    set_random_seed(args.seed)
    warm = args.warm_states
    if args.envs > 1:
        from stable_baselines3.common.vec_env import VecMonitor

        env = VecMonitor(make_vec_env(args.envs, args.seed_pool, warm))
        env.seed(args.seed)
    else:
        env = Monitor(TrainingSeeds(mpcformer.OffRampEnv(case="all", warm_states=warm), args.seed_pool, args.seed))
    # Samples per PPO update stay --n-steps whatever the number of environments.
    n_steps = max(1, args.n_steps // args.envs)
    eval_env = mpcformer.OffRampEnv(case="case1", warm_states=warm)
    cases = list(eval_env._core.cases)
    latest = out / "latest.zip"
    run = {"args": vars(args), "world": world_description(), "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    if latest.is_file() and not args.restart:
        model = PPO.load(str(latest), env=env, device=args.device, custom_objects={"n_steps": n_steps})
        print(f"resuming from {latest} at {model.num_timesteps} steps", flush=True)
        runs = json.loads((out / "run.json").read_text()) if (out / "run.json").is_file() else []
        runs = runs if isinstance(runs, list) else [runs]
    elif args.init_from:
        # A new run that starts from another run's weights, optimiser and step count (e.g. a
        # policy of an older world, fine-tuned on the current one); its logs and curve are new.
        model = PPO.load(args.init_from, env=env, device=args.device, custom_objects={"n_steps": n_steps})
        model.tensorboard_log = str(out / "tb")
        print(f"starting from {args.init_from} at {model.num_timesteps} steps", flush=True)
        runs = []
    else:
        model = PPO(
            "MlpPolicy", env, seed=args.seed, device=args.device, verbose=0, tensorboard_log=str(out / "tb"),
            learning_rate=args.lr, n_steps=n_steps, batch_size=args.batch_size, n_epochs=args.n_epochs,
            gamma=args.gamma, gae_lambda=0.95, clip_range=0.2, ent_coef=args.ent_coef,
            policy_kwargs={"features_extractor_class": make_extractor_class(),
                           "features_extractor_kwargs": {"lane_width_m": eval_env._core.lane_width_m},
                           "net_arch": {"pi": [64, 64], "vf": [64, 64]}, "activation_fn": nn.Tanh},
        )
        runs = []
    runs.append(run)
    (out / "run.json").write_text(json.dumps(runs, indent=2) + "\n")
    remaining = args.timesteps - model.num_timesteps
    if remaining <= 0:
        print(f"already trained for {model.num_timesteps} >= {args.timesteps} steps", flush=True)
    else:
        STOP.install()
        model.learn(total_timesteps=remaining, callback=make_callback(args, out, eval_env, cases), reset_num_timesteps=False,
                    tb_log_name="ppo", progress_bar=args.progress)
        atomic_save(model, latest)
        print(f"{'stopped' if model.num_timesteps < args.timesteps else 'done'}: {model.num_timesteps} steps, "
              f"{time.time() - START:.0f} s in this process; resume with the same command", flush=True)
    env.close()
    eval_env.close()


class DeterministicActor(nn.Module):
    """obs -> the Gaussian policy's mean action (what ``predict(deterministic=True)`` returns before clipping)."""

    def __init__(self, policy) -> None:
        super().__init__()
        self.policy = policy

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        features = self.policy.extract_features(obs, self.policy.pi_features_extractor)
        latent = self.policy.mlp_extractor.forward_actor(features)
        return self.policy.action_net(latent)


def export(checkpoint: str, path: str, note: dict) -> dict:
    """Writes the checkpoint's deterministic actor as ONNX with the policy contract's metadata."""
    from stable_baselines3 import PPO

    from mpcformer import _mpcformer as R

    from . import contract as K
    from .export import save_with_metadata

    import logging
    import warnings

    model = PPO.load(checkpoint, device="cpu")
    actor = DeterministicActor(model.policy).eval()
    example = torch.zeros(2, R.OBS_LEN)
    logging.getLogger("torch.onnx._internal.exporter._registration").setLevel(logging.ERROR)
    warnings.filterwarnings("ignore", message=".*axis name.*will not be used.*")
    prog = torch.onnx.export(actor, (example,), input_names=["obs"], output_names=["action"], opset_version=K.ONNX_OPSET,
                             dynamo=True, external_data=False, dynamic_shapes={"obs": {0: torch.export.Dim("batch", min=1, max=65536)}},
                             optimize=True, verbose=False, report=False)
    meta = {
        "schema": R.POLICY_SCHEMA, "schema_version": R.POLICY_SCHEMA_VERSION, "obs_len": R.OBS_LEN, "action_len": R.ACTION_LEN,
        "observation": R.OBSERVATION_LAYOUT, "action": R.ACTION_LAYOUT, "a_min": R.A_MIN_MPS2, "a_max": R.A_MAX_MPS2,
        "observation_scale": model_observation_scale(model).tolist(), "timesteps": int(model.num_timesteps), **note,
    }
    save_with_metadata(prog.model_proto, meta, path, "mpcformer scripts/model/train_ns.py")
    return meta


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description="Train the NS baseline (PPO) on the off-ramp environment, or export a checkpoint.")
    ap.add_argument("--out", default="out/ns_train", help="run directory (checkpoints, logs, curve)")
    ap.add_argument("--timesteps", type=int, default=400_000, help="total training steps (decisions); a rerun resumes up to it")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seed-pool", type=int, default=300, help="training seeds per run (warm states get reused)")
    ap.add_argument("--eval-every", type=int, default=10_000)
    ap.add_argument("--eval-episodes", type=int, default=3, help="held-out episodes per case per evaluation")
    ap.add_argument("--checkpoint-every", type=int, default=4096)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--n-steps", type=int, default=2048)
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--n-epochs", type=int, default=10)
    ap.add_argument("--gamma", type=float, default=0.99)
    ap.add_argument("--ent-coef", type=float, default=0.0)
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--envs", type=int, default=1, help="training environments (>1: mpcformer.OffRampVectorEnv, stepped in Rust threads); "
                    "a run may resume with another number")
    ap.add_argument("--device", default="auto", help="auto: a GPU when present, else CPU")
    ap.add_argument("--warm-states", default=str(ROOT / "out" / "warm_states"))
    ap.add_argument("--restart", action="store_true", help="ignore an existing checkpoint in --out")
    ap.add_argument("--init-from", metavar="ZIP", help="a new run (no checkpoint in --out yet) starts from this checkpoint's weights and step count")
    ap.add_argument("--eval-at-start", action="store_true", help="a held-out point before training (when --out has no eval.csv yet)")
    ap.add_argument("--stop-at", metavar="HH:MM", help="stop cleanly (checkpoint saved) at this UTC wall-clock time; SIGTERM does the same")
    ap.add_argument("--progress", action="store_true", help="progress bar (tqdm/rich) on the terminal")
    ap.add_argument("--export", metavar="ONNX", help="export --checkpoint (default OUT/best.zip) to this file and exit")
    ap.add_argument("--checkpoint", help="checkpoint to export or evaluate")
    ap.add_argument("--evaluate", type=int, metavar="N", help="evaluate --checkpoint (default OUT/best.zip) on N held-out seeds per case and exit")
    a = ap.parse_args(argv)
    a.stop_at = parse_stop_at(a.stop_at) if a.stop_at else None
    if a.evaluate:
        import mpcformer
        from stable_baselines3 import PPO

        ckpt = a.checkpoint or str(Path(a.out) / "best.zip")
        model = PPO.load(ckpt, device="cpu")
        env = mpcformer.OffRampEnv(case="case1", warm_states=a.warm_states)
        per_case: dict = {}
        # Seeds k = 100.. : held out from training and from the curve that chose best.zip.
        r = evaluate(model, env, list(env._core.cases), a.evaluate, per_case, first=100)
        env.close()
        print(f"held-out evaluation of {ckpt} ({model.num_timesteps} steps), {a.evaluate} seeds per case (k = 100..):")
        print("| case | episodes | success (%) | failure (%) | collision (%) |\n|---|---|---|---|---|")
        for case, c in per_case.items():
            n = max(1, sum(c.values()))
            print(f"| {case} | {n} | {100 * c['success'] / n:.0f} | {100 * c['failure'] / n:.0f} | {100 * c['collision'] / n:.0f} |")
        print(f"| all | {r['episodes']} | {100 * r['success_rate']:.1f} | {100 * r['failure_rate']:.1f} | {100 * r['collision_rate']:.1f} |")
        print(f"mean return {r['mean_return']:.2f} over {r['episodes']} episodes ({r['mean_decisions']:.0f} decisions each); "
              f"{r['not_run']} seeds not run (no room to insert the ego)")
        return
    if a.export:
        ckpt = a.checkpoint or str(Path(a.out) / "best.zip")
        # The world of the run that trained the checkpoint (run.json), else the current one.
        run_file = Path(ckpt).parent / "run.json"
        world = json.loads(run_file.read_text())[0]["world"] if run_file.is_file() else world_description()
        note = {"trained_on": json.dumps(world, sort_keys=True), "checkpoint": os.path.relpath(ckpt, ROOT)}
        best = Path(ckpt).with_suffix(".json")
        if best.is_file():
            note["held_out"] = json.loads(best.read_text())
        meta = export(ckpt, a.export, note)
        print(f"wrote {a.export} ({os.path.getsize(a.export)} bytes) from {ckpt} at {meta['timesteps']} steps")
        return
    train(a)


if __name__ == "__main__":
    sys.exit(main())
