"""What the side-by-side comparisons share: building a criterion bench and running one of its
workloads for a short measurement (the two sides take turns in rounds), reading criterion's
median, and timing a Python peer's call as the median of several samples."""

import json
import os
import pathlib
import statistics
import subprocess

ROOT = pathlib.Path(__file__).resolve().parent.parent


def bench_executable(bench):
    """Builds `cargo bench --bench BENCH` of dembpo-benches and returns its executable."""
    out = subprocess.run(
        ["cargo", "bench", "-p", "dembpo-benches", "--bench", bench, "--no-run",
         "--message-format=json"],
        cwd=ROOT, check=True, stdout=subprocess.PIPE, text=True,
    ).stdout
    for line in out.splitlines():
        msg = json.loads(line)
        if msg.get("reason") == "compiler-artifact" and msg.get("executable") \
                and msg["target"]["name"] == bench:
            return msg["executable"]
    raise SystemExit(f"error: cargo built no {bench} bench executable")


def criterion_median(group, name):
    """Criterion's last median of GROUP/NAME in seconds, from $CARGO_TARGET_DIR/criterion
    (default target/)."""
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    est = target / "criterion" / group / name / "new" / "estimates.json"
    return json.loads(est.read_text())["median"]["point_estimate"] * 1e-9


def run_criterion(exe, group, name, seconds=3):
    """One short criterion measurement of GROUP/NAME by the bench executable EXE; its median in
    seconds."""
    run = subprocess.run(
        [exe, "--bench", f"^{group}/{name}$", "--noplot", "--warm-up-time", "1",
         "--measurement-time", str(seconds)],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )
    if run.returncode != 0:
        raise SystemExit(f"error: {exe} failed ({run.returncode}):\n{run.stderr}")
    return criterion_median(group, name)


def core_to_core():
    """The one-way latency between CPUs 0 and 1 right now, as `benches/core_to_core.rs` prints
    it: how far apart the host has put the two CPUs."""
    exe = bench_executable("core_to_core")
    out = subprocess.run([exe], cwd=ROOT, check=True, stdout=subprocess.PIPE, text=True).stdout
    return out.strip()


def median_seconds(fn, clock, samples, min_sample, warmup):
    """Median over SAMPLES of the mean time per call of FN on CLOCK (wall or thread CPU time),
    each sample lasting at least MIN_SAMPLE seconds, after WARMUP calls."""
    for _ in range(warmup):
        fn()
    t0 = clock()
    fn()
    iters = max(1, int(min_sample / max(clock() - t0, 1e-7)))
    out = []
    for _ in range(samples):
        t0 = clock()
        for _ in range(iters):
            fn()
        out.append((clock() - t0) / iters)
    return statistics.median(out)
