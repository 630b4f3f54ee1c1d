"""``OffRampEnv``: the paper's off-ramp task (three consecutive lane changes from main lane 3 to
the Cahuenga off-ramp of US-101, Section III.B) as a ``gymnasium.Env``, served by the same Rust
episode session the sweep runs (``mpcformer::episode::EpisodeRunner``: same scenario file,
world, cases, seeds, outcome classification, SUMO through TraCI). One environment owns one
SUMO; ``mpcformer.OffRampVectorEnv`` steps several in Rust threads.

State, action and reward follow Ye et al. 2020 ("Automated Lane Change Strategy using Proximal
Policy Optimization-based Deep Reinforcement Learning", arXiv 2002.02667: the ego's own
kinematics plus the leaders and followers around it as relative positions and speeds, a
continuous action, a reward of efficiency, comfort/lateral and safety terms with a terminal
collision penalty), adapted to this task:

- Observation (29 floats, float32, names in ``OBSERVATION_NAMES``): the ego's speed (m/s),
  heading to the road (rad), the route lane's centre minus the ego's lateral position (m: 0 on
  the lane the route wants, about -3.66 per lane still to cross), the distance to the
  off-ramp's start (m) and the height above the road's right edge (m); then for each of the
  six neighbour slots of the paper's Fig. 3 (FV, RV, LFV, LRV, RFV, RRV, the same slots the MPC
  planners get from the one scene builder) present (0/1), ds, dy, dv relative to the ego (m, m,
  m/s), an empty slot reading (0, +-neighbour range, 0, 0). The observation that ends an
  episode is the real one of the step it ended on (neighbours included), so a learner that
  bootstraps from it after a time-out sees the true state. ``normalize_obs=True`` divides it by
  the shipped NS policy's scales (``observation_scale``). Adapted: [17] observes one target
  lane for one change; three changes need the route's remaining lateral distance and the
  distance to the ramp.
- Action: Box(2) in [-1, 1] (the NS action of ``mpcformer::planner::ns::NsAction``, applied in
  Rust exactly as the ``ns`` planner applies it in sweeps): a[0] the longitudinal acceleration
  scaled onto [-6, 0] m/s^2 below 0 and [0, 3] above (0 holds the speed), lowered where it would
  take the ego above the road's speed limit by the next decision (``NsAction::governed_accel_mps2``);
  a[1] the lateral target relative to the centre of the ego's lane in lane widths (-1: the
  centre of the lane to the right, +1: to the left; kept half a lane inside the road), which
  the project's one lane-keeping law (``LateralController``) turns into a front-wheel angle.
  Both are held over one planning interval (0.2 s, two 0.1 s SUMO steps) through the kinematic
  bicycle the MPC planners drive. Real numbers only: complex, boolean and non-finite actions are
  refused with ``ValueError``.
- Reward per decision (weights ``reward_weights``, defaults ``DEFAULT_REWARD_WEIGHTS``, the NS
  baseline's): ``progress`` x (lanes still to cross before minus after the decision; about +1
  per lane change towards the exit, -1 away; potential-based, so it sums to the net lanes
  crossed), ``- speed`` x min(1, |v - v_des| / v_des), ``- comfort`` x (a / 3 m/s^2)^2 with a
  the acceleration the ego really had over the decision (m/s^2, from its speeds: 0 at a
  standstill whatever was commanded, the governor's cut included); terminal ``+ success`` on
  reaching the ramp, ``- collision`` on a collision, ``- missed_exit`` on passing the exit.
  The time limit is a truncation without penalty (time is not in the observation, so a
  time-out penalty would not be Markov; Gymnasium's convention).
- Bound (``reward_bounds``; tests/python/test_env.py checks it on the real env): a decision's
  costs are at most ``speed + 4 comfort`` (|a| <= 6 m/s^2; 0.06 with the defaults), so an
  episode's at most ``max_decisions`` times that (27 over 450 decisions). The progress terms
  of any stretch sum to the lanes to go at its start minus at its end, within
  ``MAX_LANES_AWAY`` (5) lanes. So a collision pays less than every collision-free
  continuation whenever ``collision > missed_exit + progress x 5 + the continuation's costs``:
  with the defaults (20 > 10 + 5 + costs) for every continuation whose costs stay below 5
  (about 80 decisions of the worst costs), not for every one (up to 27). Concretely, holding
  a[0] = -1 from the start (a standstill until the time limit, 0.02 per decision) returns about
  -9, against about -20 for a crash (main's reward: -36.8, worse than crashing).

``reset(seed=..., options={"case": ...})``: the case is the constructor's (``case="all"``: one
of the scenario's drawn per reset from the environment's generator); the episode's seed is
``seed`` when given, else drawn from ``seed_pool`` (when given) or from the generator. Any
non-negative Python int is a seed: those below 2**31 go to SUMO unchanged, larger ones through
``sumo_seed`` (deterministic). ``step`` returns ``terminated`` for success, collision and a
missed exit and ``truncated`` for the time limit (``max_episode_steps`` decisions, also
registered with Gymnasium). ``info`` every step: ``case``, ``seed``, ``sumo_seed``, ``vc``,
``style``, ``mix``, ``elapsed_s``, ``decision``, ``outcome`` (None while running, then
"success" / "failure" / "collision"), ``is_success``, ``crashed``, ``rewards`` (the terms of
this step's reward), ``v_des``; at the end also ``outcome_detail`` and ``metrics`` (what a sweep
row records: the same keys, ``_mpcformer.METRIC_FIELDS``, and values). ``render_mode="rgb_array"``:
``render()`` draws the corridor around the ego from above (``mpcformer.render``);
``render_mode="human"``: SUMO runs as ``sumo-gui``. A SUMO that dies raises ``RuntimeError``
naming the cause, and the next ``reset`` starts a new SUMO. SIGTERM
and SIGHUP kill the SUMOs and remove the temporary folders before the process ends
(``install_exit_cleanup``).
"""

