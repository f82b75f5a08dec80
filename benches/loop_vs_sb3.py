"""Side by side: one whole model-based round on Hopper-v5 from a fixed state — dembpo's model
training, rollouts, 250 env steps and 5 000 SAC updates, every phase included — against
stable-baselines3's bare SAC update and PyTorch's ensemble training step, in one invocation,
with the ratios (issue 17: the whole loop per policy update should cost <= 1/5 of SB3's bare
update).

    bash benches/loop_vs_sb3.sh [--variants mbpo,dembpo] [--repeats N] [--threads T] [--markdown]

The fixed state: `dembpo train --algo VARIANT --env Hopper-v5 --seed 0` with the variant's
Hopper preset, checkpointed at env step 5 249 — after the 5 000 random steps, the first model
round (at 5 000) and its 249 × 20 SAC updates, one step before the second round. It is made once
per binary and CPU (`target/loop-bench/`, a few minutes) and reused.

One timed repeat resumes a copy of it and runs to step 5 500, where the third round is due. From
its `timing.csv`: the round at 5 250 (stage 1, stage 2 for DEMBPO, rollouts into D_model) plus
everything from then to the round at 5 500 (env steps 5 250–5 499 with their 20 updates each,
sampling, logging) is one round's cost; divided by its 5 000 policy updates it is the loop's
cost per policy update. The third round's own model and rollout time is not counted.

SB3: `SAC.train(gradient_steps=1, batch_size=256)` at Hopper dims, timed as
`benches/sac_vs_sb3.py` times it (7 samples), right after each timed round; the repeat kept is
the one of median ratio. PyTorch: `benches/nn_vs_torch.py`'s ensemble train step (7
members 4×200, batch 256 each). Both peers use the same thread count as dembpo. The load average
before and after is printed: the machine is shared, so stop other work (SIGSTOP) first.
"""

import argparse
import csv
import os
import pathlib
import platform
import shutil
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benches"))

STATE_STEP = 5_249  # one step before the second model round (rounds at 5 000, 5 250, 5 500)
END_STEP = 5_500
ROUND = 250  # Hopper's model_train_freq
G = 20  # Hopper's SAC updates per env step (MBPO's Hopper config)


def load():
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def cpu_name():
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def cpu_kind():
    flags = pathlib.Path("/proc/cpuinfo").read_text() if pathlib.Path("/proc/cpuinfo").exists() else ""
    if " avx512f" in flags:
        return "avx512"
    if " avx2" in flags and " fma" in flags:
        return "avx2"
    return "portable"


def build():
    subprocess.run(["cargo", "build", "--release", "-p", "dembpo"], cwd=ROOT, check=True)
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    return target, target / "release" / "dembpo"


def binary_id(binary):
    st = binary.stat()
    return f"{st.st_size}-{int(st.st_mtime)}"


def train_args(variant, threads):
    return [
        "train", "--algo", variant, "--env", "Hopper-v5", "--seed", "0", "--steps", str(END_STEP),
        "--set", f"train.checkpoint_interval={STATE_STEP}", "--set", f"threads={threads}",
        "--quiet", "--progress-every", "0",
    ]


def make_state(binary, state, variant, threads):
    """The run folder holding the checkpoint at STATE_STEP (made once, then reused)."""
    done = state / "state.ok"
    if done.exists():
        return
    if state.exists():
        shutil.rmtree(state)
    state.parent.mkdir(parents=True, exist_ok=True)
    print(f"making the fixed state for {variant} (once): {state}", flush=True)
    t0 = time.perf_counter()
    cmd = [str(binary)] + train_args(variant, threads) + ["--out", str(state / "run")]
    proc = subprocess.Popen(cmd)
    ckpt = state / "run" / "checkpoints" / f"step-{STATE_STEP:012d}.ckpt"
    # The state is the checkpoint at STATE_STEP (written atomically: it exists only when whole);
    # the rest of the run is not needed, so it is stopped there (it checkpoints and exits).
    while proc.poll() is None:
        if ckpt.exists():
            proc.terminate()
            proc.wait()
            break
        time.sleep(1)
    if not ckpt.exists():
        raise SystemExit(f"the state run ended (exit {proc.returncode}) without {ckpt}")
    print(f"  state made in {time.perf_counter() - t0:.0f} s", flush=True)
    done.write_text(f"{STATE_STEP}\n")


