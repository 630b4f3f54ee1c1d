"""``OffRampVectorEnv``: several off-ramp episodes (one SUMO each) as one
``gymnasium.vector.VectorEnv``, stepped natively: one call into Rust steps every environment on
its own thread with the GIL released (``mpcformer._mpcformer.VecEpisodeCore``), so the SUMOs
compute at the same time, with no worker processes and no pipes (what keeps
``gymnasium.vector.AsyncVectorEnv`` over ``OffRampEnv`` from scaling: a Python process per
environment, each decision pickled through a pipe). Observation, action and reward are
``OffRampEnv``'s (``mpcformer.env``, the same functions), per environment.

Autoreset is ``SAME_STEP``: when an episode ends, ``step`` resets that environment at once (all
ended ones together, in parallel) and returns the new episode's first observation; the ended
episode's last observation and info are in ``infos["final_obs"]`` / ``infos["final_info"]``
(masked by ``infos["_final_obs"]``). Each reset draws the case (``case="all"``: one of the
scenario's, uniformly) and the seed (from ``seed_pool`` when given, else any) from the vector
env's generator, seeded by ``reset(seed=...)``: the same seed gives the same episodes.

An environment whose SUMO dies (or whose step fails otherwise) ends its episode alone: it is
``truncated`` with a zero reward, ``infos["error"]`` (masked by ``infos["_error"]``) and its
``final_info["error"]`` name the cause, and it is reset at once on a fresh SUMO like any ended
episode; the other environments' episodes go on. A reset that fails twice raises.
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv

from mpcformer._mpcformer import VecEpisodeCore
from mpcformer.env import OBS_LEN, _default_scenario, _default_warm_states, install_exit_cleanup, lanes_to_go, step_reward


class OffRampVectorEnv(VectorEnv):
    """``num_envs`` off-ramp episodes stepped together in Rust threads (see the module docs)."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 2, case: str = "all", scenario: Optional[str] = None, warm_states: Optional[str] = "default",
                 seed_pool: Optional[Sequence[int]] = None) -> None:
        ws = _default_warm_states() if warm_states == "default" else warm_states
        install_exit_cleanup()
        self._core = VecEpisodeCore(str(scenario or _default_scenario()), int(num_envs), ws)
        self.cases = list(self._core.cases)
        if case != "all" and case not in self.cases:
            raise ValueError(f"unknown case {case!r} (the scenario has: {', '.join(self.cases)})")
        if seed_pool is not None and len(seed_pool) == 0:
            raise ValueError("seed_pool is empty")
        self.case = case
        self.seed_pool = None if seed_pool is None else [int(s) for s in seed_pool]
        self.num_envs = int(num_envs)
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(OBS_LEN,), dtype=np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self._lanes_to_go = np.zeros(self.num_envs)
        self._episodes: list[dict] = [{} for _ in range(self.num_envs)]
        self._started = False

    def _draw(self) -> tuple[str, int]:
        case = self.cases[int(self.np_random.integers(len(self.cases)))] if self.case == "all" else self.case
        if self.seed_pool is not None:
            seed = self.seed_pool[int(self.np_random.integers(len(self.seed_pool)))]
        else:
            seed = int(self.np_random.integers(0, 2**31 - 1))
        return case, seed

    def _reset_envs(self, indices: list[int], cases: list[str], seeds: list[int]) -> np.ndarray:
        obs, outcomes = self._core.reset(indices, cases, seeds)
        for k, i in enumerate(indices):
            self._lanes_to_go[i] = lanes_to_go(obs[k], self._core.lane_width_m)
            self._episodes[i] = {"case": cases[k], "seed": seeds[k], "outcome": outcomes[k]}
        return obs

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None) -> tuple[np.ndarray, dict]:
        """Resets every environment: ``options={"cases": [...], "seeds": [...]}`` (one each per
        environment) sets them, otherwise they are drawn (module docs)."""
        super().reset(seed=seed)
        options = options or {}
        drawn = [self._draw() for _ in range(self.num_envs)]
        cases = list(options.get("cases") or [c for c, _ in drawn])
        seeds = [int(s) for s in (options.get("seeds") or [s for _, s in drawn])]
        if len(cases) != self.num_envs or len(seeds) != self.num_envs:
            raise ValueError(f"reset options: {len(cases)} cases and {len(seeds)} seeds for {self.num_envs} environments")
        obs = self._reset_envs(list(range(self.num_envs)), cases, seeds)
        self._started = True
        return obs, {"case": np.array(cases, dtype=object), "seed": np.array(seeds)}

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        if not self._started:
            raise RuntimeError("call reset before step")
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 2) or not (np.isfinite(a).all() and (np.abs(a) <= 1.0).all()):
            raise ValueError(f"actions {actions!r} are outside the action space {self.action_space}")
        # Each environment's desired speed where its decision is made (the planners' rule).
        v_des = self._core.desired_speed_mps
        obs, outcomes, errors = self._core.step(np.ascontiguousarray(a))
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        infos: dict = {}
        ended = []
        if any(e is not None for e in errors):
            infos["error"] = np.array(errors, dtype=object)
            infos["_error"] = np.array([e is not None for e in errors])
        for i, outcome in enumerate(outcomes):
            if errors[i] is not None:
                # This environment's step failed (its SUMO died): its episode ends here, alone.
                truncated[i] = True
                ended.append((i, {"outcome": None, "error": errors[i], "metrics": None,
                                  "case": self._episodes[i]["case"], "seed": self._episodes[i]["seed"]}))
                continue
            detail = None
            info: dict = {"outcome": outcome}
            if outcome is not None:
                metrics = self._core.finish(i)
                info["metrics"] = metrics
                info |= {"case": self._episodes[i]["case"], "seed": self._episodes[i]["seed"]}
                detail = metrics["outcome"] if metrics else outcome
                ended.append((i, info))
            rewards[i], self._lanes_to_go[i], terminated[i], truncated[i] = step_reward(
                self._lanes_to_go[i], obs[i], outcome, detail, float(a[i, 0]), v_des[i], self._core.lane_width_m)
        if ended:
            indices = [i for i, _ in ended]
            final_obs = np.full(self.num_envs, None, dtype=object)
            final_info = np.full(self.num_envs, None, dtype=object)
            mask = np.zeros(self.num_envs, dtype=bool)
            for i, info in ended:
                final_obs[i], final_info[i], mask[i] = obs[i].copy(), info, True
            drawn = [self._draw() for _ in indices]
            obs[indices] = self._reset_envs(indices, [c for c, _ in drawn], [s for _, s in drawn])
            infos |= {"final_obs": final_obs, "_final_obs": mask, "final_info": final_info, "_final_info": mask}
        return obs, rewards, terminated, truncated, infos

    @property
    def sumo_pids(self) -> list[Optional[int]]:
        """Process ids of the environments' SUMOs (None before the first reset)."""
        return list(self._core.sumo_pids)

    def close_extras(self, **kwargs: Any) -> None:
        core = getattr(self, "_core", None)  # None when the constructor failed
        if core is not None:
            core.close()
