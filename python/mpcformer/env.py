"""``OffRampEnv``: the paper's off-ramp task (three consecutive lane changes from main lane 3 to
the Cahuenga off-ramp of US-101, Section III.B) as a ``gymnasium.Env``, served by the same Rust
episode session the sweep runs (``mpcformer::episode::EpisodeRunner``: same scenario file,
world, cases, seeds, outcome classification, SUMO through TraCI). One environment owns one
SUMO; vectorised training runs several (``gymnasium.vector.AsyncVectorEnv``).

State, action and reward follow Ye et al. 2020 ("Automated Lane Change Strategy using Proximal
Policy Optimization-based Deep Reinforcement Learning", arXiv 2002.02667: the ego's own
kinematics plus the leaders and followers around it as relative positions and speeds, a
continuous action, a reward of efficiency, comfort/lateral and safety terms with a terminal
collision penalty), adapted to this task:

- Observation (29 floats, float32): the ego's speed (m/s), heading to the road (rad), the route
  lane's centre minus the ego's lateral position (m: 0 on the lane the route wants, about
  -3.66 per lane still to cross), the distance to the off-ramp's start (m) and the height above
  the road's right edge (m); then for each of the six neighbour slots of the paper's Fig. 3
  (FV, RV, LFV, LRV, RFV, RRV, the same slots the MPC planners get from the one scene builder)
  present (0/1), ds, dy, dv relative to the ego (m, m, m/s), an empty slot reading
  (0, +-neighbour range, 0, 0). Adapted: [17] observes one target lane for one change; three
  changes need the route's remaining lateral distance and the distance to the ramp.
- Action: Box(2) in [-1, 1] (the NS action of ``mpcformer::planner::ns::NsAction``, applied in
  Rust exactly as the ``ns`` planner applies it in sweeps): a[0] the longitudinal acceleration
  scaled onto [-6, 0] m/s^2 below 0 and [0, 3] above (0 holds the speed), lowered where it would
  take the ego above the road's speed limit by the next decision (a speed governor, as the MPC's
  speed bound and PAS's IDM have; ``NsAction::governed_accel_mps2``); a[1] the lateral target relative to the centre of the ego's lane
  in lane widths (-1: the centre of the lane to the right, +1: to the left; kept half a lane
  inside the road), which the project's one lane-keeping law (``LateralController``, also PAS's)
  turns into a front-wheel angle. Both are held over one planning interval (0.2 s, two 0.1 s SUMO
  steps) through the same kinematic bicycle the MPC planners drive. Adapted: [17] decides when
  and how to make one lane change; here a[1] held at -1 makes one change after another, and the
  policy decides when (gaps) and how fast (a[0]). ``step_control`` of the Rust session takes a
  raw (a, delta_f) instead, for other controllers.
- Reward per decision: progress (lanes still to cross before minus after the decision, from
  the route-lane offset: about +1 per lane change towards the exit, -1 for one away; a
  potential-based shaping, so it sums to the net lanes crossed), efficiency -0.02 |v - v_des| /
  v_des, comfort -0.01 (a / 3 m/s^2)^2; terminal +10 on success, -20 on collision, -10 on a
  missed exit or the time limit. The per-decision costs over a whole 90 s episode (450
  decisions) stay below 14, so ending an episode by a collision never pays. These weights are
  this project's: [17]'s full text (its weights, jerk term and hyper-parameters) could not be
  read here (only its abstract was found), so they follow its structure (efficiency, comfort,
  safety with a terminal collision penalty), not its numbers.

``reset(seed=..., options={"case": ...})`` (default case: the constructor's; ``case="all"``
draws one of the scenario's cases per reset from the environment's generator). ``step`` returns
``terminated`` for success, collision and a missed exit and ``truncated`` for the time limit;
``info["outcome"]`` is "success" / "failure" / "collision" and, at the end, ``info["metrics"]``
holds what a sweep row records as the episode's metrics: the same keys
(``_mpcformer.METRIC_FIELDS``) and values, the outcome by its detailed name
("failure_timeout", ...), None for what does not exist. An action outside the space raises ``ValueError``; a SUMO that
dies raises ``RuntimeError`` naming the cause, and the next ``reset`` starts a new SUMO. SIGTERM
and SIGHUP kill the SUMOs and remove the temporary folders before the process ends
(``install_exit_cleanup``).
"""

from __future__ import annotations

import os
import signal
import threading
from pathlib import Path
from typing import Any, Optional

import gymnasium as gym
import numpy as np

from mpcformer._mpcformer import A_MAX_MPS2, A_MIN_MPS2, EGO_FEATURES, SLOT_FEATURES, SLOTS, EpisodeCore, clean_up_before_exit

_EXIT_SIGNALS = (signal.SIGTERM, signal.SIGHUP)
_cleanup_installed = False


def install_exit_cleanup() -> None:
    """On SIGTERM or SIGHUP, kill this process's SUMOs and remove the environments' temporary
    folders before the process dies of the signal (its default effect, which runs no cleanup).
    Installed by the environments' constructors, on the main thread, for signals whose handler
    is still the default: a program with its own handler keeps it (and should ``close()`` its
    environments there). Python runs the handler between bytecodes of the main thread, so at
    most one environment call later."""
    global _cleanup_installed
    if _cleanup_installed or threading.current_thread() is not threading.main_thread():
        return
    _cleanup_installed = True

    def handler(signum: int, frame: Any) -> None:
        clean_up_before_exit()
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)

    for sig in _EXIT_SIGNALS:
        if signal.getsignal(sig) is signal.SIG_DFL:
            signal.signal(sig, handler)

