"""Scene preview: a top-down map beside a few rendered views with the evidence parts overlaid.

The map shows every body's footprint coloured by kind (buildings, walls and fences, trees, ...),
the targets labelled with their category, and the camera poses as numbered arrows. Each view is
a real render from one pose, with each evidence part's pixels tinted in its own colour and a
legend saying the part's name, question category and whether it is legible from there.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ..files import atomic_path
from ..geometry import Camera, Pose
from .scene import Scene

KIND_COLOURS = {
    "building": "#8c6d5a", "house": "#a07c62", "shack": "#9a8266", "wall": "#6e6e6e",
    "fence": "#4d4d4d", "tree": "#3f8f3a", "bush": "#5aa552", "pole": "#2f2f2f", "vehicle": "#4f6fa8",
    "target": "#d62728", "water": "#5fa8d3", "pier": "#8b5a2b", "tent": "#e39c2f", "rock": "#8a8a80",
    "container": "#b0523a", "crane": "#e3c02f", "road": "#b9b9b4", "sand": "#e8d9a8", "snow": "#f4f6f8",
    "distractor": "#7b8fc2", "neighbour": "#c29a6b", "vehicle_distractor": "#7b8fc2",
}
# flat things lie under the rest on the map
UNDER_KINDS = {"road", "water", "sand", "snow", "path", "pavement", "grass", "lake", "sea"}
PART_COLOURS = ["#ff1f5b", "#00cd6c", "#009ade", "#af58ba", "#ffc61e", "#f28522", "#a0b1ba", "#a6761d"]


def default_poses(scene: Scene, n: int = 4, world=None) -> list[Pose]:
    """Poses looking at the first target from ``n`` directions at about 3x its radius.

    With a ``world``, a pose inside or touching geometry is moved out and up until it is free."""
    if scene.targets:
        t = scene.targets[0]
        c = np.asarray(t.centre, dtype=np.float64)
        r0 = max(3.0 * t.radius, 2.5)
    else:
        c = np.array([0.0, 0.0, 1.0])
        r0 = 0.5 * scene.extent
    poses = []
    for k in range(n):
        a = 2.0 * math.pi * k / n - math.pi / 2.0
        r = r0
        for _ in range(6):
            eye = c + np.array([r * math.cos(a), r * math.sin(a), 0.45 * r])
            if world is None or world.clearance(eye) >= world.uav_radius:
                break
            r *= 1.25
        poses.append(Pose.looking_at(eye, c))
    return poses


def _footprints(scene: Scene):
    """(kind, (N, 2) polygon) per part of every body but the ground."""
    from scipy.spatial import ConvexHull, QhullError
    out = []
    for b in scene.bodies:
        if b.kind == "ground":
            continue
        for p in b.parts:
            xy = np.asarray(b.world_mesh(p).vertices)[:, :2]
            try:
                hull = ConvexHull(xy)
                out.append((b.kind, xy[hull.vertices]))
            except (QhullError, ValueError):
                lo, hi = xy.min(0), xy.max(0)
                out.append((b.kind, np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]])))
    return out


def _overlay(rgb: np.ndarray, masks: list[tuple[np.ndarray, str]], alpha: float = 0.55) -> np.ndarray:
    from matplotlib.colors import to_rgb
    img = rgb.astype(np.float64) / 255.0
    for m, colour in masks:
        if m.any():
            img[m] = (1.0 - alpha) * img[m] + alpha * np.asarray(to_rgb(colour))
    return img


def preview(scene: Scene, poses=None, camera: Camera | None = None, out_png: str | os.PathLike = "preview.png",
            world=None, dpi: int = 110) -> Path:
    """Write the preview PNG (atomically) and return its path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Polygon

    from .simulator import World

    camera = camera or Camera()
    own = world is None
    w = World(scene) if own else world
    try:
        poses = list(poses) if poses else default_poses(scene, world=w)
        views = []
        for pose in poses:
            frame = w.render(pose, camera)
            masks, legend = [], []
            k = 0
            for t in scene.targets:
                ev = w.evidence(pose, camera, t.id, frame=frame)
                for e in t.evidence:
                    colour = PART_COLOURS[k % len(PART_COLOURS)]
                    k += 1
                    pe = ev.parts[e.name]
                    if pe.pixels == 0:
                        continue
                    masks.append((w.part_mask(frame, e.body_id, e.link), colour))
                    verdict = "legible" if pe.legible else "not legible"
                    who = e.name if len(scene.targets) == 1 else f"{t.id.rsplit('/', 1)[-1]}/{e.name}"
                    legend.append(Patch(color=colour, label=f"{who} ({e.category}): {verdict}, {pe.pixels}px"))
            views.append((pose, _overlay(frame.rgb, masks), legend))
    finally:
        if own:
            w.close()

    n = len(views)
    cols = 2 if n > 1 else 1
    rows = max(1, math.ceil(n / cols))
    fig = plt.figure(figsize=(6.5 + 4.2 * cols, max(6.5, 4.6 * rows)))
    gs = fig.add_gridspec(rows, 1 + cols, width_ratios=[1.55] + [1.0] * cols)
    ax = fig.add_subplot(gs[:, 0])
    kinds_seen = {}
    feet = _footprints(scene)
    for kind, poly in feet:
        colour = KIND_COLOURS.get(kind, "#9e9e9e")
        kinds_seen[kind] = colour
        ax.add_patch(Polygon(poly, closed=True, facecolor=colour, edgecolor="black", linewidth=0.3, alpha=0.85,
                             zorder=1 if kind in UNDER_KINDS else 2))
    for t in scene.targets:
        ax.plot(t.centre[0], t.centre[1], marker="*", color="#d62728", markersize=14, markeredgecolor="black")
        ax.annotate(f"{t.id}: {t.category}", (t.centre[0], t.centre[1]), xytext=(6, 6), textcoords="offset points",
                    fontsize=8, fontweight="bold", bbox=dict(boxstyle="round,pad=0.2", fc="white", alpha=0.8))
    # zoom on what is there (bodies, targets, poses), square, within the ground
    pts = [poly for _, poly in feet] + [np.array([[t.centre[0], t.centre[1]] for t in scene.targets]).reshape(-1, 2),
                                        np.array([[p.x, p.y] for p, _, _ in views]).reshape(-1, 2)]
    pts = np.concatenate([p for p in pts if len(p)]) if any(len(p) for p in pts) else np.zeros((1, 2))
    mid = 0.5 * (pts.min(0) + pts.max(0))
    half = min(scene.extent, max(5.0, 0.58 * float(np.max(pts.max(0) - pts.min(0)))))
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    L = 0.06 * half
    for i, (pose, _, _) in enumerate(views):
        ax.arrow(pose.x, pose.y, L * math.cos(pose.yaw), L * math.sin(pose.yaw), width=0.12 * L,
                 head_width=0.45 * L, color="#1f1fff", length_includes_head=True, zorder=5)
        ax.annotate(str(i + 1), (pose.x, pose.y), xytext=(-10, -10), textcoords="offset points", color="#1f1fff",
                    fontsize=9, fontweight="bold")
    ax.set_aspect("equal")
    ax.set_facecolor("#dfe8d2")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{scene.id} ({scene.environment}): {len(scene.bodies)} bodies, {len(scene.targets)} targets")
    handles = [Patch(color=c, label=k) for k, c in sorted(kinds_seen.items())]
    handles += [Line2D([], [], marker="*", color="#d62728", linestyle="", markersize=10, label="target"),
                Line2D([], [], marker=">", color="#1f1fff", linestyle="", label="camera pose")]
    ax.legend(handles=handles, loc="upper left", fontsize=7, framealpha=0.85)
    for i, (pose, img, legend) in enumerate(views):
        a = fig.add_subplot(gs[i // cols, 1 + i % cols])
        a.imshow(img, interpolation="nearest")
        a.set_title(f"{i + 1}: ({pose.x:.1f}, {pose.y:.1f}, {pose.z:.1f}) yaw {math.degrees(pose.yaw):.0f}° "
                    f"pitch {math.degrees(pose.pitch):.0f}°", fontsize=8)
        a.axis("off")
        if legend:
            a.legend(handles=legend, loc="lower left", fontsize=6, framealpha=0.8, bbox_to_anchor=(0.0, -0.02))
    fig.tight_layout()
    out = Path(out_png)
    try:
        with atomic_path(out, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)
    return out
