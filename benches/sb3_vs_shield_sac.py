"""Stable-Baselines3's SAC behind our shield against this project's Shield-SAC, same budget.

An independent check of our agents: SB3 SAC (what a Python user would pick) trains on
`ssa_drl.ShieldWrapper(ssa_drl.TrainEnv(section))` for the same number of training episodes as
our Shield-SAC cell, then both execute one noise-free episode behind the shield (the policy and
the environment are deterministic, so one episode is every execution episode). Printed per seed
and as means: running time against the schedule, net energy, protects (shield replacements) in
execution, overspeed steps, training protects and the wall time of training.

What is matched: observation (the normalised one our agents see), action, the paper's reward
times `--reward-scale` (our default `training.reward_scale`), 4 hidden layers of 256, batch
256, gamma 0.99, tau 0.01, replay 100,000, one update every 5 steps (`t_up`), warm-up
min(1000, 10 % of the budget's steps), temperature fixed at 0.2, one torch thread. What is not:
SB3's SAC is Haarnoja et al. 2018b (twin Q with target copies, no V network) with one learning
rate (`--sb3-lr`, SB3's default 3e-4) where ours is the paper's 2018a SAC with its three
(policy 1e-5, V 1e-3, soft Q 3e-5); SB3 stores the action its policy proposed, ours the executed
safe one (and the rejected one as a terminal transition, `ssa.store_rejected`).

    pip install stable-baselines3 torch maturin gymnasium
    (cd crates/ssa-drl-py && maturin build -o ../../dist) && pip install dist/ssa_drl-*.whl
    cargo build --release
    python3 benches/sb3_vs_shield_sac.py --section up-4 --episodes 500 --seeds 1 2 3
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pyarrow.parquet as pq

ROOT = Path(__file__).resolve().parent.parent


def arguments():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--section", default="up-4")
    p.add_argument("--episodes", type=int, default=500, help="training episodes (paper: 500)")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--reward-scale", type=float, default=0.01)
    p.add_argument("--sb3-lr", type=float, default=3e-4)
    p.add_argument(
        "--our-lr",
        type=float,
        default=None,
        help="also give our SAC this one learning rate (sac.actor_lr, value_lr, q_lr), as SB3 has",
    )
    p.add_argument("--skip-sb3", action="store_true", help="only our cells")
    p.add_argument("--ssa-drl", default=str(ROOT / "target/release/ssa-drl"))
    p.add_argument("--results", default=None, help="results folder of our cells (default: temp)")
    p.add_argument("--jobs", type=int, default=1, help="workers for our cells")
    p.add_argument("--out", default=None, help="also write the per-seed rows as CSV here")
    return p.parse_args()


class Counted(gym.Wrapper):
    """Counts the shield's interventions and overspeed steps as SB3 steps the env."""

    def __init__(self, env):
        super().__init__(env)
        self.protects = self.overspeed = 0

    def step(self, action):
        out = self.env.step(action)
        info = out[4]
        self.protects += info.get("intervention") is not None
        self.overspeed += bool(info["overspeed"])
        return out


def sb3_cell(section, episodes, seed, reward_scale, lr):
    """Trains SB3 SAC behind the shield; returns its execution episode and training counts."""
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import StopTrainingOnMaxEpisodes

    import ssa_drl

    torch.set_num_threads(1)
    steps_per_episode = episode_length(ssa_drl.ShieldWrapper(ssa_drl.TrainEnv(section)))
    warmup = min(1000, int(0.1 * episodes * steps_per_episode))
    counted = Counted(ssa_drl.ShieldWrapper(ssa_drl.TrainEnv(section)))
    env = gym.wrappers.TransformReward(counted, lambda r: reward_scale * r)
    model = SAC(
        "MlpPolicy",
        env,
        learning_rate=lr,
        buffer_size=100_000,
        learning_starts=warmup,
        batch_size=256,
        tau=0.01,
        gamma=0.99,
        train_freq=5,
        gradient_steps=1,
        ent_coef=0.2,
        policy_kwargs=dict(net_arch=[256] * 4),
        seed=seed,
        device="cpu",
        verbose=0,
    )
    start = time.perf_counter()
    model.learn(
        total_timesteps=10 * episodes * steps_per_episode,
        callback=StopTrainingOnMaxEpisodes(max_episodes=episodes),
    )
    train_s = time.perf_counter() - start
    training = dict(protects=counted.protects, overspeed=counted.overspeed)
    execution = execute(ssa_drl.ShieldWrapper(ssa_drl.TrainEnv(section)), model)
    return execution, training, train_s


def episode_length(env):
    """Steps of one episode (distance-stepped: the same for every policy that reaches the stop),
    flat out behind the shield."""
    env.reset(seed=0)
    steps, done = 0, False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.array([1.0], np.float32))
        steps, done = steps + 1, terminated or truncated
    return steps


def execute(env, model):
    obs, _ = env.reset(seed=0)
    protects = overspeed = 0
    energy_kwh, done, info = 0.0, False, {}
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        protects += info.get("intervention") is not None
        overspeed += bool(info["overspeed"])
        energy_kwh += info["energy_traction_kwh"] - info["energy_regen_kwh"]
        done = terminated or truncated
    return dict(
        running_time_s=info["time_s"],
        energy_net_kwh=energy_kwh,
        protects=protects,
        overspeed_steps=overspeed,
        stopped=bool(terminated) and info["vel_mps"] < 0.5,
    )