from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

import gymnasium as gym
import numpy as np

from mpcformer._mpcformer import (
    EGO_FEATURES,
    MAX_SUMO_SEED,
    SLOT_FEATURES,
    SLOT_NAMES,
    SLOTS,
    EpisodeCore,
    clean_up_before_exit,
)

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

#: The observation's entries by name, in order (the Rust layout ``ns-obs-v1``).
OBSERVATION_NAMES: tuple[str, ...] = ("v", "psi", "route_dy", "to_exit", "y_above_edge") + tuple(
    f"{slot}_{f}" for slot in SLOT_NAMES[1:] for f in ("present", "ds", "dy", "dv"))

#: The reward's weights (all >= 0; costs and penalties are subtracted): the NS baseline's.
DEFAULT_REWARD_WEIGHTS: Mapping[str, float] = {
    "progress": 1.0, "speed": 0.02, "comfort": 0.01, "success": 10.0, "collision": 20.0, "missed_exit": 10.0}

#: The shipped NS policy's observation scales (ns-obs-v1): ego v, psi, route dy, distance to
#: the exit, height above the right edge; per slot present, ds, dy, dv. ``None`` stands for the
#: road's lane width (m, from Rust).
EGO_SCALE = (30.0, 0.1, None, 500.0, 10.0)
SLOT_SCALE = (1.0, 100.0, None, 10.0)

#: Most lanes to go anywhere on this corridor (main lane 4 to the auxiliary lane, the route
#: lane once it exists): the progress terms of any stretch of an episode lie within +-this.
MAX_LANES_AWAY = 5

#: Default cap of the warm-state cache (MB).
DEFAULT_CACHE_MAX_MB = 1024.0


