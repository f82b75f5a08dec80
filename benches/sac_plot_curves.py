"""Plots dembpo's and stable-baselines3's SAC evaluation curves (eval.csv of each run) into one
PNG and prints the returns at chosen steps as a Markdown table (docs/sac.md).

    "$(bash scripts/venv.sh bench benches/requirements-bench.txt)" benches/sac_plot_curves.py --dembpo RUN/eval.csv --sb3 RUN/eval.csv \
        --title "Hopper-v5, seed 0" --out docs/sac-hopper.png [--at 25000 50000 75000 100000]
"""

import argparse
import csv

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    step = [int(r["step"]) for r in rows]
    mean = [float(r["eval/return"]) for r in rows]
    std = [float(r["eval/return_std"]) for r in rows]
    return step, mean, std


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--dembpo", required=True)
    p.add_argument("--sb3", required=True)
    p.add_argument("--title", default="")
    p.add_argument("--out", required=True)
    p.add_argument("--at", type=int, nargs="*", default=[25_000, 50_000, 75_000, 100_000])
    a = p.parse_args()
    runs = {"dembpo SAC": read(a.dembpo), "stable-baselines3 SAC": read(a.sb3)}
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    for name, (s, m, sd) in runs.items():
        ax.plot(s, m, label=name, marker="o", markersize=3)
        ax.fill_between(s, [x - y for x, y in zip(m, sd)], [x + y for x, y in zip(m, sd)], alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("evaluation return (10 episodes, deterministic)")
    ax.set_title(a.title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(a.out)
    print("| step | " + " | ".join(runs) + " |")
    print("|---|" + "---|" * len(runs))
    for at in a.at:
        cells = []
        for s, m, sd in runs.values():
            cells.append(f"{m[s.index(at)]:.1f} ± {sd[s.index(at)]:.1f}" if at in s else "–")
        print(f"| {at} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
