"""A stable-baselines3 SAC learning run with the same settings and the same eval.csv format as
`dembpo train --algo sac`, for the learning-curve comparison in docs/sac.md.

Usage: "$(bash scripts/venv.sh bench benches/requirements-bench.txt)" benches/sac_sb3_run.py --env Hopper-v5 --steps 100000 --seed 0 \
           --out /tmp/sb3-hopper-s0 [--init-steps 5000] [--eval-interval 5000] [--eval-episodes 10]

Settings are dembpo's SAC defaults (which are the SAC paper's and SB3's, except
`learning_starts`, set to dembpo's `train.init_steps`): 256x256 ReLU, lr 3e-4, batch 256,
tau 5e-3, gamma 0.99, one gradient step per env step, automatic entropy with target -dim(A),
replay 1e6. Evaluation: deterministic policy on a separate environment, episode i of every
evaluation reset with seed `seed + 1_000_000 + i`, as dembpo does.
Requires stable-baselines3 2.9, gymnasium 1.4.0, mujoco 3.17.0, torch (CPU): benches/requirements-bench.txt.
"""

import argparse
import os
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback

EVAL_SEED_OFFSET = 1_000_000


def evaluate(model, env, episodes, seed):
    returns, lengths = [], []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + EVAL_SEED_OFFSET + i)
        done, ret, n = False, 0.0, 0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, term, trunc, _ = env.step(action)
            ret += float(r)
            n += 1
            done = term or trunc
        returns.append(ret)
        lengths.append(n)
    return np.array(returns), np.array(lengths)


class EvalCsv(BaseCallback):
    def __init__(self, env_id, interval, episodes, seed, out, total):
        super().__init__()
        self.env = gym.make(env_id)
        self.interval, self.episodes, self.seed, self.total = interval, episodes, seed, total
        self.file = open(os.path.join(out, "eval.csv"), "w")
        self.file.write(
            "step,eval/return,eval/return_std,eval/return_min,eval/return_max,eval/length\n"
        )
        self.start = time.time()

    def _on_step(self):
        step = self.num_timesteps
        if step % self.interval == 0 or step == self.total:
            r, n = evaluate(self.model, self.env, self.episodes, self.seed)
            self.file.write(
                f"{step},{r.mean()},{r.std()},{r.min()},{r.max()},{n.mean()}\n"
            )
            self.file.flush()
            print(
                f"step {step}: eval return {r.mean():.1f} ± {r.std():.1f}, "
                f"{step / (time.time() - self.start):.0f} steps/s",
                flush=True,
            )
        return True


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    p.add_argument("--init-steps", type=int, default=5000)
    p.add_argument("--eval-interval", type=int, default=5000)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args()
    os.makedirs(a.out, exist_ok=False)
    torch.set_num_threads(a.threads)
    env = gym.make(a.env)
    model = SAC(
        "MlpPolicy",
        env,
        learning_rate=3e-4,
        buffer_size=1_000_000,
        learning_starts=a.init_steps,
        batch_size=256,
        tau=0.005,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        ent_coef="auto",
        target_entropy="auto",
        seed=a.seed,
        device="cpu",
        verbose=0,
    )
    cb = EvalCsv(a.env, a.eval_interval, a.eval_episodes, a.seed, a.out, a.steps)
    t0 = time.time()
    model.learn(total_timesteps=a.steps, callback=cb)
    print(f"done: {a.steps} steps in {time.time() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