def observation_scale(lane_width_m: float) -> np.ndarray:
    """The shipped NS policy's observation scales (float32, 29) for a road of this lane width (m)."""
    if not (np.isfinite(lane_width_m) and lane_width_m > 0):
        raise ValueError(f"observation_scale: the lane width must be a positive number of metres, not {lane_width_m!r}")
    return np.array([lane_width_m if s is None else s for s in EGO_SCALE + SLOT_SCALE * SLOTS], dtype=np.float32)


def check_action(action: Any, space: gym.spaces.Box) -> np.ndarray:
    """The action as float32 (2,), or ValueError: real numbers only (no complex, no bool), the
    space's shape, finite, inside [-1, 1] (what ``space.contains`` checks, without its per-call
    overhead: a tenth of a step)."""
    raw = np.asarray(action)
    if raw.dtype.kind not in "fiu":
        raise ValueError(f"action {action!r} ({raw.dtype}) is outside the action space {space}: real numbers only")
    a = raw.astype(np.float32)
    if a.shape != space.shape or not (np.isfinite(a).all() and (np.abs(a) <= 1.0).all()):
        raise ValueError(f"action {action!r} is outside the action space {space}")
    return a


def lanes_to_go(obs: np.ndarray, lane_width_m: float) -> float:
    """Lanes still to cross, from the route-lane offset (obs[2], m) and the corridor's lane
    width (m, ``EpisodeCore.lane_width_m``: the road's, from Rust)."""
    return abs(float(obs[2])) / lane_width_m


def fnv1a64(data: bytes) -> int:
    """FNV-1a, 64 bit: the project's one hash (``mpcformer::tools::fnv1a64``)."""
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def sumo_seed(seed: int) -> int:
    """SUMO's seed (0..=MAX_SUMO_SEED, 2**31 - 1) for a Gymnasium seed (any int >= 0): itself
    when in range (the sweeps' and the NS training's seeds), else FNV-1a of its decimal text,
    folded into the range (deterministic; distinct large seeds may share a SUMO seed)."""
    seed = int(seed)
    if seed < 0:
        raise ValueError(f"seed {seed} is negative: seeds are integers >= 0")
    if seed <= MAX_SUMO_SEED:
        return seed
    return fnv1a64(f"gymnasium seed {seed}".encode()) % (MAX_SUMO_SEED + 1)


def check_reward_weights(weights: Optional[Mapping[str, float]]) -> dict[str, float]:
    """The defaults updated by `weights`, or ValueError naming an unknown key or a weight that
    is not a finite number >= 0."""
    out = dict(DEFAULT_REWARD_WEIGHTS)
    for k, v in (weights or {}).items():
        if k not in out:
            raise ValueError(f"reward_weights: unknown term {k!r} (known: {', '.join(out)})")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ValueError(f"reward_weights[{k!r}] = {v!r}: expected a finite number >= 0 (costs and penalties are subtracted)")
        out[k] = float(v)
    return out


def reward_bounds(weights: Mapping[str, float], max_decisions: int) -> dict[str, float]:
    """The reward's worst cases (module docs): the per-decision cost bound, the episode cost
    bound over `max_decisions`, the margin ``collision - missed_exit - MAX_LANES_AWAY - episode
    bound`` (> 0: a collision never pays) and the largest collision-free episode cost against
    which a collision still never pays."""
    per = weights["speed"] + 4.0 * weights["comfort"]
    episode = per * max_decisions
    slack = weights["collision"] - weights["missed_exit"] - weights["progress"] * MAX_LANES_AWAY
    return {"decision_cost_max": per, "episode_cost_max": episode, "collision_margin": slack - episode,
            "collision_never_pays_below_cost": slack}


