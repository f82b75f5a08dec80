#!/usr/bin/env python3
"""Gymnasium's env-steps-per-second peer for `dembpo env bench` (run through benches/env_speed.sh).

For each environment id: `gymnasium.make(id)` with the standard wrappers a user gets (TimeLimit,
OrderEnforcing, PassiveEnvChecker), `reset(seed=...)`, seed the action space, then step with
`env.action_space.sample()` actions, resetting whenever `terminated or truncated`. After a
warm-up, `--repeats` timed runs of `--steps` steps each (the loop keeps going across runs; resets
inside a run are timed, as they are part of stepping through episodes). Prints one line per env:

    gymnasium <EnvId> <median steps per second>
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings

import gymnasium

ENV_IDS = [
    "Hopper-v5",
    "Walker2d-v5",
    "HalfCheetah-v5",
    "Ant-v5",
    "Humanoid-v5",
    "InvertedPendulum-v5",
    "InvertedDoublePendulum-v5",
]


def bench(env_id: str, steps: int, repeats: int, warmup: int, seed: int) -> list[float]:
    env = gymnasium.make(env_id)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    sample = env.action_space.sample
    step = env.step
    reset = env.reset

    def run(n: int) -> None:
        for _ in range(n):
            _, _, terminated, truncated, _ = step(sample())
            if terminated or truncated:
                reset()

    run(warmup)
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run(steps)
        rates.append(steps / (time.perf_counter() - t0))
    env.close()
    return rates


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("envs", nargs="*", default=ENV_IDS, help="Gymnasium ids (default: all seven)")
    p.add_argument("--steps", type=int, default=20_000, help="steps per timed run")
    p.add_argument("--repeats", type=int, default=5, help="timed runs; the median is printed")
    p.add_argument("--warmup", type=int, default=2_000, help="untimed steps first")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--verbose", action="store_true", help="also print every run to stderr")
    args = p.parse_args()
    if args.steps <= 0 or args.repeats <= 0 or args.warmup < 0:
        p.error("--steps and --repeats must be positive, --warmup non-negative")
    # MuJoCo's compile warning for half_cheetah.xml (deprecated settotalmass) goes to stderr from
    # C and cannot be silenced here; Python-side warnings are silenced to keep the output clean.
    warnings.simplefilter("ignore")
    for env_id in args.envs:
        rates = bench(env_id, args.steps, args.repeats, args.warmup, args.seed)
        if args.verbose:
            print(f"# {env_id}: " + " ".join(f"{r:.0f}" for r in rates), file=sys.stderr)
        print(f"gymnasium {env_id} {statistics.median(rates):.1f}", flush=True)


if __name__ == "__main__":
    main()
