"""Benchmark of the Gymnasium environment (not a timed test): environment steps per second
with 1 environment (the ratio peer, measured in the same run), 2 environments in
AsyncVectorEnv (one Python process and one SUMO each) and 2 environments in the native
``OffRampVectorEnv`` (one process, the Rust step of every environment on its own thread with the
GIL released; its default prefetch: a standby SUMO per environment prepares its next episode), and reset time with and without the warm state; where a decision's time goes
with 1 environment: Python (gymnasium wrapper, action check, reward), the Rust client's CPU
(episode step, bicycle, scene and observation, TraCI encoding; the calling thread's CPU inside
the Rust call), SUMO's CPU (its two 0.1 s steps), and the rest of the wall time (waiting for a
round trip or for a core). Last line: ``case=<c> env_steps_per_s=<x> ratio_vs_sumo_cpu=<s> sumo_cpu_rate=<m>
ratio_vs_1env=<r> reset_ms=<y> load=<l>`` (x with 2 native environments; m the rate the cores
allow from SUMO's own CPU per step with 2 native environments, cores / SUMO CPU per step, and
s = x / m; r = x over the 1-environment rate of the same run, y the median reset from the warm
state, l the 1-minute load average at the start).

    .venv/bin/python scripts/bench_env.py [--steps N] [--resets N] [--case C]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

import gymnasium as gym
import numpy as np

import mpcformer

# The case every measurement runs (--case): the rate depends on it (denser traffic, more work
# for SUMO).
CASE = "case4"


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of process `pid` (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class TimedCore:
    """Wraps an ``EpisodeCore``: wall time and this thread's CPU time inside its ``step``."""

    def __init__(self, core) -> None:
        self.core = core
        self.wall = self.cpu = 0.0

    def step(self, accel: float, lateral: float):
        w0, c0 = time.perf_counter(), time.thread_time()
        r = self.core.step(accel, lateral)
        self.cpu += time.thread_time() - c0
        self.wall += time.perf_counter() - w0
        return r

    def __getattr__(self, name: str):
        return getattr(self.core, name)


def step_breakdown(steps: int, warm: str) -> dict[str, float]:
    """Where a decision's time goes, ms per decision, one environment, resets not counted:
    wall, Python (wall outside the Rust call), Rust client CPU, SUMO CPU, and the wait (wall
    inside the Rust call that is neither the client's nor SUMO's CPU)."""
    env = mpcformer.OffRampEnv(case=CASE, warm_states=warm)
    try:
        env.reset(seed=1)
        timed = TimedCore(env._core)
        env._core = timed
        wall = sumo = 0.0
        done_steps = 0
        action = np.zeros(2, dtype=np.float32)
        while done_steps < steps:
            pid = env.sumo_pid
            w0, s0 = time.perf_counter(), cpu_s(pid)
            term = trunc = False
            k = 0
            while not (term or trunc) and done_steps + k < steps:
                _, _, term, trunc, _ = env.step(action)
                k += 1
            wall += time.perf_counter() - w0
            sumo += cpu_s(pid) - s0
            done_steps += k
            if term or trunc:
                w_reset = timed.wall
                env.reset(seed=1 + done_steps)
                timed.wall = w_reset
        ms = 1e3 / steps
        return {"wall": wall * ms, "python": (wall - timed.wall) * ms, "rust": timed.cpu * ms, "sumo": sumo * ms,
                "wait": max(0.0, timed.wall - timed.cpu - sumo) * ms}
    finally:
        env.close()


class SeedPool(gym.Wrapper):
    """Resets cycle through a few seeds, as training does with its seed pool (scripts/model/
    train_ns.py), so resets after the first round load warm states instead of simulating the
    warm-up (a vector env's autoreset would otherwise draw a new seed every episode)."""

    def __init__(self, env: gym.Env, seeds: list[int]) -> None:
        super().__init__(env)
        self.seeds = seeds
        self.k = 0

    def reset(self, *, seed=None, options=None):
        self.k += 1
        return self.env.reset(seed=self.seeds[self.k % len(self.seeds)], options=options)


CPU_PER_STEP: dict = {}


def steps_per_s(n_envs: int, steps: int, warm: str, native: bool = False, prefetch: bool = True) -> float:
    def make() -> gym.Env:
        return SeedPool(mpcformer.OffRampEnv(case=CASE, warm_states=warm), [1, 2, 3, 4])

    if native:
        venv = mpcformer.OffRampVectorEnv(n_envs, case=CASE, warm_states=warm, seed_pool=[1, 2, 3, 4], prefetch=prefetch)
    else:
        venv = gym.vector.AsyncVectorEnv([make] * n_envs) if n_envs > 1 else gym.vector.SyncVectorEnv([make])
    try:
        # The warm states of the seed pool exist before timing.
        if native:
            for s in (1, 2, 3, 4):
                venv.reset(options={"cases": [CASE] * n_envs, "seeds": [s] * n_envs})
            venv.reset(seed=0)
            # The next episodes prepared (prefetch) before timing, as in a long run's steady state.
            venv.wait_prepared()
        else:
            for _ in range(5):
                venv.reset()
        # Hold the speed in lane: episodes run to the missed exit (about 200-250 decisions), so
        # resets weigh in about as often as in training.
        action = np.zeros((n_envs, 2), dtype=np.float32)
        # Every SUMO of the run: each environment's and (prefetch) its standby's, which swap
        # roles at each reset.
        def all_sumos() -> set:
            return {p for p in venv.sumo_pids + venv.standby_sumo_pids if p is not None} if native else set()

        pids = sorted(all_sumos())
        c0, s0 = time.process_time(), [cpu_s(p) for p in pids]
        t0 = time.perf_counter()
        for _ in range(steps):
            venv.step(action)
        rate = steps * n_envs / (time.perf_counter() - t0)
        if native and sorted(all_sumos()) == pids:
            # CPU per environment step: this process (all its threads) and the SUMOs.
            CPU_PER_STEP["client"] = 1e3 * (time.process_time() - c0) / (steps * n_envs)
            CPU_PER_STEP["sumo"] = 1e3 * sum(cpu_s(p) - s for p, s in zip(pids, s0)) / (steps * n_envs)
        return rate
    finally:
        venv.close()


