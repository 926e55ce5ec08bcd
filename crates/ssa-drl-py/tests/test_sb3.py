"""A client nobody here wrote: Stable-Baselines3's SAC trained on the shielded up-4 environment.
No step of any episode overspeeds, and the shield's interventions are reported. Skipped (with
the reason) where Stable-Baselines3 is not installed; `.ci/run` installs it."""

import numpy as np
import pytest

import ssa_drl

sb3 = pytest.importorskip("stable_baselines3")


class Recorder:
    """Counts every step's overspeed and intervention as SB3 steps the env."""

    def __init__(self, env):
        self.env = env
        self.steps = self.overspeed = self.interventions = 0
        self.clauses = set()

    def record(self, info):
        self.steps += 1
        self.overspeed += bool(info["overspeed"])
        if info.get("intervention"):
            self.interventions += 1
            self.clauses.add(info["intervention"]["clause"])


def test_sb3_sac_trains_on_the_shielded_env_without_overspeed():
    import gymnasium as gym
    import torch

    torch.set_num_threads(1)  # one core, as the Rust agents train

    class Recorded(gym.Wrapper):
        def __init__(self, env, recorder):
            super().__init__(env)
            self.recorder = recorder

        def step(self, action):
            out = self.env.step(action)
            self.recorder.record(out[4])
            return out

    recorder = Recorder(None)
    env = Recorded(ssa_drl.ShieldWrapper(ssa_drl.TrainEnv("up-4")), recorder)
    model = sb3.SAC("MlpPolicy", env, seed=1, learning_starts=200, verbose=0)
    model.learn(total_timesteps=2000)
    assert recorder.steps >= 2000
    assert recorder.overspeed == 0
    assert recorder.interventions > 0 and recorder.clauses
    # The trained policy's own episode, behind the shield: safe and stopping.
    obs, _ = env.reset(seed=0)
    done = False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        assert not info["overspeed"]
    assert info["vel_mps"] < 0.5
