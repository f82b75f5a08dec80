"""Side-by-side: the NN engine's criterion benches (benches/nn_engine.rs) and the same workloads
in PyTorch, in one invocation, with ratios (docs/design.md §3; issue 4).

    bash benches/nn_vs_torch.sh [--rounds N] [--skip-cargo] [--markdown]   (sets up its pinned venv, then runs this)

Both sides use 2 threads, timed on the wall clock; then both again on 1 thread, timed in thread
CPU time (rows `*_1t`), which other jobs on a shared machine do not distort. The two sides take
turns: each of `--rounds` rounds (default 3) runs, workload by workload, one short criterion
measurement of ours (the bench executable, filtered to that workload) and then PyTorch's, so a
host whose speed drifts between minutes slows both sides of a ratio alike; the speed-up printed
is the median of the rounds' ratios, with their range. PyTorch figures are medians of 7 samples
per round (15 with --skip-cargo; each the mean of enough iterations to last ≥ 0.2 s, after
warm-up); ours are criterion's medians, read from $CARGO_TARGET_DIR/criterion (default target/).
FLOP counts are the GEMMs' (2 per multiply-add): a training step is forward + parameter
gradients + input gradients of all layers but the first. The load average before and after is
printed, since the machine is shared, and before every round the latency between CPUs 0 and 1
(benches/core_to_core.rs: how far apart the host has put them, one of the things 2-thread
times on a virtual machine move with).
"""

import argparse
import pathlib
import statistics
import time

import torch
import torch.nn.functional as F

from rounds import bench_executable, core_to_core, criterion_median, median_seconds, run_criterion

THREADS = 2
SA, TARGETS, BATCH, MEMBERS, ROLLOUT = 14, 12, 256, 7, 100_000
MBPO_DECAY = [2.5e-5, 5e-5, 7.5e-5, 7.5e-5, 1e-4]


CLOCK = time.perf_counter


def timed(fn, samples=15, min_sample=0.2, warmup=5):
    """Median over `samples` of the mean time per call, on CLOCK (wall, or thread CPU time)."""
    return median_seconds(fn, CLOCK, samples, min_sample, warmup)


def train_flops(dims, rows):
    macs = sum(i * o for i, o in zip(dims[:-1], dims[1:]))
    first = dims[0] * dims[1]
    return 2 * rows * (2 * macs + macs - first)


def forward_flops(dims, rows):
    return 2 * rows * sum(i * o for i, o in zip(dims[:-1], dims[1:]))


def torch_sgemm():
    a, b = torch.rand(256, 256), torch.rand(256, 256)
    return (lambda: torch.mm(a, b)), 2 * 256**3, {}


def torch_critic_step():
    dims = [SA, 256, 256, 1]
    net = torch.nn.Sequential(
        torch.nn.Linear(SA, 256), torch.nn.ReLU(),
        torch.nn.Linear(256, 256), torch.nn.ReLU(),
        torch.nn.Linear(256, 1),
    )
    opt = torch.optim.Adam(net.parameters(), lr=3e-4)
    x, y = torch.rand(BATCH, SA) * 2 - 1, torch.rand(BATCH, 1) * 2 - 1

    def step():
        loss = F.mse_loss(net(x), y)
        opt.zero_grad()
        loss.backward()
        opt.step()

    return step, train_flops(dims, BATCH), {}


def ensemble(dims, requires_grad):
    ws, bs = [], []
    for i, o in zip(dims[:-1], dims[1:]):
        bound = 1.0 / i**0.5
        ws.append(((torch.rand(MEMBERS, o, i) * 2 - 1) * bound).requires_grad_(requires_grad))
        bs.append(((torch.rand(MEMBERS, o) * 2 - 1) * bound).requires_grad_(requires_grad))
    max_lv = torch.full((MEMBERS, TARGETS), 0.5, requires_grad=requires_grad)
    min_lv = torch.full((MEMBERS, TARGETS), -10.0, requires_grad=requires_grad)
    return ws, bs, max_lv, min_lv


def ensemble_forward(ws, bs, max_lv, min_lv, x):
    h = x
    for l in range(len(ws)):
        h = torch.baddbmm(bs[l][:, None, :], h, ws[l].transpose(1, 2))
        if l + 1 < len(ws):
            h = F.silu(h)
    mean, raw = h[..., :TARGETS], h[..., TARGETS:]
    lv = max_lv[:, None, :] - F.softplus(max_lv[:, None, :] - raw)
    lv = min_lv[:, None, :] + F.softplus(lv - min_lv[:, None, :])
    return mean, lv


def torch_ensemble_step():
    dims = [SA, 200, 200, 200, 200, 2 * TARGETS]
    ws, bs, max_lv, min_lv = ensemble(dims, True)
    opt = torch.optim.Adam(ws + bs + [max_lv, min_lv], lr=1e-3)
    x = torch.rand(MEMBERS, BATCH, SA) * 2 - 1
    y = torch.rand(MEMBERS, BATCH, TARGETS) * 2 - 1

    def step():
        mean, lv = ensemble_forward(ws, bs, max_lv, min_lv, x)
        nll = (((mean - y) ** 2) * torch.exp(-lv) + lv).mean(dim=(1, 2)).sum()
        penalty = 0.01 * (max_lv.sum() - min_lv.sum())
        l2 = sum(lam / 2 * (w**2).sum() for lam, w in zip(MBPO_DECAY, ws))
        loss = nll + penalty + l2
        opt.zero_grad()
        loss.backward()
        opt.step()

    return step, MEMBERS * train_flops(dims, BATCH), {}