def step_reward(before: float, v_before: float, obs: np.ndarray, outcome: Optional[str], detail: Optional[str], v_des: float,
                lane_width_m: float, dt_s: float, weights: Mapping[str, float]) -> tuple[dict[str, float], float, bool, bool]:
    """The reward terms of one decision (module docs) and the lanes to go after it, with
    (terminated, truncated): `before` the lanes to go before it, `v_before` the ego's speed
    before it (m/s), `obs` the observation after it, `outcome` / `detail` the episode's outcome
    and its detail once it ended, `v_des` the desired speed (m/s), `lane_width_m` the lane width
    (m), `dt_s` the decision's length (s)."""
    after = lanes_to_go(obs, lane_width_m)
    v = float(obs[0])
    accel = (v - v_before) / dt_s
    terms = {
        "progress": weights["progress"] * (before - after),
        "speed": -weights["speed"] * min(1.0, abs(v - v_des) / v_des),
        "comfort": -weights["comfort"] * (accel / 3.0) ** 2,
        "terminal": 0.0,
    }
    terminated = truncated = False
    if outcome is not None:
        truncated = (detail or outcome) == "failure_timeout"
        terminated = not truncated
        if outcome == "success":
            terms["terminal"] = weights["success"]
        elif outcome == "collision":
            terms["terminal"] = -weights["collision"]
        elif not truncated:
            terms["terminal"] = -weights["missed_exit"]
    return terms, after, terminated, truncated


def style_of(mix: Mapping[str, float]) -> str:
    """A case's driver style: the one style of its mix, else "mixed"."""
    styles = [s for s, share in mix.items() if share > 0]
    return styles[0] if len(styles) == 1 else "mixed"


def draw_episode(rng: np.random.Generator, case: str, cases: Sequence[str], seed_pool: Optional[Sequence[int]],
                 seed: Optional[int]) -> tuple[str, int]:
    """(case, seed) of the next episode: the case drawn from `rng` when `case` is "all", the
    seed `seed` when given, else drawn from `seed_pool` or from [0, 2**31 - 1)."""
    if case == "all":
        case = cases[int(rng.integers(0, len(cases)))]
    if seed is None:
        seed = int(seed_pool[int(rng.integers(len(seed_pool)))]) if seed_pool is not None else int(rng.integers(0, 2**31 - 1))
    return case, int(seed)


def check_seed_pool(seed_pool: Optional[Sequence[int]]) -> Optional[list[int]]:
    """The pool as a list of ints >= 0, or ValueError."""
    if seed_pool is None:
        return None
    pool = [int(s) for s in seed_pool]
    if not pool:
        raise ValueError("seed_pool is empty")
    if min(pool) < 0:
        raise ValueError(f"seed_pool: seed {min(pool)} is negative")
    return pool


def project_root() -> Optional[Path]:
    """The project root: ``MPCFORMER_ROOT``, else the source tree this package sits in (an
    editable install), else None (a wheel installed elsewhere)."""
    env = os.environ.get("MPCFORMER_ROOT")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parents[2]
    return here if (here / "scenarios" / "offramp.toml").is_file() else None


def _default_scenario() -> Path:
    """``MPCFORMER_SCENARIO``, else the project's ``scenarios/offramp.toml``; FileNotFoundError
    naming ``MPCFORMER_ROOT`` when there is no project to find it in."""
    env = os.environ.get("MPCFORMER_SCENARIO")
    if env:
        return Path(env)
    root = project_root()
    file = root / "scenarios" / "offramp.toml" if root is not None else None
    if file is None or not file.is_file():
        where = f"{file} does not exist" if file is not None else f"this installed package ({Path(__file__).parent}) is not inside the project"
        raise FileNotFoundError(
            f"the off-ramp scenario was not found: {where}. The scenario, its world and networks are the project's files, "
            "not part of the package: set MPCFORMER_ROOT to the mpcformer project directory (or MPCFORMER_SCENARIO to a "
            "scenario file, or pass scenario=...)")
    return file


