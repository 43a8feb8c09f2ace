"""Looking at a dataset: summary figures, a contact sheet, and export to other layouts."""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from scaleframe.data.format import DatasetError
from scaleframe.data.reader import OfflineDataset


def summary(ds: OfflineDataset) -> dict[str, Any]:
    """What ``scaleframe data info`` prints: amounts, lighting split, collisions, path length."""
    rate = ds.rate_hz
    lighting: dict[str, dict[str, float]] = {}
    ended_in_collision = 0
    path_m = 0.0
    for t in ds.trajectories:
        entry = lighting.setdefault(t.lighting, {"trajectories": 0, "frames": 0})
        entry["trajectories"] += 1
        entry["frames"] += t.length
        ended_in_collision += bool(ds.collisions[t.stop - 1])
        xy = ds.odom[t.start:t.stop, :2]
        path_m += float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())
    return {
        "path": str(ds.path) if ds.path else None,
        "scenario": ds.attrs.get("scenario"),
        "world_seed": ds.attrs.get("world_seed"),
        "image_size": list(ds.image_size),
        "rate_hz": rate,
        "trajectories": len(ds.trajectories),
        "recordings": int(len(np.unique(ds.traj_recording))),  # continuous drives the trajectories are chunks of
        "frames": ds.num_frames,
        "minutes": round(ds.num_frames / rate / 60.0, 2),
        "lighting": lighting,
        "collision_frames": int(ds.collisions.sum()),
        "trajectories_ending_in_collision": ended_in_collision,
        "path_length_m": round(path_m, 1),  # from odometry, as the robot itself measured it
        "mean_speed_mps": round(path_m / max(ds.num_frames / rate, 1e-9), 3),
        "interrupted": list(ds.interrupted),  # cut short mid-write, not counted above
    }


def format_summary(info: dict[str, Any]) -> str:
    lines = [
        f"{info['path']}: scenario {info['scenario']} (world seed {info['world_seed']}), "
        f"{info['image_size'][0]}x{info['image_size'][1]} at {info['rate_hz']:g} Hz",
        f"  {info['trajectories']} trajectories, {info['frames']} frames, {info['minutes']} minutes in "
        f"{info['recordings']} recording(s), "
        f"{info['path_length_m']} m driven (odometry), mean speed {info['mean_speed_mps']} m/s",
        f"  collisions: {info['trajectories_ending_in_collision']} trajectories end in one "
        f"({info['collision_frames']} collision frames)",
    ]
    for name, entry in sorted(info["lighting"].items()):
        lines.append(f"  lighting {name}: {entry['trajectories']} trajectories, {entry['frames']} frames")
    coverage = info.get("coverage")
    if coverage:
        lines.append(f"  coverage of the world's {coverage['path_length_m']:.0f} m of paths (within 1.5 m, heading "
                     "within 45 degrees), forward / backward / both ways:")
        for name, share in sorted(coverage["per_lighting"].items()):
            lines.append(f"    {name}: {100 * share['forward']:.0f} % / {100 * share['backward']:.0f} % / "
                         f"{100 * share['both_ways']:.0f} %")
    if info.get("interrupted"):
        lines.append(f"  interrupted: {', '.join(info['interrupted'])} cut short mid-write, not counted; "
                     "the next `scaleframe collect` with this --out removes it and collects what is missing")
    return "\n".join(lines)


def contact_sheet(ds: OfflineDataset, columns: int = 10, rows: int = 8, tile: int = 128) -> np.ndarray:
    """An RGB image of frames spread evenly over the dataset, each labelled with its trajectory,
    step and lighting; frames whose action collided have a red border."""
    count = min(columns * rows, ds.num_frames)
    idx = np.unique(np.linspace(0, ds.num_frames - 1, count).round().astype(int))
    # make sure collisions are shown if there are any
    hits = np.flatnonzero(ds.collisions)
    if len(hits):
        shown = min(len(hits), columns)
        picked = hits[np.linspace(0, len(hits) - 1, shown).astype(int)]
        idx = np.unique(np.concatenate([idx[: max(0, count - shown)], picked]))
    label_h = 14
    sheet = np.full((rows * (tile + label_h), columns * tile, 3), 255, np.uint8)
    for n, i in enumerate(idx[: columns * rows]):
        r, c = divmod(n, columns)
        img = cv2.resize(ds.rgb[i], (tile, tile), interpolation=cv2.INTER_NEAREST)
        if ds.collisions[i]:
            cv2.rectangle(img, (0, 0), (tile - 1, tile - 1), (255, 0, 0), 4)
        y0, x0 = r * (tile + label_h), c * tile
        sheet[y0:y0 + tile, x0:x0 + tile] = img
        t = ds.trajectories[int(ds.traj_id[i])]
        text = f"{int(ds.traj_id[i])}:{int(ds.step[i])} {t.lighting[:4]}"
        cv2.putText(sheet, text, (x0 + 2, y0 + tile + 11), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1,
                    cv2.LINE_AA)
    return sheet


def write_png(path: str | Path, rgb: np.ndarray) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise DatasetError(f"cannot write {path}; check that the folder is writable and ends in .png")


def export_vint(ds: OfflineDataset, out_dir: str | Path) -> list[Path]:
    """The visualnav-transformer layout: one folder per trajectory with ``0.jpg ... T-1.jpg`` and
    ``traj_data.pkl`` = {"position": float [T, 2], "yaw": float [T]} from wheel odometry."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    folders = []
    scenario = ds.attrs.get("scenario", "scaleframe")
    for t in ds.trajectories:
        folder = out / f"{scenario}_{t.name}"
        folder.mkdir(exist_ok=True)
        for step in range(t.length):
            bgr = cv2.cvtColor(ds.rgb[t.start + step], cv2.COLOR_RGB2BGR)
            cv2.imwrite(str(folder / f"{step}.jpg"), bgr)
        odom = ds.odom[t.start:t.stop].astype(np.float64)
        with open(folder / "traj_data.pkl", "wb") as f:
            pickle.dump({"position": odom[:, :2].copy(), "yaw": odom[:, 2].copy()}, f)
        folders.append(folder)
    return folders
