"""``OffRampVectorEnv``: several off-ramp episodes (one SUMO each) as one
``gymnasium.vector.VectorEnv``, stepped natively: one call into Rust steps every environment on
its own thread with the GIL released (``mpcformer._mpcformer.VecEpisodeCore``), so the SUMOs
compute at the same time, with no worker processes and no pipes (what keeps
``gymnasium.vector.AsyncVectorEnv`` over ``OffRampEnv`` from scaling: a Python process per
environment, each decision pickled through a pipe). Observation, action, reward and ``info``
are ``OffRampEnv``'s (``mpcformer.env``, the same functions), per environment; environment i
reset with seed s_i gives the episodes ``OffRampEnv`` reset with s_i gives.

Seeds: ``reset(seed=s)`` seeds environment i with s + i (Gymnasium's vector convention),
``reset(seed=[s0, s1, ...])`` with its own seed each (None: unseeded). Each environment has its
own generator, which draws its later episodes (case for ``case="all"``, seed from
``seed_pool`` or any): the same seeds give the same episodes.

Autoreset (``autoreset_mode``): ``"same_step"`` (default; what ``mpcformer.sb3`` and SB3 use):
when an episode ends, ``step`` resets that environment at once (all ended ones together, in
parallel) and returns the new episode's first observation; the ended episode's last observation
and info are in ``infos["final_obs"]`` / ``infos["final_info"]`` (masked by
``infos["_final_obs"]``). ``"next_step"`` (Gymnasium's default, what its vector wrappers such as
``NormalizeObservation`` ask for): the ended episode's last observation is returned as is, and
the next ``step`` resets that environment instead of stepping it (its action ignored, reward 0,
not terminated).

Prefetch (``prefetch=True``, the default): each environment keeps a second session (its own
SUMO) that starts its next episode in the background as soon as the current one has started, so
an autoreset swaps to it instead of every environment waiting for one environment's reset (40-400
ms: the warm state loaded, the ego inserted; a vector step waits for its slowest environment).
The next episode is drawn from the environment's generator when the current one starts instead
of when it ends: the same draws in the same order, so the same seeds give the same episodes with
or without it. It costs a second SUMO per environment (memory, and the CPU of the preparation,
which runs while the environments step); ``prefetch=False`` turns it off.

An environment whose SUMO dies (or whose step fails otherwise) ends its episode alone: it is
``truncated`` with a zero reward, its info's ``error`` (``infos["error"]``, masked by
``infos["_error"]``, and in same-step mode also ``final_info["error"]``) names the cause, and it
is reset on a fresh SUMO like any ended episode; the other environments' episodes go on. A
reset that fails twice raises.
"""

from __future__ import annotations

from typing import Any, Optional, Sequence, Union

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv

from mpcformer._mpcformer import VecEpisodeCore
from mpcformer.env import (
    OBS_LEN,
    OBSERVATION_NAMES,
    WarmCache,
    _default_scenario,
    _default_warm_states,
    check_reward_weights,
    check_seed_pool,
    default_cache_max_mb,
    draw_episode,
    install_exit_cleanup,
    lanes_to_go,
    observation_scale,
    step_reward,
    style_of,
    sumo_seed,
)

ZERO_TERMS = {"progress": 0.0, "speed": 0.0, "comfort": 0.0, "terminal": 0.0}