def user_cache_dir() -> Path:
    """This user's cache directory for mpcformer (platformdirs' rules): ``$XDG_CACHE_HOME`` or
    ``~/.cache`` on Linux, ``~/Library/Caches`` on macOS, ``%LOCALAPPDATA%`` on Windows."""
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
        return base / "mpcformer" / "Cache"
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "mpcformer"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "mpcformer"


def _default_warm_states() -> Optional[str]:
    """``MPCFORMER_WARM_STATES`` ("off": none), else ``user_cache_dir()/warm_states``."""
    d = os.environ.get("MPCFORMER_WARM_STATES")
    if d == "off":
        return None
    return d or str(user_cache_dir() / "warm_states")


def default_cache_max_mb() -> float:
    """``MPCFORMER_WARM_STATES_MAX_MB``, else ``DEFAULT_CACHE_MAX_MB``."""
    text = os.environ.get("MPCFORMER_WARM_STATES_MAX_MB")
    if not text:
        return DEFAULT_CACHE_MAX_MB
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"MPCFORMER_WARM_STATES_MAX_MB={text!r}: expected a number of megabytes") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"MPCFORMER_WARM_STATES_MAX_MB={text!r}: expected a positive number of megabytes")
    return v


class WarmCache:
    """Keeps a warm-state directory (``mpcformer::episode::warm``: a ``.state.xml.gz`` and a
    ``.key`` file per (case, seed)) under `max_mb` megabytes: the oldest states go first (key
    file, then state), never one written in the last `min_age_s` seconds (another environment
    may be about to load it)."""

    def __init__(self, directory: Optional[str], max_mb: float, min_age_s: float = 300.0) -> None:
        if not (math.isfinite(max_mb) and max_mb > 0):
            raise ValueError(f"cache_max_mb = {max_mb!r}: expected a positive number of megabytes")
        self.dir = None if directory is None else Path(directory)
        self.max_bytes = int(max_mb * 1e6)
        self.min_age_s = min_age_s
        self._resets = 0

    def size_bytes(self) -> int:
        """Bytes the directory's files take."""
        if self.dir is None or not self.dir.is_dir():
            return 0
        return sum(e.stat().st_size for e in os.scandir(self.dir) if e.is_file())

    def trim(self) -> int:
        """Removes the oldest states until the cache is at most 90 % of its cap; returns the
        number of states removed."""
        if self.dir is None or not self.dir.is_dir():
            return 0
        files = [(e.stat(), Path(e.path)) for e in os.scandir(self.dir) if e.is_file()]
        total = sum(st.st_size for st, _ in files)
        if total <= self.max_bytes:
            return 0
        now = time.time()
        states = sorted((st.st_mtime, p) for st, p in files if p.name.endswith(".state.xml.gz") and now - st.st_mtime >= self.min_age_s)
        removed = 0
        for _, state in states:
            if total <= 0.9 * self.max_bytes:
                break
            key = state.with_name(state.name[: -len(".state.xml.gz")] + ".key")
            for f in (key, state):
                try:
                    size = f.stat().st_size
                    f.unlink()
                    total -= size
                except FileNotFoundError:
                    pass
            removed += 1
        return removed

    def after_reset(self) -> None:
        """Called after each reset: checks the size every 64 resets (and at the first)."""
        if self._resets % 64 == 0:
            self.trim()
        self._resets += 1


