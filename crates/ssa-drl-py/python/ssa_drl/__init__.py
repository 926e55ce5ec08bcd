"""The Chengdu Metro Line 17 simulator and the SSA-DRL post-posed LTL shield as Gymnasium
environments (the Rust library ``ssa-drl`` underneath, via ``ssa_drl._core``).

    import gymnasium as gym, ssa_drl
    env = ssa_drl.ShieldWrapper(gym.make("ssa_drl/Chengdu17-up-4-v0"))
    obs, info = env.reset(seed=0)

``TrainEnv`` is the paper's MDP (section III.E): the normalised observation
``[loc / length, vel / max_limit, time / scheduled_time]`` the Rust agents see, one action in
[-1, 1] (traction > 0, braking < 0), the paper's reward (``table1`` weights), ``terminated`` at
the stopping point. ``ShieldWrapper`` puts the post-posed shield between the agent and the train:
an action that would violate the LTL specification (now or inevitably later) is replaced by the
safe action closest to it, and ``info["intervention"]`` says which clause and why.
"""

from __future__ import annotations

import json
from typing import Any, Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ._core import Simulator, sections

__all__ = ["TrainEnv", "ShieldWrapper", "Simulator", "sections"]


class TrainEnv(gym.Env):
    """One section of the line as a Gymnasium environment (no shield: every action executes)."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        section: str = "up-4",
        line: Optional[str] = None,
        dx: Optional[float] = None,
        reward_weights: Optional[dict[str, float]] = None,
        spec: Optional[str] = None,
    ):
        """``line``: a line file's path (default: the compiled-in Chengdu Line 17); ``dx``: the
        distance step in m (default: the paper's step count); ``reward_weights``: overrides of
        the reward's weights by their pipeline names (``traction_energy``, ``step_speed``, ...);
        ``spec``: the shield's LTL text, used by ``ShieldWrapper`` (default: the paper's)."""
        self.section = section
        self._line_toml = None if line is None else open(line, encoding="utf-8").read()
        settings: dict[str, Any] = {}
        if dx is not None:
            settings["dx_m"] = float(dx)
        if reward_weights:
            settings["reward"] = dict(reward_weights)
        self._env_json = json.dumps(settings)
        self._spec = spec
        self._sim = self._build()
        self._shielded = False
        self.observation_space = spaces.Box(0.0, np.inf, shape=(3,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def _build(self) -> Simulator:
        return Simulator(self.section, self._line_toml, self._env_json, self._spec)

    def _use_spec(self, spec: Optional[str]) -> None:
        """Rebuilds the simulator's shield for ``spec`` (the wrapper's)."""
        if spec is not None and spec != self._spec:
            self._spec = spec
            self._sim = self._build()

    @property
    def scheduled_time_s(self) -> float:
        return self._sim.scheduled_time_s

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        # The simulator has no randomness: every episode starts at rest at the section's start.
        super().reset(seed=seed)
        obs, info = self._sim.reset()
        return np.asarray(obs, dtype=np.float32), info

    def step(self, action):
        a = float(np.asarray(action, dtype=np.float64).reshape(-1)[0])
        obs, reward, terminated, truncated, info = self._sim.step(a, self._shielded)
        return np.asarray(obs, dtype=np.float32), reward, terminated, truncated, info


class ShieldWrapper(gym.Wrapper):
    """The post-posed shield: unsafe actions are replaced, each intervention reported in
    ``info["intervention"]`` (``None`` on a step whose action was safe)."""

    def __init__(self, env: gym.Env, spec: Optional[str] = None):
        super().__init__(env)
        inner = env.unwrapped
        if not isinstance(inner, TrainEnv):
            raise TypeError("ShieldWrapper wraps an ssa_drl.TrainEnv")
        inner._use_spec(spec)
        inner._shielded = True


for _section in sections():
    gym.register(
        id=f"ssa_drl/Chengdu17-{_section}-v0",
        entry_point="ssa_drl:TrainEnv",
        kwargs={"section": _section},
    )
