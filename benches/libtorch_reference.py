"""The libtorch bar for `ssa-drl bench nn`, measured on this machine.

One DDPG update and one SAC update (Haarnoja et al. 2018: V, V', two soft Q, tanh-squashed
Gaussian policy) with the shapes `bench nn` uses (observation 3, action 1, batch 256, 4 hidden
layers of 256, ReLU, Adam), on libtorch through PyTorch, one intra-op thread, float32, CPU.
Prints median and p99 per update in the same form as `ssa-drl bench nn`.

    python3 -m venv /tmp/torch && /tmp/torch/bin/pip install torch
    /tmp/torch/bin/python benches/libtorch_reference.py
"""

import statistics
import time

import torch
from torch import nn

OBS, ACT, BATCH, HIDDEN, LAYERS = 3, 1, 256, 256, 4
GAMMA, TAU, ALPHA = 0.99, 1e-2, 0.2


def mlp(inputs, outputs, tanh=False):
    layers, width = [], inputs
    for _ in range(LAYERS):
        layers += [nn.Linear(width, HIDDEN), nn.ReLU()]
        width = HIDDEN
    layers.append(nn.Linear(width, outputs))
    if tanh:
        layers.append(nn.Tanh())
    return nn.Sequential(*layers)


def soft_update(target, source):
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters()):
            t.mul_(1 - TAU).add_(s, alpha=TAU)


def batch():
    return (
        torch.rand(BATCH, OBS),
        torch.rand(BATCH, ACT) * 2 - 1,
        torch.rand(BATCH, 1),
        torch.rand(BATCH, OBS),
        torch.zeros(BATCH, 1),
    )


def ddpg():
    actor, critic = mlp(OBS, ACT, tanh=True), mlp(OBS + ACT, 1)
    actor_t, critic_t = mlp(OBS, ACT, tanh=True), mlp(OBS + ACT, 1)
    actor_t.load_state_dict(actor.state_dict())
    critic_t.load_state_dict(critic.state_dict())
    actor_opt = torch.optim.Adam(actor.parameters(), lr=1e-5)
    critic_opt = torch.optim.Adam(critic.parameters(), lr=1e-3)

    def update(s, a, r, s2, d):
        with torch.no_grad():
            y = r + GAMMA * (1 - d) * critic_t(torch.cat([s2, actor_t(s2)], 1))
        critic_loss = (critic(torch.cat([s, a], 1)) - y).pow(2).mean()
        critic_opt.zero_grad()
        critic_loss.backward()
        critic_opt.step()
        actor_loss = -critic(torch.cat([s, actor(s)], 1)).mean()
        actor_opt.zero_grad()
        actor_loss.backward()
        actor_opt.step()
        soft_update(actor_t, actor)
        soft_update(critic_t, critic)

    return update


def sac():
    policy = mlp(OBS, 2 * ACT)
    q1, q2 = mlp(OBS + ACT, 1), mlp(OBS + ACT, 1)
    v, v_t = mlp(OBS, 1), mlp(OBS, 1)
    v_t.load_state_dict(v.state_dict())
    opts = [
        torch.optim.Adam(policy.parameters(), lr=1e-5),
        torch.optim.Adam(list(q1.parameters()) + list(q2.parameters()), lr=3e-5),
        torch.optim.Adam(v.parameters(), lr=1e-3),
    ]

    def sample(s):
        mean, log_std = policy(s).chunk(2, 1)
        std = log_std.clamp(-20, 2).exp()
        u = mean + std * torch.randn_like(mean)
        a = torch.tanh(u)
        normal = torch.distributions.Normal(mean, std)
        log_pi = (normal.log_prob(u) - torch.log1p(-a.pow(2) + 1e-6)).sum(1, keepdim=True)
        return a, log_pi

    def update(s, a, r, s2, d):
        a_new, log_pi = sample(s)
        q_new = torch.min(q1(torch.cat([s, a_new], 1)), q2(torch.cat([s, a_new], 1)))
        v_loss = (v(s) - (q_new - ALPHA * log_pi).detach()).pow(2).mean()
        with torch.no_grad():
            y = r + GAMMA * (1 - d) * v_t(s2)
        sa = torch.cat([s, a], 1)
        q_loss = (q1(sa) - y).pow(2).mean() + (q2(sa) - y).pow(2).mean()
        policy_loss = (ALPHA * log_pi - q_new).mean()
        for o in opts:
            o.zero_grad()
        # The policy loss's gradient must not reach the Q networks (their loss is q_loss).
        policy_grads = torch.autograd.grad(policy_loss, list(policy.parameters()), retain_graph=True)
        (v_loss + q_loss).backward()
        for p, g in zip(policy.parameters(), policy_grads):
            p.grad = g
        for o in opts:
            o.step()
        soft_update(v_t, v)

    return update


def measure(name, update, gflop, batches=200):
    data = [batch() for _ in range(8)]
    for i in range(20):
        update(*data[i % 8])
    wall, cpu = [], []
    for i in range(batches):
        t0, c0 = time.perf_counter(), time.thread_time()
        update(*data[i % 8])
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    # The thread's CPU time is what the core delivered when other work shares it (one intra-op
    # thread: torch computes on the calling thread).
    for what, times in [("", wall), (" on-CPU time", cpu)]:
        times.sort()
        median, p99 = statistics.median(times), times[int(0.99 * (len(times) - 1))]
        print(
            f"libtorch {torch.__version__} {name} update{what} median {median * 1e3:.1f} ms "
            f"p99 {p99 * 1e3:.1f} ms, {gflop / median:.1f} GFLOP/s at bench nn's count of "
            f"{gflop:.3f} GFLOP ({batches} batches, one thread)"
        )


if __name__ == "__main__":
    torch.set_num_threads(1)
    torch.manual_seed(0)
    # FLOPs per update as `ssa-drl bench nn` counts them (its printed GFLOP per update).
    measure("ddpg", ddpg(), 1.012)
    measure("sac", sac(), 1.720)
