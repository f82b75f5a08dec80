"""Side by side: one full SAC update at Hopper-v5 dimensions, batch 256 — dembpo's criterion
bench (benches/sac_update.rs) and stable-baselines3's `SAC.train(gradient_steps=1)` — in one
invocation, with the ratio (docs/design.md §3: bar >= 3x; SB3 measured 8.7 ms/update here).

    bash benches/sac_vs_sb3.sh [--rounds N] [--skip-cargo] [--markdown]   (sets up its pinned venv, then runs this)

Both sides use 2 threads. SB3: SAC("MlpPolicy") on Hopper-v5 with its defaults (256x256 ReLU,
batch 256, automatic entropy), the replay buffer filled by 2 000 random steps through `learn`
(learning_starts = 2 000, so no update happens there), then `model.train(1, 256)` timed as the
median of 5 samples per round (15 with --skip-cargo), each the mean of enough updates to last
>= 0.5 s, after 20 warm-up updates. Each side also runs on one thread timed in thread CPU time (dembpo's
`update_hopper_1t`, SB3 with `torch.set_num_threads(1)` and `time.thread_time`), which time
spent descheduled on a shared machine does not inflate. The two sides take turns: each of
`--rounds` rounds (default 5) times dembpo (one short criterion run of the bench executable)
and then SB3 (5 samples), on 2 threads and then on 1, and the ratio printed is the median of the
rounds' ratios, with their range, so that a host whose speed drifts between minutes slows both
sides of a ratio alike. One SB3 update samples its batch from the buffer; ours gets a fixed batch (sampling
256 rows is ~10 us of the loop, outside the update). dembpo: criterion's median, read from
$CARGO_TARGET_DIR/criterion (default target/). The load average before and after is printed,
since the machine is shared, and before every round the latency between CPUs 0 and 1
(benches/core_to_core.rs: how far apart the host has put them, one of the things 2-thread
times on a virtual machine move with).
"""

import argparse
import os
import statistics
import time

from rounds import bench_executable, core_to_core, criterion_median, median_seconds, run_criterion

THREADS = 2
SB3_REFERENCE_MS = 8.7  # docs/design.md §3


def load():
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def run_ours(exe, name):
    """`sac/NAME`'s median in seconds: one short criterion run by `exe`, or (exe None) the last
    result on disk."""
    if exe is None:
        return criterion_median("sac", name)
    return run_criterion(exe, "sac", name, seconds=4)


class Sb3:
    """stable-baselines3's SAC on Hopper-v5, its buffer filled once; `seconds` times updates."""

    def __init__(self):
        import gymnasium as gym
        import torch
        from stable_baselines3 import SAC

        self.torch = torch
        torch.set_num_threads(THREADS)
        env = gym.make("Hopper-v5")
        self.model = SAC("MlpPolicy", env, learning_starts=2_000, batch_size=256, seed=0,
                         device="cpu")
        self.model.learn(total_timesteps=2_000)

    def seconds(self, threads, clock, samples):
        self.torch.set_num_threads(threads)
        return median_seconds(lambda: self.model.train(gradient_steps=1, batch_size=256),
                              clock, samples, min_sample=0.5, warmup=20)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--skip-cargo", action="store_true",
                   help="reuse the last criterion results (one SB3 round, nothing interleaved)")
    p.add_argument("--rounds", type=int, default=5,
                   help="interleaved rounds of both sides (default 5)")
    p.add_argument("--markdown", action="store_true")
    a = p.parse_args()
    if a.rounds < 1:
        raise SystemExit("error: --rounds must be at least 1")
    before = load()
    exe = None if a.skip_cargo else bench_executable("sac_update")
    sb3 = Sb3()
    # (name, our bench, SB3 threads, SB3 clock): each round measures the four in this order, so
    # a host whose speed drifts from minute to minute slows both sides of a ratio alike
    kinds = [
        ("2 threads, wall", "update_hopper", THREADS, time.perf_counter),
        ("1 thread, thread CPU time", "update_hopper_1t", 1, time.thread_time),
    ]
    rounds = 1 if a.skip_cargo else a.rounds
    per = {name: [] for name, *_ in kinds}
    for r in range(rounds):
        if not a.skip_cargo:
            print(f"round {r + 1}/{rounds}: {core_to_core()}", flush=True)
        for name, bench, threads, clock in kinds:
            ours = run_ours(exe, bench)
            theirs = sb3.seconds(threads, clock, samples=5 if rounds > 1 else 15)
            per[name].append((ours, theirs))
            if not a.markdown:
                print(f"round {r + 1}/{rounds}, {name}: dembpo {ours * 1e3:.3f} ms, "
                      f"SB3 {theirs * 1e3:.3f} ms, {theirs / ours:.2f}x", flush=True)
    after = load()
    import stable_baselines3

    def summary(pairs):
        ratios = [t / o for o, t in pairs]
        return (statistics.median(o for o, _ in pairs), statistics.median(t for _, t in pairs),
                statistics.median(ratios), min(ratios), max(ratios))

    peer = f"SB3 {stable_baselines3.__version__} (torch {sb3.torch.__version__})"
    if a.markdown:
        print(f"| SAC update, Hopper dims, batch 256 | dembpo | {peer} | ratio, median of "
              f"{rounds} round(s) | range | bar |")
        print("|---|---:|---:|---:|---:|---:|")
        for name, pairs in per.items():
            o, t, med, lo, hi = summary(pairs)
            print(f"| {name} | {o * 1e3:.2f} ms | {t * 1e3:.2f} ms | {med:.2f}x | "
                  f"{lo:.2f}-{hi:.2f}x | >= 3x |")
    else:
        for name, pairs in per.items():
            o, t, med, lo, hi = summary(pairs)
            print(f"{name}: dembpo {o * 1e3:.3f} ms, {peer} {t * 1e3:.3f} ms (medians of "
                  f"{rounds} round(s)); ratio {med:.2f}x, rounds {lo:.2f}-{hi:.2f}x (bar >= 3x)")
        print(f"(docs/design.md reference for SB3: {SB3_REFERENCE_MS} ms/update, 2 threads, idle machine)")
    print(f"load average before: {before}; after: {after}")


if __name__ == "__main__":
    main()