def display_available() -> bool:
    """Whether a window can open (sumo-gui for ``render_mode="human"``): an X11 or Wayland
    display on Linux, always on macOS and Windows."""
    return sys.platform in ("darwin", "win32") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class OffRampEnv(gym.Env):
    """The off-ramp episode as a Gymnasium environment (see the module docs).

    Options: `case` (a scenario case or "all"), `scenario` (a scenario file; default
    ``_default_scenario()``), `warm_states` (a directory, None for none, "default": the user
    cache), `cache_max_mb` (the warm-state cache's cap, MB), `seed_pool` (episode seeds drawn
    when reset gets none), `reward_weights` (``DEFAULT_REWARD_WEIGHTS`` updated by these),
    `desired_speed_mps` (the reward's v_des, m/s, capped at the road's limit; None: the
    scenario's rule, what the planners drive to), `normalize_obs` (divide by the shipped
    policy's scales), `render_mode` ("rgb_array" or "human").
    """

    # "human" (sumo-gui) only where a window can open: Gymnasium's checker opens every
    # declared mode.
    metadata = {"render_modes": ["rgb_array"] + (["human"] if display_available() else []), "render_fps": 5}

    def __init__(self, case: str = "case1", scenario: Optional[str] = None, warm_states: Optional[str] = "default",
                 seed_pool: Optional[Sequence[int]] = None, reward_weights: Optional[Mapping[str, float]] = None,
                 desired_speed_mps: Optional[float] = None, normalize_obs: bool = False, render_mode: Optional[str] = None,
                 cache_max_mb: Optional[float] = None) -> None:
        super().__init__()
        if render_mode == "human" and not display_available():
            raise ValueError("render_mode 'human' runs sumo-gui, which needs a display (DISPLAY / WAYLAND_DISPLAY is not set); "
                             "use render_mode='rgb_array' for pictures without one")
        if render_mode is not None and render_mode not in ("human", "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}: expected 'rgb_array', 'human' or None")
        if desired_speed_mps is not None and not (isinstance(desired_speed_mps, (int, float)) and math.isfinite(desired_speed_mps)
                                                  and desired_speed_mps > 0):
            raise ValueError(f"desired_speed_mps = {desired_speed_mps!r}: expected a positive number of m/s (or None for the scenario's rule)")
        self.reward_weights = check_reward_weights(reward_weights)
        self.seed_pool = check_seed_pool(seed_pool)
        ws = _default_warm_states() if warm_states == "default" else warm_states
        self._cache = WarmCache(ws, default_cache_max_mb() if cache_max_mb is None else float(cache_max_mb))
        install_exit_cleanup()
        self._core = EpisodeCore(str(scenario or _default_scenario()), ws, render_mode == "human")
        if case != "all" and case not in self._core.cases:
            raise ValueError(f"unknown case {case!r} (the scenario has: {', '.join(self._core.cases)})")
        self.case = case
        self.render_mode = render_mode
        self.desired_speed_setting_mps = None if desired_speed_mps is None else float(desired_speed_mps)
        self.normalize_obs = bool(normalize_obs)
        self._scale = observation_scale(self._core.lane_width_m)
        high = np.full(OBS_LEN, np.inf, dtype=np.float32)
        self.observation_space = gym.spaces.Box(-high, high, dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._episode: dict = {}
        self._lanes_to_go = 0.0
        self._decision = 0
        self._elapsed_s = 0.0
        # The ended episode's last picture (the Rust session forgets its vehicles at the end).
        self._last_frame: Optional[dict] = None

    # What an RL user asks of env.unwrapped.
    observation_names = OBSERVATION_NAMES

    @property
    def max_episode_steps(self) -> int:
        """Decisions of the time limit (the scenario's; the registered ``max_episode_steps``)."""
        return self._core.max_decisions

    @property
    def current_case(self) -> Optional[str]:
        """The running (or last) episode's case."""
        return self._episode.get("case")

    @property
    def current_seed(self) -> Optional[int]:
        """The running (or last) episode's seed (as given or drawn, before ``sumo_seed``)."""
        return self._episode.get("seed")

    @property
    def vc(self) -> Optional[float]:
        """The running episode's v/c ratio."""
        return self._episode.get("vc")

    @property
    def style(self) -> Optional[str]:
        """The running episode's driver style ("aggressive", "normal" or "mixed")."""
        return self._episode.get("style")

    @property
    def elapsed_s(self) -> float:
        """Simulated time since the ego's insertion (s)."""
        return self._elapsed_s

    def reward_bounds(self) -> dict[str, float]:
        """The reward's worst cases with this environment's weights (``reward_bounds``)."""
        return reward_bounds(self.reward_weights, self.max_episode_steps)

    def _observe(self, obs: np.ndarray) -> np.ndarray:
        return obs / self._scale if self.normalize_obs else obs

    def _info(self, outcome: Optional[str], terms: Optional[dict] = None) -> dict:
        return {**self._episode, "elapsed_s": self._elapsed_s, "decision": self._decision, "outcome": outcome,
                "is_success": outcome == "success", "crashed": outcome == "collision",
                "rewards": terms if terms is not None else {"progress": 0.0, "speed": 0.0, "comfort": 0.0, "terminal": 0.0},
                "v_des": self.v_des}

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        case_setting = (options or {}).get("case", self.case)
        if case_setting != "all" and case_setting not in self._core.cases:
            raise ValueError(f"unknown case {case_setting!r} (the scenario has: {', '.join(self._core.cases)})")
        explicit = None if self.seed_pool is not None or seed is None else int(seed)
        case, episode_seed = draw_episode(self.np_random, case_setting, self._core.cases, self.seed_pool, explicit)
        facts = self._core.case_facts(case)
        s = sumo_seed(episode_seed)
        self._episode = {"case": case, "seed": episode_seed, "sumo_seed": s, "vc": facts["vc"], "mix": dict(facts["mix"]),
                         "style": style_of(facts["mix"])}
        obs, outcome = self._core.reset(case, s)
        self._cache.after_reset()
        self._lanes_to_go = lanes_to_go(obs, self._core.lane_width_m)
        self._v = float(obs[0])
        self._decision = 0
        self._elapsed_s = self._core.elapsed_s
        self._last_frame = None
        return self._observe(obs), self._info(outcome)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        a = check_action(action, self.action_space)
        # The desired speed where the decision is made (the planners' rule, from Rust).
        v_des = self.v_des
        obs, outcome = self._core.step(float(a[0]), float(a[1]))
        self._decision += 1
        self._elapsed_s = self._core.elapsed_s
        if outcome is not None and self.render_mode == "rgb_array":
            from mpcformer.render import frame_of

            self._last_frame = frame_of(self._core.render_frame)
        metrics = self._core.finish() if outcome is not None else None
        detail = (metrics["outcome"] if metrics else outcome) if outcome is not None else None
        terms, self._lanes_to_go, terminated, truncated = step_reward(
            self._lanes_to_go, self._v, obs, outcome, detail, v_des, self._core.lane_width_m, self._core.planning_interval_s,
            self.reward_weights)
        self._v = float(obs[0])
        info = self._info(outcome, terms)
        if outcome is not None:
            info["outcome_detail"] = detail
            info["metrics"] = metrics
        return self._observe(obs), float(sum(terms.values())), terminated, truncated, info

    @property
    def v_des(self) -> float:
        """The reward's desired speed (m/s) at the current planning instant: the planners' rule
        (``RoadFacts::desired_speed_mps`` in Rust, the one rule) on the constructor's
        ``desired_speed_mps`` if given, else on the scenario's setting: the road's speed limit
        by default, or a number capped at it."""
        return self._core.desired_speed_with(self.desired_speed_setting_mps)

    @property
    def sumo_pid(self) -> Optional[int]:
        """Process id of this environment's SUMO (None before the first reset)."""
        return self._core.sumo_pid

    def render(self) -> Optional[np.ndarray]:
        """``rgb_array``: the corridor around the ego from above (``mpcformer.render.draw``),
        (H, W, 3) uint8; ``human``: nothing to return (sumo-gui shows the simulation); None
        without a render mode."""
        if self.render_mode != "rgb_array":
            return None
        from mpcformer.render import draw

        if self._last_frame is not None:
            return draw(lambda *_: self._last_frame)
        return draw(self._core.render_frame)

    def close(self) -> None:
        self._core.close()