def timed_round(binary, state, scratch):
    """Resume a copy of the state to END_STEP; returns (seconds per phase, wall seconds)."""
    if scratch.exists():
        shutil.rmtree(scratch)
    shutil.copytree(state / "run", scratch, symlinks=True)
    ckpts = scratch / "checkpoints"
    for p in ckpts.iterdir():
        if p.name != f"step-{STATE_STEP:012d}.ckpt":
            p.unlink()
    for name in (".complete", "run.lock"):
        (scratch / name).unlink(missing_ok=True)
    t0 = time.perf_counter()
    subprocess.run(
        [str(binary), "train", "--quiet", "--progress-every", "0", "--resume", str(scratch)],
        check=True,
    )
    wall = time.perf_counter() - t0
    rows = {int(r["step"]): r for r in csv.DictReader(open(scratch / "timing.csv"))}
    first, second = rows[STATE_STEP + 1], rows[END_STEP]
    phases = {
        "model": float(first["time/model_s"]),
        "rollout": float(first["time/rollout_s"]),
        "policy": float(second["time/policy_s"]),
        "other": float(second["time/other_s"]),
    }
    return phases, wall


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", default="mbpo,dembpo", help="comma-separated model-based variants")
    ap.add_argument("--repeats", type=int, default=1, help="timed rounds per variant (median kept)")
    ap.add_argument("--threads", type=int, default=2, help="GEMM threads for dembpo and both peers")
    ap.add_argument("--skip-peers", action="store_true", help="time dembpo only")
    ap.add_argument("--markdown", action="store_true", help="print a RESULTS.md table")
    a = ap.parse_args()
    if a.repeats < 1 or a.threads < 1:
        raise SystemExit("--repeats and --threads must be at least 1")
    before = load()
    target, binary = build()
    base = target / "loop-bench" / f"{cpu_kind()}-{binary_id(binary)}-t{a.threads}"
    sb3 = None
    if not a.skip_peers:
        import torch
        from sac_vs_sb3 import Sb3
        import nn_vs_torch

        torch.set_num_threads(a.threads)
        sb3 = Sb3()
    # each timed round is followed by SB3's update in the same minute, so that a host whose
    # speed drifts slows both sides of a repeat's ratio alike; the median repeat is kept
    results = {}
    for variant in a.variants.split(","):
        state = base / variant
        make_state(binary, state, variant, a.threads)
        runs = []
        for _ in range(a.repeats):
            phases, wall = timed_round(binary, state, base / f"{variant}-timed")
            theirs = None if sb3 is None else sb3.seconds(a.threads, time.perf_counter, samples=7)
            runs.append((phases, wall, theirs))
        runs.sort(key=lambda r: sum(r[0].values()) / (r[2] or 1.0))
        results[variant] = runs[len(runs) // 2]
    peers = {}
    if sb3 is not None:
        torch.set_num_threads(a.threads)
        fn, _flops, _ = nn_vs_torch.torch_ensemble_step()
        peers["torch_ensemble_step"] = nn_vs_torch.timed(fn)
        torch_version = torch.__version__
    after = load()
    updates = ROUND * G
    print(f"CPU: {cpu_name()} ({cpu_kind()} kernels), {a.threads} thread(s); "
          f"load average before: {before}; after: {after}")
    if a.markdown:
        print("| variant | model | rollouts | policy | other | round | per policy update | SB3 bare update | SB3 / ours | bar |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for variant, (ph, wall, theirs) in results.items():
        total = sum(ph.values())
        per = total / updates
        ratio = f"{theirs / per:.2f}x" if theirs else "-"
        sb3_ms = f"{theirs * 1e3:.2f} ms" if theirs else "-"
        if a.markdown:
            print(f"| {variant} | {ph['model']:.1f} s | {ph['rollout']:.1f} s | {ph['policy']:.1f} s | "
                  f"{ph['other']:.1f} s | {total:.1f} s | {per * 1e3:.2f} ms | {sb3_ms} | {ratio} | >= 5x |")
        else:
            print(f"{variant}: model {ph['model']:.1f} s, rollouts {ph['rollout']:.1f} s, policy "
                  f"{ph['policy']:.1f} s ({ph['policy'] / updates * 1e3:.2f} ms/update), other "
                  f"{ph['other']:.1f} s; one round {total:.1f} s = {per * 1e3:.2f} ms per policy "
                  f"update; SB3's bare update {sb3_ms}: ratio {ratio} (bar >= 5x); "
                  f"process wall {wall:.1f} s")
    if "torch_ensemble_step" in peers:
        print(f"PyTorch {torch_version} ensemble train step (7 x 4x200, batch 256): "
              f"{peers['torch_ensemble_step'] * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