class OffRampVectorEnv(VectorEnv):
    """``num_envs`` off-ramp episodes stepped together in Rust threads (see the module docs).
    Options as ``OffRampEnv``'s (no rendering), plus `autoreset_mode` ("same_step" or
    "next_step") and `max_episode_steps` (``gym.make_vec`` passes the registered one: it must
    equal the scenario's time limit in decisions, which is where the limit lives)."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 2, case: str = "all", scenario: Optional[str] = None, warm_states: Optional[str] = "default",
                 seed_pool: Optional[Sequence[int]] = None, reward_weights: Optional[dict] = None,
                 desired_speed_mps: Optional[float] = None, normalize_obs: bool = False,
                 autoreset_mode: Union[str, AutoresetMode] = AutoresetMode.SAME_STEP, max_episode_steps: Optional[int] = None,
                 cache_max_mb: Optional[float] = None, render_mode: Optional[str] = None, prefetch: bool = True) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r}: OffRampVectorEnv does not render (OffRampEnv does)")
        modes = {"same_step": AutoresetMode.SAME_STEP, "next_step": AutoresetMode.NEXT_STEP,
                 AutoresetMode.SAME_STEP: AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP: AutoresetMode.NEXT_STEP}
        mode = modes.get(autoreset_mode)
        if mode is None:
            raise ValueError(f"autoreset_mode {autoreset_mode!r}: expected 'same_step' or 'next_step' (or gymnasium's AutoresetMode)")
        if desired_speed_mps is not None and not (isinstance(desired_speed_mps, (int, float)) and np.isfinite(desired_speed_mps)
                                                  and desired_speed_mps > 0):
            raise ValueError(f"desired_speed_mps = {desired_speed_mps!r}: expected a positive number of m/s (or None for the scenario's rule)")
        self.reward_weights = check_reward_weights(reward_weights)
        self.seed_pool = check_seed_pool(seed_pool)
        ws = _default_warm_states() if warm_states == "default" else warm_states
        install_exit_cleanup()
        self._cache = WarmCache(ws, default_cache_max_mb() if cache_max_mb is None else float(cache_max_mb))
        self._core = VecEpisodeCore(str(scenario or _default_scenario()), int(num_envs), ws)
        self.cases = list(self._core.cases)
        if case != "all" and case not in self.cases:
            raise ValueError(f"unknown case {case!r} (the scenario has: {', '.join(self.cases)})")
        if max_episode_steps is not None and int(max_episode_steps) != self._core.max_decisions:
            raise ValueError(f"max_episode_steps = {max_episode_steps}: the scenario's time limit is {self._core.max_decisions} "
                             "decisions (change it in the scenario file, episode.time_limit_s)")
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.autoreset_mode = mode
        self.case = case
        self.desired_speed_setting_mps = None if desired_speed_mps is None else float(desired_speed_mps)
        self.normalize_obs = bool(normalize_obs)
        self._scale = observation_scale(self._core.lane_width_m)
        self.num_envs = int(num_envs)
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(OBS_LEN,), dtype=np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self._lanes_to_go = np.zeros(self.num_envs)
        self._v = np.zeros(self.num_envs)
        self._decision = np.zeros(self.num_envs, dtype=int)
        self._episodes: list[dict] = [{} for _ in range(self.num_envs)]
        self._rngs: list[Optional[np.random.Generator]] = [None] * self.num_envs
        self.prefetch = bool(prefetch)
        # Each environment's next episode (case, seed), drawn when the current one started and
        # being prepared on its standby session (module docs, "Prefetch").
        self._next: list[Optional[tuple[str, int]]] = [None] * self.num_envs
        self._pending_reset = np.zeros(self.num_envs, dtype=bool)
        self._started = False

    observation_names = OBSERVATION_NAMES

    @property
    def max_episode_steps(self) -> int:
        """Decisions of the time limit (the scenario's)."""
        return self._core.max_decisions

    def _rng(self, i: int) -> np.random.Generator:
        if self._rngs[i] is None:
            self._rngs[i], _ = gym.utils.seeding.np_random(None)
        return self._rngs[i]

    def _v_des(self) -> list[float]:
        # The planners' rule, in Rust (as OffRampEnv.v_des).
        return list(self._core.desired_speed_with(self.desired_speed_setting_mps))

    def _observe(self, obs: np.ndarray) -> np.ndarray:
        return obs / self._scale if self.normalize_obs else obs

    def _info(self, i: int, outcome: Optional[str], terms: Optional[dict], v_des: float) -> dict:
        return {**self._episodes[i], "elapsed_s": self._elapsed[i], "decision": int(self._decision[i]), "outcome": outcome,
                "is_success": outcome == "success", "crashed": outcome == "collision", "rewards": terms or dict(ZERO_TERMS),
                "v_des": v_des}

    def _reset_envs(self, indices: list[int], cases: list[str], seeds: list[int]) -> tuple[np.ndarray, list]:
        facts = {c: self._core.case_facts(c) for c in set(cases)}
        obs, outcomes = self._core.reset(indices, cases, [sumo_seed(s) for s in seeds])
        for _ in indices:
            self._cache.after_reset()
        if self.prefetch:
            # The next episode of each, drawn now (in the order the resets would draw it).
            for i in indices:
                self._next[i] = draw_episode(self._rng(i), self.case, self.cases, self.seed_pool, None)
            nxt = [self._next[i] for i in indices]
            self._core.prepare(indices, [c for c, _ in nxt], [sumo_seed(s) for _, s in nxt])
        for k, i in enumerate(indices):
            f = facts[cases[k]]
            self._lanes_to_go[i] = lanes_to_go(obs[k], self._core.lane_width_m)
            self._v[i] = float(obs[k][0])
            self._decision[i] = 0
            self._episodes[i] = {"case": cases[k], "seed": seeds[k], "sumo_seed": sumo_seed(seeds[k]), "vc": f["vc"],
                                 "mix": dict(f["mix"]), "style": style_of(f["mix"])}
        return obs, outcomes

    def _draw(self, i: int, seed: Optional[int] = None) -> tuple[str, int]:
        """Environment i's next episode: the one drawn in advance (prefetch) if any and no
        `seed` is given, else a draw from its generator."""
        if seed is None and self._next[i] is not None:
            drawn, self._next[i] = self._next[i], None
            return drawn
        return draw_episode(self._rng(i), self.case, self.cases, self.seed_pool, seed)

    def reset(self, *, seed: Optional[Union[int, Sequence[Optional[int]]]] = None, options: Optional[dict] = None) -> tuple[np.ndarray, dict]:
        """Resets every environment. `seed` an int (environment i gets seed + i) or one seed (or
        None) per environment; ``options={"cases": [...], "seeds": [...]}`` (one each per
        environment) sets the episodes directly, otherwise they are drawn (module docs)."""
        if seed is None:
            seeds: list[Optional[int]] = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = [None if s is None else int(s) for s in seed]
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset: {len(seeds)} seeds for {self.num_envs} environments")
        for i, s in enumerate(seeds):
            if s is not None:
                self._rngs[i], _ = gym.utils.seeding.np_random(s)
                self._next[i] = None
        options = options or {}
        drawn = [self._draw(i, None if self.seed_pool is not None else s) for i, s in enumerate(seeds)]
        cases = list(options.get("cases") or [c for c, _ in drawn])
        episode_seeds = [int(s) for s in (options.get("seeds") or [s for _, s in drawn])]
        if len(cases) != self.num_envs or len(episode_seeds) != self.num_envs:
            raise ValueError(f"reset options: {len(cases)} cases and {len(episode_seeds)} seeds for {self.num_envs} environments")
        for c in cases:
            if c not in self.cases:
                raise ValueError(f"unknown case {c!r} (the scenario has: {', '.join(self.cases)})")
        obs, outcomes = self._reset_envs(list(range(self.num_envs)), cases, episode_seeds)
        self._elapsed = list(self._core.elapsed_s)
        self._pending_reset[:] = False
        self._started = True
        v_des = self._v_des()
        infos = [self._info(i, outcomes[i], None, v_des[i]) for i in range(self.num_envs)]
        return self._observe(obs), self._batch_infos(infos)

    def _batch_infos(self, infos: list[dict]) -> dict:
        """Gymnasium's vector info layout: each key an array over environments, with its
        ``_key`` mask."""
        out: dict = {}
        for i, info in enumerate(infos):
            out = self._add_info(out, info, i)
        return out

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        obs, rewards, terminated, truncated, infos, finals = self.step_lists(actions)
        out = self._batch_infos(infos)
        if any(f is not None for f in finals):
            final_obs = np.full(self.num_envs, None, dtype=object)
            final_info = np.full(self.num_envs, None, dtype=object)
            mask = np.zeros(self.num_envs, dtype=bool)
            for i, f in enumerate(finals):
                if f is not None:
                    final_obs[i], final_info[i], mask[i] = f[0], f[1], True
            out |= {"final_obs": final_obs, "_final_obs": mask, "final_info": final_info, "_final_info": mask}
        return obs, rewards, terminated, truncated, out

    def step_lists(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[dict], list[Optional[tuple]]]:
        """``step`` with the infos as one dict per environment and, for same-step autoreset,
        each ended episode's (last observation, info) (None for the others): what
        ``mpcformer.sb3`` hands to stable-baselines3 without Gymnasium's batching."""
        if not self._started:
            raise RuntimeError("call reset before step")
        raw = np.asarray(actions)
        if raw.dtype.kind not in "fiu":
            raise ValueError(f"actions {actions!r} ({raw.dtype}) are outside the action space {self.action_space}: real numbers only")
        a = raw.astype(np.float64)
        if a.shape != (self.num_envs, 2) or not (np.isfinite(a).all() and (np.abs(a) <= 1.0).all()):
            raise ValueError(f"actions {actions!r} are outside the action space {self.action_space}")
        pending = np.flatnonzero(self._pending_reset).tolist()
        # Each environment's desired speed where its decision is made (the planners' rule).
        v_des = self._v_des()
        obs, outcomes, errors = self._core.step(np.ascontiguousarray(a), pending)
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        self._elapsed = list(self._core.elapsed_s)
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        finals: list[Optional[tuple]] = [None] * self.num_envs
        ended = []
        for i, outcome in enumerate(outcomes):
            if i in pending:
                continue
            self._decision[i] += 1
            if errors[i] is not None:
                # This environment's step failed (its SUMO died): its episode ends here, alone.
                truncated[i] = True
                infos[i] = self._info(i, None, None, v_des[i]) | {"error": errors[i], "metrics": None}
                ended.append(i)
                continue
            detail = None
            metrics = None
            if outcome is not None:
                metrics = self._core.finish(i)
                detail = metrics["outcome"] if metrics else outcome
            terms, self._lanes_to_go[i], terminated[i], truncated[i] = step_reward(
                self._lanes_to_go[i], self._v[i], obs[i], outcome, detail, v_des[i], self._core.lane_width_m,
                self._core.planning_interval_s, self.reward_weights)
            self._v[i] = float(obs[i][0])
            rewards[i] = sum(terms.values())
            infos[i] = self._info(i, outcome, terms, v_des[i])
            if outcome is not None:
                infos[i] |= {"outcome_detail": detail, "metrics": metrics}
                ended.append(i)
        obs = self._observe(obs)
        self._pending_reset[:] = False
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            resets = ended
            for i in ended:
                finals[i] = (obs[i].copy(), infos[i])
        else:
            # Next-step autoreset: the environments that ended last step start their next episode now.
            resets = pending
            self._pending_reset[ended] = True
        if resets:
            drawn = [self._draw(i) for i in resets]
            first, first_outcomes = self._reset_envs(resets, [c for c, _ in drawn], [s for _, s in drawn])
            obs[resets] = self._observe(first)
            self._elapsed = list(self._core.elapsed_s)
            v_now = self._v_des()
            for k, i in enumerate(resets):
                infos[i] = self._info(i, first_outcomes[k], None, v_now[i])
        for i, e in enumerate(errors):
            if e is not None and i not in pending:
                infos[i]["error"] = e
        return obs, rewards, terminated, truncated, infos, finals

    def wait_prepared(self) -> None:
        """Waits until every environment's next episode is prepared (prefetch; for timing a
        steady state: otherwise the preparations run beside the first steps)."""
        self._core.wait_prepared()

    @property
    def standby_sumo_pids(self) -> list[Optional[int]]:
        """Process ids of the environments' standby SUMOs (prefetch; None where there is none)."""
        return list(self._core.standby_sumo_pids)

    @property
    def sumo_pids(self) -> list[Optional[int]]:
        """Process ids of the environments' SUMOs (None before the first reset)."""
        return list(self._core.sumo_pids)

    def close_extras(self, **kwargs: Any) -> None:
        core = getattr(self, "_core", None)  # None when the constructor failed
        if core is not None:
            core.close()