def vector_reset_ms(n_envs: int, resets: int, warm: str) -> float:
    """Median time (ms) to reset all `n_envs` native environments at once from their warm states."""
    venv = mpcformer.OffRampVectorEnv(n_envs, case=CASE, warm_states=warm)
    opts = {"cases": [CASE] * n_envs, "seeds": list(range(1, n_envs + 1))}
    try:
        venv.reset(options=opts)
        times = []
        for _ in range(resets):
            t0 = time.perf_counter()
            venv.reset(options=opts)
            times.append((time.perf_counter() - t0) * 1e3)
        return statistics.median(times)
    finally:
        venv.close()


def reset_ms(resets: int, warm: str | None) -> float:
    env = mpcformer.OffRampEnv(case=CASE, warm_states=warm)
    try:
        env.reset(seed=1)  # starts SUMO and (with warm states) saves the state of seed 1
        times = []
        for _ in range(resets):
            t0 = time.perf_counter()
            env.reset(seed=1)
            times.append((time.perf_counter() - t0) * 1e3)
        return statistics.median(times)
    finally:
        env.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=300, help="decisions per environment")
    ap.add_argument("--resets", type=int, default=5)
    ap.add_argument("--case", default="case4", help="the scenario case every measurement runs")
    args = ap.parse_args()
    global CASE
    CASE = args.case
    load = os.getloadavg()
    with tempfile.TemporaryDirectory() as warm:
        one = steps_per_s(1, args.steps, warm)
        two_async = steps_per_s(2, args.steps, warm)
        two_no_prefetch = steps_per_s(2, args.steps, warm, native=True, prefetch=False)
        two = steps_per_s(2, args.steps, warm, native=True)
        one_again = steps_per_s(1, args.steps, warm)
        cold = reset_ms(args.resets, None)
        hot = reset_ms(args.resets, warm)
        hot2 = vector_reset_ms(2, args.resets, warm)
        b = step_breakdown(args.steps, warm)
    # The CPU per step below is the last native run's: prefetch on (4 SUMOs).
    peer = (one + one_again) / 2
    print(f"load average at the start: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} ({os.cpu_count()} cores); at the end: "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print("| measure | value |\n|---|---|")
    print(f"| env steps/s, 1 env (one decision = 0.2 s, two SUMO steps; before / after the others) | {one:.0f} / {one_again:.0f} |")
    print(f"| env steps/s, 2 envs, AsyncVectorEnv (a process each) | {two_async:.0f} ({two_async / peer:.2f}x 1 env) |")
    print(f"| env steps/s, 2 envs, OffRampVectorEnv (Rust threads), prefetch off | {two_no_prefetch:.0f} ({two_no_prefetch / peer:.2f}x 1 env) |")
    print(f"| env steps/s, 2 envs, OffRampVectorEnv (Rust threads), prefetch on (default) | {two:.0f} ({two / peer:.2f}x 1 env) |")
    print(f"| reset, warm-up simulated (ms, median of {args.resets}) | {cold:.0f} |")
    print(f"| reset, from the warm state (ms, median of {args.resets}) | {hot:.0f} |")
    print(f"| reset of both native envs at once, from warm states (ms, median of {args.resets}) | {hot2:.0f} |")
    print(f"| one decision, 1 env (ms): wall / Python / Rust client CPU / SUMO CPU / wait | {b['wall']:.2f} / {b['python']:.2f} / "
          f"{b['rust']:.2f} / {b['sumo']:.2f} / {b['wait']:.2f} |")
    sumo_rate = None
    if CPU_PER_STEP:
        cpu = CPU_PER_STEP["client"] + CPU_PER_STEP["sumo"]
        sumo_rate = 1e3 * os.cpu_count() / CPU_PER_STEP["sumo"]
        print(f"| CPU per env step, 2 native envs (ms): client (all threads) / SUMO | "
              f"{CPU_PER_STEP['client']:.2f} / {CPU_PER_STEP['sumo']:.2f} |")
        print(f"| the rate {os.cpu_count()} free cores allow from SUMO's CPU alone / from SUMO's and the client's (steps/s) | "
              f"{sumo_rate:.0f} / {1e3 * os.cpu_count() / cpu:.0f} |")
    ratio = f" ratio_vs_sumo_cpu={two / sumo_rate:.2f} sumo_cpu_rate={sumo_rate:.0f}" if sumo_rate else ""
    print(f"case={CASE} env_steps_per_s={two:.0f}{ratio} ratio_vs_1env={two / peer:.2f} reset_ms={hot:.0f} load={load[0]:.2f}")


if __name__ == "__main__":
    main()
