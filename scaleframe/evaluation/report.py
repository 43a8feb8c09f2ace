"""The tables and plots of an evaluation: Table I (methods x scenarios x difficulty) and Table II
(ablations), success rates with Wilson intervals, and top-down trajectories."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from scaleframe.evaluation.metrics import wilson

NAMES = {"ving": "ViNG", "revind": "ReViND", "scale-norecovery": "SCALE w/o recovery", "scale": "SCALE w/ recovery",
         "scale-no-affordance": "w/o affordance", "scale-no-rnn-rnd": "w/o RNN and RND", "scale-no-rnd": "w/o RND",
         "scale-no-rnn": "w/o RNN"}


def table_markdown(summary: dict[str, Any], methods: list[str], scenarios: list[str], difficulties: list[str],
                   title: str) -> str:
    """Success counts per cell, then average success, distance until intervention and SPL."""
    head = ["Method"] + [f"{s} {d}" for s in scenarios for d in difficulties] + [
        "Avg. success", "Avg. dist. until interv. (m)", "SPL"]
    lines = [f"# {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m in methods:
        if m not in summary:
            continue
        s = summary[m]
        cells = []
        for sc in scenarios:
            for d in difficulties:
                c = s["cells"].get(f"{sc}/{d}")
                cells.append(f"{c['success']}/{c['trials']}" if c else "-")
        lines.append("| " + " | ".join([NAMES.get(m, m), *cells, f"{s['success_rate']:.2f}",
                                        f"{s['distance_until_intervention_m']:.1f}", f"{s['spl']:.2f}"]) + " |")
    return "\n".join(lines) + "\n"


def success_plot(rows: list[dict[str, Any]], methods: list[str], difficulties: list[str], path: Path) -> None:
    """Success rate per difficulty and method, with 95 % Wilson intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5), dpi=120)
    width = 0.8 / max(len(methods), 1)
    for i, m in enumerate(methods):
        rates, lo, hi = [], [], []
        for d in difficulties:
            rs = [r for r in rows if r["method"] == m and r["difficulty"] == d]
            k, n = sum(r["success"] for r in rs), len(rs)
            p = k / n if n else 0.0
            a, b = wilson(k, n)
            rates.append(p)
            lo.append(p - a)
            hi.append(b - p)
        x = np.arange(len(difficulties)) + (i - (len(methods) - 1) / 2) * width
        ax.bar(x, rates, width, yerr=[lo, hi], capsize=3, label=NAMES.get(m, m))
    ax.set_xticks(np.arange(len(difficulties)), difficulties)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("Success per difficulty (95 % Wilson intervals)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


PALETTE = [(255, 80, 0), (0, 200, 255), (0, 0, 255), (0, 200, 0), (255, 0, 255), (0, 128, 255), (128, 0, 255),
           (255, 255, 0)]  # BGR


def trajectory_plots(rows: list[dict[str, Any]], methods: list[str], scenarios: list[str], world_configs: dict,
                     pm: Any, out: Path) -> list[Path]:
    """Top-down pictures per scenario with every method's paths (one colour per method)."""
    import cv2

    written = []
    for sc in scenarios:
        info = pm.get("world", sc)
        draw = getattr(info.component.factory, "top_down_trajectories", None)
        if draw is None:
            continue
        paths, colors = [], []
        for i, m in enumerate(methods):
            for r in rows:
                if r["method"] == m and r["scenario"] == sc:
                    paths.append(r["path"])
                    colors.append(PALETTE[i % len(PALETTE)])
        img = draw(world_configs[sc], paths, colors)
        for i, m in enumerate(methods):  # a legend
            cv2.putText(img, NAMES.get(m, m), (8, 18 + 16 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                        PALETTE[i % len(PALETTE)], 1, cv2.LINE_AA)
        path = out / f"trajectories_{sc}.png"
        cv2.imwrite(str(path), img)
        written.append(path)
    return written
