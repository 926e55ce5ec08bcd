"""The Gymnasium environment and the shield wrapper, checked with Gymnasium's own checker and
driven adversarially: no overspeed behind the shield, interventions reported, errors raised."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ssa_drl


def test_check_env_passes_on_the_env_and_the_shielded_env():
    check_env(ssa_drl.TrainEnv("up-4"), skip_render_check=True)
    check_env(ssa_drl.ShieldWrapper(ssa_drl.TrainEnv("up-4")), skip_render_check=True)


def test_every_section_is_registered_and_resets_deterministically():
    ids = [f"ssa_drl/Chengdu17-{s}-v0" for s in ssa_drl.sections()]
    assert len(ids) == 16
    env = gym.make(ids[0])
    a, _ = env.reset(seed=1)
    b, _ = env.reset(seed=2)
    assert np.array_equal(a, b) and a.dtype == np.float32


def run(env, actions):
    obs, info = env.reset(seed=0)
    overspeed, interventions, steps = 0, [], 0
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(np.array([a], dtype=np.float32))
        steps += 1
        overspeed += info["overspeed"]
        if info.get("intervention"):
            interventions.append(info["intervention"])
        if terminated or truncated:
            return overspeed, interventions, steps, info
    raise AssertionError("the episode did not end")


@pytest.mark.parametrize("section", ["up-4", "down-3", "up-1"])
def test_the_shield_replaces_unsafe_actions_and_never_overspeeds(section):
    rng = np.random.default_rng(7)
    shielded = ssa_drl.ShieldWrapper(ssa_drl.TrainEnv(section))
    raw = ssa_drl.TrainEnv(section)
    for policy in ("flat-out", "random", "bang-bang"):
        n = 10_000
        actions = {
            "flat-out": np.ones(n),
            "random": rng.uniform(-1, 1, n),
            "bang-bang": np.where(rng.random(n) < 0.5, 1.0, -1.0),
        }[policy]
        overspeed, interventions, steps, info = run(shielded, actions)
        assert overspeed == 0, (section, policy)
        assert interventions, (section, policy)
        for i in interventions:
            assert i["clause"] and i["reason"]
            assert -1.0 <= i["executed_action"] <= 1.0
        assert info["vel_mps"] < 0.5, "stopped at the end"
    # Without the shield, flat out overspeeds.
    overspeed, interventions, _, _ = run(raw, np.ones(10_000))
    assert overspeed > 0 and not interventions


def test_rust_errors_surface_as_python_exceptions_with_their_messages():
    with pytest.raises(ValueError, match="up-99"):
        ssa_drl.TrainEnv("up-99")
    with pytest.raises(ValueError, match="spec"):
        ssa_drl.ShieldWrapper(ssa_drl.TrainEnv("up-4"), spec="G(nonsense")
    with pytest.raises(ValueError, match="dx_m"):
        ssa_drl.TrainEnv("up-4", dx=-5.0)
    with pytest.raises(ValueError, match="bogus"):
        ssa_drl.TrainEnv("up-4", reward_weights={"bogus": 1.0})
    env = ssa_drl.TrainEnv("up-4")
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(np.array([np.nan], dtype=np.float32))
    with pytest.raises(ValueError):
        env.step(np.array([1.5], dtype=np.float32))


def test_reward_weights_change_the_reward():
    default = ssa_drl.TrainEnv("up-4")
    doubled = ssa_drl.TrainEnv("up-4", reward_weights={"step_speed": 50.0})
    default.reset(seed=0)
    doubled.reset(seed=0)
    a = np.array([0.5], dtype=np.float32)
    _, r1, *_ = default.step(a)
    _, r2, *_ = doubled.step(a)
    assert r2 < r1 < 0