OBS_LEN = EGO_FEATURES + SLOTS * SLOT_FEATURES


def check_action(action: Any, space: gym.spaces.Box) -> np.ndarray:
    """The action as float32 (2,), or ValueError (what ``space.contains`` checks, without its
    per-call overhead: a tenth of a step)."""
    a = np.asarray(action, dtype=np.float32)
    if a.shape != (2,) or not (np.isfinite(a).all() and (np.abs(a) <= 1.0).all()):
        raise ValueError(f"action {action!r} is outside the action space {space}")
    return a


def lanes_to_go(obs: np.ndarray, lane_width_m: float) -> float:
    """Lanes still to cross, from the route-lane offset (obs[2], m) and the corridor's lane
    width (m, ``EpisodeCore.lane_width_m``: the road's, from Rust)."""
    return abs(float(obs[2])) / lane_width_m


def step_reward(before: float, obs: np.ndarray, outcome: Optional[str], detail: Optional[str], a0: float, v_des: float,
                lane_width_m: float) -> tuple[float, float, bool, bool]:
    """The reward of one decision (module docs) and the lanes to go after it, with
    (terminated, truncated): `before` the lanes to go before it, `obs` the observation after it,
    `outcome` / `detail` the episode's outcome and its detail once it ended, `a0` the action's
    acceleration component in [-1, 1], `v_des` the ego's desired speed (m/s), `lane_width_m`
    the corridor's lane width (m)."""
    # As NsAction::accel_mps2 (for the comfort term; Rust applies the action itself).
    accel = a0 * (A_MAX_MPS2 if a0 >= 0 else -A_MIN_MPS2)
    # The last observation of an ended episode has no route offset: progress counts only
    # for a success (the ego is on the ramp), never for a crash.
    after = lanes_to_go(obs, lane_width_m) if outcome is None else (0.0 if outcome == "success" else before)
    reward = (before - after) - 0.02 * abs(float(obs[0]) - v_des) / v_des - 0.01 * (accel / 3.0) ** 2
    terminated = truncated = False
    if outcome is not None:
        reward += 10.0 if outcome == "success" else -20.0 if outcome == "collision" else -10.0
        truncated = (detail or outcome) == "failure_timeout"
        terminated = not truncated
    return reward, after, terminated, truncated


def _default_scenario() -> Path:
    env = os.environ.get("MPCFORMER_SCENARIO")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / "scenarios" / "offramp.toml"


def _default_warm_states() -> Optional[str]:
    d = os.environ.get("MPCFORMER_WARM_STATES")
    if d == "off":
        return None
    return d or str(Path(__file__).resolve().parents[2] / "out" / "warm_states")


class OffRampEnv(gym.Env):
    """The off-ramp episode as a Gymnasium environment (see the module docs)."""

    metadata = {"render_modes": []}

    def __init__(self, case: str = "case1", scenario: Optional[str] = None, warm_states: Optional[str] = "default") -> None:
        super().__init__()
        ws = _default_warm_states() if warm_states == "default" else warm_states
        install_exit_cleanup()
        self._core = EpisodeCore(str(scenario or _default_scenario()), ws)
        if case != "all" and case not in self._core.cases:
            raise ValueError(f"unknown case {case!r} (the scenario has: {', '.join(self._core.cases)})")
        self.case = case
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(OBS_LEN,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._episode_seed = 0
        self._lanes_to_go = 0.0

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        case = (options or {}).get("case", self.case)
        if case == "all":
            case = self._core.cases[int(self.np_random.integers(0, len(self._core.cases)))]
        # Without a seed, the next one from the env's own generator (seeded by the last seed).
        self._episode_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        obs, outcome = self._core.reset(case, self._episode_seed)
        self._lanes_to_go = lanes_to_go(obs, self._core.lane_width_m)
        return obs, {"case": case, "seed": self._episode_seed, "outcome": outcome}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        a = check_action(action, self.action_space)
        # The desired speed where the decision is made (the planners' rule, from Rust).
        v_des = self.v_des
        obs, outcome = self._core.step(float(a[0]), float(a[1]))
        info: dict = {"outcome": outcome}
        detail = None
        if outcome is not None:
            metrics = self._core.finish()
            info["metrics"] = metrics
            detail = metrics["outcome"] if metrics else outcome
        reward, self._lanes_to_go, terminated, truncated = step_reward(self._lanes_to_go, obs, outcome, detail, float(a[0]), v_des, self._core.lane_width_m)
        return obs, float(reward), terminated, truncated, info

    @property
    def v_des(self) -> float:
        """The ego's desired speed (m/s) at the current planning instant: the planners' rule
        (the scenario's setting capped at the road's speed limit), computed in Rust."""
        return self._core.desired_speed_mps

    @property
    def sumo_pid(self) -> Optional[int]:
        """Process id of this environment's SUMO (None before the first reset)."""
        return self._core.sumo_pid

    def close(self) -> None:
        self._core.close()
