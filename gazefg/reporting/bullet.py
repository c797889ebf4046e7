"""What a pybullet study adds to the usual outputs: the detector's statistics and an image strip.

``detector_table`` summarises the per-step columns the bullet world records
(``BulletWorld.step_info``) per scenario, policy and estimator: how often the rig's cone model and
the detector agreed. The image strip shows the three camera views of one run at chosen steps, with
what was decoded.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..sim.bullet import BulletFrame
from .figures import save_figure
from .results import Results
from .tables import write_table

__all__ = ["detector_table", "detector_cells", "write_detector_table", "image_strip",
           "DETECTOR_HEADERS"]

#: column of ``detector_table`` → header of the printed table
DETECTOR_HEADERS = {
    "scenario": "scenario", "policy": "policy", "estimator": "estimator", "runs": "runs",
    "steps": "steps driven",
    "cone_pairs_per_step": "cone pairs/step", "det_markers_per_step": "decoded/step",
    "cone_recall_pct": "cone pairs decoded [%]", "cone_missed_per_step": "missed/step",
    "cone_extra_per_step": "outside cone/step", "decode_failures_per_step": "undecoded/step",
    "moving_images_pct": "images while panning [%]", "det_errors": "detector errors",
    "t_render_ms": "render [ms]", "t_perception_ms": "perception [ms]",
}


def detector_table(results: Results) -> list[dict[str, Any]]:
    """One row per (scenario, policy, estimator) of a bullet study, over all runs and the steps
    driven.

    Per step and summed over cameras: camera-landmark pairs inside the rig's cones, pairs the
    detector decoded, pairs predicted but not decoded, pairs decoded outside the cones, codes
    located but not decoded; the share of cone pairs decoded; the share of images taken while a
    camera still panned; detector exceptions; median render and perception times (three images).
    Steps after the last landmark are left out: the robot parks at its plate, closer than any code
    can be decoded, while the cones still contain it.
    """
    rows = []
    for group in results.groups():
        runs = results.runs_of(group)
        if not runs or "cone_pairs" not in runs[0]:
            continue
        col = {k: np.concatenate([r[k][~r["done"].astype(bool)] for r in runs]) for k in (
            "cone_pairs", "det_markers", "cone_missed", "cone_extra", "det_decode_failures",
            "pan_moving", "det_errors", "t_render_ms", "t_perception_ms")}
        steps = len(col["cone_pairs"])
        cameras = len(results.meta["config"]["rig"]["offsets_m"])
        cone = col["cone_pairs"].sum()
        rows.append({
            "scenario": group[0], "policy": group[1], "estimator": group[2], "runs": len(runs),
            "steps": steps,
            "cone_pairs_per_step": cone / steps,
            "det_markers_per_step": col["det_markers"].sum() / steps,
            "cone_recall_pct":
                100.0 * (1.0 - col["cone_missed"].sum() / cone) if cone else float("nan"),
            "cone_missed_per_step": col["cone_missed"].sum() / steps,
            "cone_extra_per_step": col["cone_extra"].sum() / steps,
            "decode_failures_per_step": col["det_decode_failures"].sum() / steps,
            "moving_images_pct": 100.0 * col["pan_moving"].sum() / (steps * cameras),
            "det_errors": int(col["det_errors"].sum()),
            "t_render_ms": float(np.median(col["t_render_ms"])),
            "t_perception_ms": float(np.median(col["t_perception_ms"])),
        })
    return rows


def _cell(value: Any) -> str:
    """A detector table cell: floats to two decimals."""
    return f"{value:.2f}" if isinstance(value, float) else str(value)


def detector_cells(rows: list[dict[str, Any]]) -> list[list[str]]:
    """The detector table's cells, as printed and as written to ``detector.md``."""
    return [[_cell(r[k]) for k in DETECTOR_HEADERS] for r in rows]


def write_detector_table(results: Results, rows: list[dict[str, Any]]) -> list[Path]:
    """``tables/detector.csv`` (numbers) and ``tables/detector.md`` (the printed table)."""
    return write_table(results.out / "tables", "detector", rows, list(DETECTOR_HEADERS.values()),
                       detector_cells(rows))


def image_strip(frames: list[tuple[int, str, BulletFrame]], camera_names: tuple[str, ...],
                marker_ids: tuple[int, ...], title: str, path: Path) -> Path:
    """The three camera views at each of ``frames`` — (step, mode, frame) — one row per step.

    Decoded markers are outlined (green) and labelled with their landmark (1-based) and marker id;
    each view's title gives the camera, its measured pan and whether it was still panning, and which
    landmarks the rig's cone model expected in it.
    """
    rows, cols = len(frames), len(camera_names)
    height, width = frames[0][2].images[0].shape[:2]
    fig = Figure(figsize=(3.2 * cols, 3.2 * rows * height / width + 0.6))
    axes = fig.subplots(rows, cols, squeeze=False)
    for r, (t, mode, frame) in enumerate(frames):
        for c, ax in enumerate(axes[r]):
            ax.imshow(frame.images[c])
            for det in frame.result.reports[c].detections:
                if det.marker_id not in marker_ids:
                    continue
                quad = np.vstack([det.corners, det.corners[:1]])
                ax.plot(quad[:, 0], quad[:, 1], "-", color="lime", lw=1.2)
                u, v = det.corners[:, 0].min(), det.corners[:, 1].min()
                label = f"L{marker_ids.index(det.marker_id) + 1} (id {det.marker_id})"
                ax.text(u, v - 4, label, color="lime", fontsize=7, va="bottom",
                        bbox=dict(facecolor="black", alpha=0.5, lw=0, pad=1))
            expected = [f"L{j + 1}" for j in np.flatnonzero(frame.cone[:, c])]
            moving = ", panning" if frame.moving[c] else ""
            pan_deg = int(round(float(np.degrees(frame.pan_rad[c]))))
            ax.set_title(f"t = {t} s, mode {mode}: {camera_names[c]} at {pan_deg:+d}°{moving}\n"
                         f"cone expects {', '.join(expected) or 'nothing'}", fontsize=7)
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    return save_figure(fig, path)[0]