def torch_ensemble_forward():
    dims = [SA, 200, 200, 200, 200, 2 * TARGETS]
    params = ensemble(dims, False)
    per_member = -(-ROLLOUT // MEMBERS)
    x = torch.rand(MEMBERS, per_member, SA) * 2 - 1

    def fwd():
        with torch.no_grad():
            ensemble_forward(*params, x)

    return fwd, forward_flops(dims, MEMBERS * per_member), {"min_sample": 0.0, "warmup": 2}


NAMES = ["sgemm_256", "sgemm_256_portable", "critic_step", "ensemble_step", "ensemble_forward"]
WORKLOADS = NAMES + [n + "_1t" for n in NAMES if n != "sgemm_256_portable"]
BUILDERS = {
    "sgemm_256": torch_sgemm,
    "critic_step": torch_critic_step,
    "ensemble_step": torch_ensemble_step,
    "ensemble_forward": torch_ensemble_forward,
}


def ours(exe, name):
    """Criterion's median of `nn/NAME` in seconds: measured now by `exe`, or (exe None) the last
    result on disk."""
    if exe is None:
        return criterion_median("nn", name)
    return run_criterion(exe, "nn", name)


def load():
    return " ".join(pathlib.Path("/proc/loadavg").read_text().split()[:3])


def fmt_time(s):
    return f"{s * 1e3:.3f} ms" if s >= 1e-3 else f"{s * 1e6:.1f} µs"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-cargo", action="store_true",
                    help="reuse the last criterion results (one PyTorch round, nothing interleaved)")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (default 3)")
    ap.add_argument("--markdown", action="store_true", help="print a RESULTS.md table")
    args = ap.parse_args()
    if args.rounds < 1:
        raise SystemExit("error: --rounds must be at least 1")
    global CLOCK
    load_before = load()
    exe = None if args.skip_cargo else bench_executable("nn_engine")
    rounds = 1 if args.skip_cargo else args.rounds
    samples = 15 if rounds == 1 else 7
    # PyTorch's workloads, built once per thread count (their tensors are the inputs)
    torch.set_num_threads(THREADS)
    built = {name: BUILDERS[name]() for name in BUILDERS}
    torch.set_num_threads(1)
    built.update({name + "_1t": BUILDERS[name]() for name in BUILDERS})
    built["sgemm_256_portable"] = built["sgemm_256"]
    pairs = {name: [] for name in WORKLOADS}
    for r in range(rounds):
        if not args.skip_cargo:
            print(f"round {r + 1}/{rounds}: {core_to_core()}", flush=True)
        for name in WORKLOADS:
            # one thread, in thread CPU time: what a loaded machine does not distort
            one = name.endswith("_1t")
            torch.set_num_threads(1 if one else THREADS)
            CLOCK = time.thread_time if one else time.perf_counter
            t_ours = ours(exe, name)
            fn, _, kw = built[name]
            t_peer = timed(fn, samples=min(samples, 7) if kw else samples, **kw)
            pairs[name].append((t_ours, t_peer))
            if not args.markdown:
                print(f"round {r + 1}/{rounds} {name}: dembpo {fmt_time(t_ours)}, "
                      f"PyTorch {fmt_time(t_peer)}, {t_peer / t_ours:.2f}×", flush=True)
    CLOCK = time.perf_counter
    load_after = load()
    bars = {"critic_step": 2.0, "ensemble_step": 1.5, "ensemble_forward": 1.5}  # docs/design.md §3, issue 17
    bars.update({k + "_1t": v for k, v in bars.items()})
    rows = []
    for name in WORKLOADS:
        flops = built[name][1]
        t_ours = statistics.median(o for o, _ in pairs[name])
        t_peer = statistics.median(p for _, p in pairs[name])
        ratios = [p / o for o, p in pairs[name]]
        ratio = statistics.median(ratios)
        bar = bars.get(name)
        verdict = "" if bar is None else ("meets" if ratio >= bar else "short of") + f" ≥ {bar}×"
        rows.append((name, t_ours, flops / t_ours / 1e9, t_peer, flops / t_peer / 1e9, ratio,
                     f"{min(ratios):.2f}–{max(ratios):.2f}×", verdict))
    print(f"torch {torch.__version__} (MKL: {torch.backends.mkl.is_available()}), {THREADS} threads; "
          f"{rounds} round(s); load average {load_before} → {load_after}")
    if args.markdown:
        print("| workload | dembpo (median) | GFLOP/s | PyTorch (median) | GFLOP/s | speed-up | rounds | bar |")
        print("|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r[0]} | {fmt_time(r[1])} | {r[2]:.0f} | {fmt_time(r[3])} | {r[4]:.0f} | {r[5]:.2f}× | {r[6]} | {r[7]} |")
    else:
        print(f"{'workload':20} {'dembpo':>12} {'GFLOP/s':>8} {'PyTorch':>12} {'GFLOP/s':>8} {'ratio':>7} {'rounds':>12}  bar")
        for r in rows:
            print(f"{r[0]:20} {fmt_time(r[1]):>12} {r[2]:8.0f} {fmt_time(r[3]):>12} {r[4]:8.0f} {r[5]:6.2f}× {r[6]:>12}  {r[7]}")


if __name__ == "__main__":
    main()