PIPELINE = """name = "sb3-comparison"
experiment = "basic"
line = "{line}"
[grid]
sections = ["{section}"]
algos = ["sac"]
variants = ["shield"]
seeds = {seeds}
[budget]
episodes = {episodes}
execution_episodes = 1
[training]
reward_scale = {reward_scale}
{sac}"""


def our_cells(args, results):
    """Runs our Shield-SAC cells (the pipeline skips done ones) and reads their episodes; with
    `--our-lr` in a folder of their own (their keys differ, their partitions do not)."""
    if args.our_lr is not None:
        results = results / f"our-lr={args.our_lr}"
    with tempfile.TemporaryDirectory() as tmp:
        pipeline = Path(tmp) / "sb3-comparison.toml"
        pipeline.write_text(
            PIPELINE.format(
                line=ROOT / "pipelines/lines/chengdu-line17.toml",
                section=args.section,
                seeds=list(args.seeds),
                episodes=args.episodes,
                reward_scale=args.reward_scale,
                sac=""
                if args.our_lr is None
                else f"[sac]\nactor_lr = {args.our_lr}\nvalue_lr = {args.our_lr}\nq_lr = {args.our_lr}\n",
            )
        )
        subprocess.run(
            [args.ssa_drl, "run", str(pipeline), "--results", str(results), "--quiet",
             "--jobs", str(args.jobs)],
            check=True,
            env={**os.environ, "RUST_MIN_STACK": os.environ.get("RUST_MIN_STACK", "67108864")},
        )
    rows = {}
    for seed in args.seeds:
        cell = results / f"experiment=basic/algo=sac/variant=shield/section={args.section}/seed={seed}"
        episodes = pq.read_table(cell / "episodes.parquet").to_pylist()
        timings = pq.read_table(cell / "timings.parquet").to_pylist()
        run = [e for e in episodes if e["phase"] == "execution"][0]
        rows[seed] = (
            dict(
                running_time_s=run["running_time_s"],
                energy_net_kwh=run["energy_net_kwh"],
                protects=run["interventions"],
                overspeed_steps=run["overspeed_steps"],
                stopped=run["stopped"],
            ),
            dict(
                protects=sum(e["interventions"] for e in episodes if e["phase"] == "training"),
                overspeed=sum(e["overspeed_steps"] for e in episodes if e["phase"] == "training"),
            ),
            sum(t["wall_time_s"] for t in timings if t["phase"] == "training"),
        )
    return rows


def main():
    args = arguments()
    import ssa_drl

    schedule_s = ssa_drl.TrainEnv(args.section).scheduled_time_s
    results = Path(args.results or tempfile.mkdtemp(prefix="sb3-vs-shield-sac-"))
    ours = our_cells(args, results)
    table = []
    for seed in args.seeds:
        ours_name = "ssa-drl Shield-SAC" + ("" if args.our_lr is None else f" lr {args.our_lr}")
        runs = [(ours_name, ours[seed])]
        if not args.skip_sb3:
            runs.append(("SB3 SAC + ShieldWrapper",
                         sb3_cell(args.section, args.episodes, seed, args.reward_scale,
                                  args.sb3_lr)))
        for who, (execution, training, train_s) in runs:
            table.append(dict(agent=who, seed=seed, **execution,
                              training_protects=training["protects"],
                              training_overspeed=training["overspeed"], training_wall_s=train_s))
            print_row(table[-1], schedule_s, file=sys.stderr)
    report(table, args, schedule_s)
    if args.out:
        import csv

        with open(args.out, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(table[0]))
            w.writeheader()
            w.writerows(table)


def print_row(r, schedule_s, file=sys.stdout):
    print(
        f"| {r['agent']} | {r['seed']} | {r['running_time_s']:.1f} | "
        f"{r['running_time_s'] - schedule_s:+.1f} | {r['energy_net_kwh']:.2f} | {r['protects']} | "
        f"{r['overspeed_steps']} | {r['training_protects']} | {r['training_overspeed']} | "
        f"{r['training_wall_s']:.0f} |",
        file=file,
    )


def report(table, args, schedule_s):
    print(
        f"\n{args.section} (schedule {schedule_s:.1f} s), {args.episodes} training episodes, "
        f"reward scale {args.reward_scale}, SB3 learning rate {args.sb3_lr}\n"
    )
    print("| agent | seed | running time s | vs schedule s | net energy kWh | exec protects "
          "| exec overspeed | training protects | training overspeed | training wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in table:
        print_row(r, schedule_s)
    print()
    for who in dict.fromkeys(r["agent"] for r in table):
        rows = [r for r in table if r["agent"] == who]
        mean = lambda k: statistics.fmean(r[k] for r in rows)  # noqa: E731
        print(
            f"{who}: mean running time {mean('running_time_s'):.1f} s, net energy "
            f"{mean('energy_net_kwh'):.2f} kWh, execution protects {mean('protects'):.1f}, "
            f"overspeed steps {sum(r['overspeed_steps'] + r['training_overspeed'] for r in rows)}"
            f", stopped {sum(r['stopped'] for r in rows)} of {len(rows)}, training wall "
            f"{mean('training_wall_s'):.0f} s"
        )


if __name__ == "__main__":
    main()
