"""Metrics of the paper's tables: success, distance until intervention, SPL, and paired intervals.

- success: within the success radius of the goal pose with no intervention;
- distance until intervention: metres driven until the first intervention (collision, no progress,
  leaving the world, time limit), or the whole trial's distance when it succeeded;
- SPL = S * l / max(p, l), l the geodesic route length, p the path driven (Anderson et al.);
- Wilson score intervals for success rates; a paired bootstrap over the trials two methods share
  for the difference in success and the ratio of mean distances until intervention.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from typing import Any

import numpy as np

INTERVENTIONS = ("collision", "no_progress", "left_world", "time_limit", "arrived_elsewhere")


def spl(success: bool, route_length_m: float, driven_m: float) -> float:
    return float(success) * route_length_m / max(driven_m, route_length_m, 1e-9)


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def summarize(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per method (a row's ``method``: a method or its label): success rate, mean distance until
    intervention, SPL, counts per cell (scenario and difficulty) and per condition, the endings
    (``reasons``), and the map diagnostics where the rows have them (the mean share of frames
    localized at the right place, the median longest hop of the start's route and the median
    distance of the goal node from the goal; the trials whose start route does not reach the goal
    node, ``no_route``). ``diagnostic`` is set for an oracle's rows: they read ground truth."""
    by_method: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by_method[r["method"]].append(r)
    out = {}
    for method, rs in sorted(by_method.items()):
        cells: dict[str, dict[str, int]] = defaultdict(lambda: {"success": 0, "trials": 0})
        conditions: dict[str, dict[str, int]] = defaultdict(lambda: {"success": 0, "trials": 0})
        for r in rs:
            for cell in (cells[f"{r['scenario']}/{r['difficulty']}"], conditions[r.get("condition", "nominal")]):
                cell["trials"] += 1
                cell["success"] += int(r["success"])
        reasons = Counter(str(r.get("reason", "goal" if r["success"] else "unknown")) for r in rs)
        diagnostic = next((r["diagnostic"] for r in rs if r.get("diagnostic")), None)
        out[method] = {
            "component": rs[0].get("component", method),
            "controller": rs[0].get("controller"),
            "recovery": rs[0].get("recovery"),  # None: rows made before they said
            "diagnostic": diagnostic,
            "conditions": dict(conditions),
            "reasons": dict(reasons.most_common()),
            "collided_with": dict(Counter(str(r["collided_with"]) for r in rs
                                          if r.get("reason") == "collision" and r.get("collided_with")).most_common()),
            "right_place_share": _mean(r.get("right_place_share") for r in rs),
            "route_longest_hop_m": _median(r.get("route_longest_hop_m") for r in rs),
            "goal_node_m": _median(r.get("goal_node_m") for r in rs),
            # None where the rows do not say (made before rows carried the map diagnostics)
            "no_route": (sum(1 for r in rs if r.get("route_reaches_goal") is False)
                         if any("route_reaches_goal" in r for r in rs) else None),
            "success_rate": float(np.mean([r["success"] for r in rs])),
            "distance_until_intervention_m": float(np.mean([r["distance_until_intervention_m"] for r in rs])),
            "spl": float(np.mean([r["spl"] for r in rs])),
            "trials": len(rs),
            "cells": dict(sorted(cells.items())),
            "time_lost_s": float(np.mean([r.get("time_lost_s", 0.0) for r in rs])),
            "recoveries": int(sum(r.get("recoveries", 0) for r in rs)),
            "recoveries_succeeded": int(sum(r.get("recoveries_succeeded", 0) for r in rs)),
            "lost": lost_figures(rs),
        }
    return out


def lost_figures(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]] | None:
    """Per condition (and ``"all"``), from the rows' lost diagnostics: the share of frames called
    lost when the robot was more than 3 m from every map node (``off_map``) and when it was not
    (``on_map``), the lost spells, the share of those that ended localized at the right place, and
    the median length of a spell (s). None where the rows do not carry them (made before they did)."""
    if not any(r.get("lost_spells") is not None for r in rows):
        return None
    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        if r.get("lost_spells") is not None:
            groups[r.get("condition", "nominal")].append(r)
            groups["all"].append(r)
    out = {}
    for name, rs in groups.items():
        total = {k: sum(int(r[k]) for r in rs) for k in ("off_map_frames", "off_map_lost", "on_map_frames",
                                                          "on_map_lost", "lost_spells", "lost_spells_right_place")}
        lengths = [float(x) for r in rs for x in r.get("lost_spell_s") or []]
        out[name] = {
            **total,
            "off_map_lost_share": total["off_map_lost"] / total["off_map_frames"] if total["off_map_frames"] else None,
            "on_map_lost_share": total["on_map_lost"] / total["on_map_frames"] if total["on_map_frames"] else None,
            "right_place_share": total["lost_spells_right_place"] / total["lost_spells"] if total["lost_spells"]
            else None,
            "median_lost_s": float(np.median(lengths)) if lengths else None,
        }
    return dict(sorted(out.items(), key=lambda kv: (kv[0] == "all", kv[0])))


def _mean(values: Any) -> float | None:
    v = [float(x) for x in values if x is not None]
    return float(np.mean(v)) if v else None


def _median(values: Any) -> float | None:
    v = [float(x) for x in values if x is not None]
    return float(np.median(v)) if v else None


def paired(rows: list[dict[str, Any]], a: str, b: str, resamples: int, seed: int = 0) -> dict[str, Any] | None:
    """Method a against b over their shared trials: success difference and distance ratio, with
    paired bootstrap 95 % intervals (trials resampled together for both methods)."""
    ra = {r["trial_id"]: r for r in rows if r["method"] == a}
    rb = {r["trial_id"]: r for r in rows if r["method"] == b}
    shared = sorted(set(ra) & set(rb))
    if not shared:
        return None
    sa = np.array([float(ra[t]["success"]) for t in shared])
    sb = np.array([float(rb[t]["success"]) for t in shared])
    da = np.array([ra[t]["distance_until_intervention_m"] for t in shared])
    db = np.array([rb[t]["distance_until_intervention_m"] for t in shared])
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(shared), (resamples, len(shared)))
    diff = (sa[idx] - sb[idx]).mean(1)
    ratio = da[idx].mean(1) / np.maximum(db[idx].mean(1), 1e-9)

    def interval(point: float, samples: np.ndarray) -> dict[str, float]:
        lo, hi = np.percentile(samples, [2.5, 97.5])
        return {"mean": float(point), "lo": float(lo), "hi": float(hi)}

    return {"trials": len(shared),
            "success_diff": interval(float((sa - sb).mean()), diff),
            "distance_ratio": interval(float(da.mean() / max(db.mean(), 1e-9)), ratio)}


def paired_all(rows: list[dict[str, Any]], resamples: int, seed: int = 0) -> dict[str, Any]:
    """Every ordered pair of methods over their shared trials; diagnostic rows (oracles, which read
    the simulator's ground truth) are left out: they are not methods."""
    methods = sorted({r["method"] for r in rows if not r.get("diagnostic")})
    out = {}
    for a in methods:
        for b in methods:
            if a != b:
                result = paired(rows, a, b, resamples, seed)
                if result is not None:
                    out[f"{a}__vs__{b}"] = result
    return out
