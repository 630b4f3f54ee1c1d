"""``OffRampSb3VecEnv``: ``mpcformer.OffRampVectorEnv`` (several episodes stepped in Rust
threads) as a stable-baselines3 ``VecEnv``, so ``PPO("MlpPolicy", OffRampSb3VecEnv(2))`` trains
on it directly (stable-baselines3 is not a dependency of the package: install it to use this).

SB3's conventions: ``reset()`` returns the observations only; an ended episode's info carries
``terminal_observation`` (its real last observation), ``TimeLimit.truncated`` (the time limit,
for bootstrapping) and ``is_success`` (SB3's success rate); ``seed(s)`` seeds environment i with
s + i at the next reset. Options are ``OffRampVectorEnv``'s (same-step autoreset).
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

import numpy as np

try:
    from stable_baselines3.common.vec_env import VecEnv
except ImportError as e:  # pragma: no cover - depends on the installation
    raise ImportError("mpcformer.sb3 needs stable-baselines3 (pip install stable-baselines3)") from e

from mpcformer.vector import OffRampVectorEnv


class OffRampSb3VecEnv(VecEnv):
    """``num_envs`` off-ramp episodes as an SB3 ``VecEnv`` (module docs); `**options` go to
    ``OffRampVectorEnv``."""

    def __init__(self, num_envs: int = 2, **options: Any) -> None:
        if "autoreset_mode" in options:
            raise ValueError("OffRampSb3VecEnv resets ended episodes in the same step (SB3's convention): leave autoreset_mode out")
        self.venv = OffRampVectorEnv(num_envs, **options)
        super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self.actions: Optional[np.ndarray] = None

    def reset(self) -> np.ndarray:
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = self._options[0] if self._options and self._options[0] else None
        self._reset_seeds()
        self._reset_options()
        obs, _ = self.venv.reset(seed=seeds, options=options)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        # SB3 samples Gaussian actions outside the box; the env refuses them (PPO clips too).
        self.actions = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
        obs, rewards, terminated, truncated, infos, finals = self.venv.step_lists(self.actions)
        dones = terminated | truncated
        out = []
        for i in range(self.num_envs):
            if finals[i] is not None:
                last_obs, info = finals[i]
                info = dict(info)
                info["terminal_observation"] = last_obs
                info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                out.append(info)
            else:
                out.append(infos[i])
        return obs, rewards.astype(np.float32), dones, out

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list:
        return [getattr(self.venv, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list:
        raise NotImplementedError(f"env_method {method_name!r}: OffRampVectorEnv has no per-environment methods")

    def env_is_wrapped(self, wrapper_class: Any, indices: Any = None) -> list[bool]:
        return [False] * len(self._get_indices(indices))

    def get_images(self) -> Sequence[Optional[np.ndarray]]:
        return [None] * self.num_envs
