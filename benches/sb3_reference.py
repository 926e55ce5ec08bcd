"""What users would pick instead of `ssa-drl bench nn`: Stable-Baselines3, measured on this machine.

One gradient update of SB3's SAC and of its DDPG with the shapes `bench nn` uses (observation 3,
action 1, batch 256, 4 hidden layers of 256, ReLU, Adam), one torch thread, float32, CPU. An
"update" is `model.train(gradient_steps=1, batch_size=256)`: the replay sample, the losses, the
backward passes, the Adam steps and the soft target updates, after 10,000 random transitions in
the replay buffer. SB3's algorithms are not the paper's exactly: its SAC has twin Q networks with
target copies and no V network (Haarnoja et al. 2018b), temperature fixed at 0.2 here as in
`bench nn`; its DDPG is TD3 with one critic, no target noise and no policy delay. Prints the
median, p10 and p90 per update, wall clock and on-CPU, in the form of `bench nn`'s lines.

    python3 -m venv /tmp/sb3 && /tmp/sb3/bin/pip install stable-baselines3 torch
    /tmp/sb3/bin/python benches/sb3_reference.py
"""

import statistics
import time

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import DDPG, SAC
from stable_baselines3.common.logger import configure

OBS, ACT, BATCH, HIDDEN, LAYERS = 3, 1, 256, 256, 4
FILL, WARMUP, UPDATES = 10_000, 20, 200


class Stub(gym.Env):
    """The spaces of the train environment (loc, vel, time in [0, 1]; one action in [-1, 1])."""

    observation_space = gym.spaces.Box(0.0, 1.0, (OBS,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (ACT,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(OBS, np.float32), {}

    def step(self, action):
        return np.zeros(OBS, np.float32), 0.0, False, False, {}


def filled(model):
    """`model` with `FILL` deterministic random transitions in its replay buffer."""
    rng = np.random.default_rng(11)
    for _ in range(FILL):
        obs = rng.random((1, OBS), np.float32)
        model.replay_buffer.add(
            obs,
            rng.random((1, OBS), np.float32),
            rng.uniform(-1, 1, (1, ACT)).astype(np.float32),
            rng.uniform(-2, 0, 1).astype(np.float32),
            np.array([rng.random() > 0.95]),
            [{}],
        )
    model.set_logger(configure(None, []))
    return model


def quantiles(times):
    times = sorted(times)
    n = len(times)
    return statistics.median(times), times[int(0.1 * (n - 1))], times[int(0.9 * (n - 1))]


def measure(name, model):
    """Wall-clock and on-CPU time (this thread's CPU time: what the core delivered when other
    work shares it; torch with one thread computes on the calling thread) per update."""
    for _ in range(WARMUP):
        model.train(gradient_steps=1, batch_size=BATCH)
    wall, cpu = [], []
    for _ in range(UPDATES):
        t0, c0 = time.perf_counter(), time.thread_time()
        model.train(gradient_steps=1, batch_size=BATCH)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    label = f"sb3 {stable_baselines3.__version__} (torch {torch.__version__}) {name} update"
    for what, times in [("", wall), (" on-CPU time", cpu)]:
        median, p10, p90 = quantiles(times)
        print(
            f"{label}{what} median {median * 1e3:.1f} ms p10 {p10 * 1e3:.1f} ms "
            f"p90 {p90 * 1e3:.1f} ms ({UPDATES} updates, one thread)"
        )


if __name__ == "__main__":
    torch.set_num_threads(1)
    torch.manual_seed(0)
    arch = [HIDDEN] * LAYERS
    common = dict(batch_size=BATCH, learning_starts=0, buffer_size=100_000, device="cpu", seed=0)
    sac = SAC(
        "MlpPolicy",
        Stub(),
        ent_coef=0.2,
        learning_rate=3e-5,
        tau=1e-2,
        policy_kwargs=dict(net_arch=arch),
        **common,
    )
    measure("sac (twin Q + targets)", filled(sac))
    ddpg = DDPG(
        "MlpPolicy",
        Stub(),
        learning_rate=1e-3,
        tau=1e-2,
        policy_kwargs=dict(net_arch=arch),
        **common,
    )
    measure("ddpg", filled(ddpg))
