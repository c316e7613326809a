"""``fgeqa review episodes``: the final manual replay.

An episode is shown as a strip of key frames read from its stage-4 MCAP recording (first, last,
evenly spaced between, and the frame of the perturbation when it has one) above a top-down plot
of its trajectory: the path from start to endpoint, the camera heading along it, the
perturbation marked, and the target. The plot is drawn with matplotlib (Agg) and saved as
``RUN/reviews/plots/<episode>.png``. ``a`` accepts, ``d`` marks it defective with a reason picked
by number; a defective episode leaves the manifest on the next ``fgeqa run`` (its recording stays).
"""
from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np

from pipeline.decisions import EPISODE_REASONS
from pipeline.flights import SCENE_PREFIX as REAL_PREFIX
from pipeline.files import write_atomic

from .screen import Canvas, ItemReviewScreen

KEY_FRAMES = 6


def key_frames(n: int, perturbed_at: int, k: int = KEY_FRAMES) -> list[int]:
    idx = sorted({int(round(i * (n - 1) / max(1, k - 1))) for i in range(k)})
    if 0 <= perturbed_at < n and perturbed_at not in idx:
        nearest = min(range(1, len(idx) - 1), key=lambda j: abs(idx[j] - perturbed_at), default=None)
        if nearest is not None:
            idx[nearest] = perturbed_at
        idx = sorted(set(idx))
    return idx


def target_position(candidate: dict | None) -> tuple[float, float] | None:
    """The target centre: the endpoint camera looks straight at it from ``evidence.distance``."""
    if not candidate:
        return None
    x, y, z, yaw, pitch = candidate["pose"]
    d = candidate["evidence"].get("distance", 0.0)
    return x + d * math.cos(pitch) * math.cos(yaw), y + d * math.cos(pitch) * math.sin(yaw)


def plot_trajectory(states: np.ndarray, perturbed_at: int, target_xy, title: str, path: Path) -> np.ndarray:
    """Top-down plot (x right, y up) as RGB, also saved as a PNG."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = Figure(figsize=(4.8, 4.0), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(111)
    x, y = states[:, 0], states[:, 1]
    yaw = np.arctan2(states[:, 3], states[:, 4])
    ax.plot(x, y, "-", color="#3b6fd4", lw=3, label="path")
    if 0 <= perturbed_at < len(x):
        ax.plot(x[perturbed_at:], y[perturbed_at:], "-", color="#f08c00", lw=3, label="after perturbation")
        ax.plot([x[perturbed_at]], [y[perturbed_at]], "X", color="#e03131", ms=12, label=f"perturbation (f{perturbed_at})")
    step = max(1, len(x) // 12)
    ax.quiver(x[::step], y[::step], np.cos(yaw[::step]), np.sin(yaw[::step]), color="#555", width=0.004,
              scale=18, label="heading")
    ax.plot([x[0]], [y[0]], "o", color="#2f9e44", ms=9, label="start")
    ax.plot([x[-1]], [y[-1]], "s", color="#1c3f94", ms=9, label="endpoint")
    if target_xy is not None:
        ax.plot([target_xy[0]], [target_xy[1]], "*", color="#c2255c", ms=15, label="target")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=6, loc="best")
    fig.tight_layout()
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    import cv2
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    write_atomic(path, buf.tobytes())
    return rgb


class EpisodeScreen(ItemReviewScreen):
    kind = "episodes"
    noun = "episode"

    def __init__(self, data, log, reviewer, mode):
        super().__init__(data, log, reviewer, mode, data.episode_items())
        self.choosing = False
        self.typing = None      # the new terminal frame being typed (a real flight's episode)
        self._readers = {}

    @functools.lru_cache(maxsize=8)
    def loaded(self, i: int):
        """(key frame indices, their RGB frames, the plot RGB) of item ``i``."""
        from pipeline.shards import ShardReader, decode_jpeg
        it = self.items[i]
        key = str(it["mcap"])
        if key not in self._readers:
            self._readers[key] = ShardReader(it["mcap"])
        ep = self._readers[key].episode(it["id"])
        meta = it["episode"]
        pa = int(meta.get("perturbed_at", -1)) if meta.get("perturbed") else -1
        idx = key_frames(len(ep.frames), pa)
        frames = [decode_jpeg(ep.frames[k]) if isinstance(ep.frames[k], (bytes, bytearray)) else ep.frames[k] for k in idx]
        plot = plot_trajectory(ep.states, pa, target_position(it["endpoint"]),
                               f"{it['id']} · {meta.get('path_length_m', 0):.1f} m",
                               self.data.folder.review_plot(it["id"]))
        return idx, frames, plot

    def draw_body(self, cv: Canvas, top: int, height: int):
        it = self.items[self.pos]
        meta = it["episode"]
        idx, frames, plot = self.loaded(self.pos)
        pa = int(meta.get("perturbed_at", -1)) if meta.get("perturbed") else -1
        strip_rows = max(3, (height - 2) * 2 // 5)
        n = len(frames)
        tw = max(6, (cv.width - (n - 1)) // n)
        used = 0
        for k, (f, rgb) in enumerate(zip(idx, frames)):
            x = k * (tw + 1)
            c, r = cv.image(top, x, rgb, tw, strip_rows)
            used = max(used, r)
            cv.text(top + r, x, f"f{f}" + (" ⚡perturbed" if f == pa else ""), "warn" if f == pa else "dim", tw)
        y0 = top + used + 2
        plot_rows = max(3, top + height - y0)
        pc, pr = cv.image(y0, 0, plot, cv.width // 2, plot_rows)
        x = pc + 2
        w = cv.width - x - 1
        y = y0
        lines = [
            (f"{it['id']}", "bold"),
            (f"target {meta.get('target')} ({meta.get('target_category')}) · {meta.get('environment')}", ""),
            (f"start {meta.get('start', '').split('/', 2)[-1]} · yaw offset {meta.get('yaw_offset_deg', 0):+.0f}°", ""),
            (f"endpoint {meta.get('endpoint', '').split('/')[-1]} · {meta.get('frames')} frames · "
             f"{meta.get('path_length_m', 0):.1f} m · {meta.get('variant', '')}", ""),
            (f"perturbed at frame {pa}" if pa >= 0 else "not perturbed", "warn" if pa >= 0 else "dim"),
            ("", ""),
        ]
        for q in it["qa"][:3]:
            lines.append((f"Q: {q['question']}", ""))
            lines.append((f"   A: {q['answer']}", "ok"))
        d = self.in_force(it["id"])
        lines.append(("", ""))
        lines.append(("in force: " + ("auto (published)" if d is None else
                      f"{d['decision']}" + (f" ({d['reason']})" if d.get("reason") else "")
                      + f" by {', '.join(d['reviewers'])}"), ""))
        mine = self.log.current(self.reviewer, it["id"])
        lines.append(("your decision: " + ("none yet" if mine is None else mine["decision"]
                      + (f" ({mine['reason']})" if mine.get("reason") else "")), "warn" if mine is None else "bold"))
        if self.choosing:
            lines.append(("defective because: " + "  ".join(f"{i + 1} {r}" for i, r in enumerate(EPISODE_REASONS))
                          + "   (Esc cancels)", "cur"))
        if self.typing is not None:
            lines.append((f"new terminal frame (1..{meta.get('frames', 0) - 4}): {self.typing}▌   (Enter saves, Esc "
                          f"cancels)", "cur"))
        for text, style in lines:
            if y >= y0 + plot_rows:
                break
            y += cv.wrap(y, x, text, w, 2, style) if text else 1

    def footer(self):
        return "a accept · d defective… · t terminal frame… (real) · u undo · n/p next/prev · s skip · ? help · q quit"

    def help_lines(self):
        return [("a", "accept: the episode stays in the dataset"),
                ("d", "defective; then a number picks why: " + ", ".join(
                    f"{i + 1} {r}" for i, r in enumerate(EPISODE_REASONS)) + " (it leaves the manifest on the next run)"),
                ("t", "a real flight's episode: type the frame that should end it (the pilot went on too long); "
                      "the next `fgeqa import flights` ends the episode there"),
                ("plot", "top-down: green start, blue square endpoint, red X and orange path after the perturbation, "
                         "pink star the target, arrows the camera heading")]

    def handle(self, key):
        it = self.items[self.pos]
        if self.choosing:
            if self.pick_reason(key, EPISODE_REASONS, "defective"):
                self.choosing = False
            return True
        if self.typing is not None:
            if key == "enter" and self.typing:
                self.log.decide(self.reviewer, [{"item": it["id"], "decision": "terminal", "frame": int(self.typing)}])
                self.message = f"terminal frame moved to {self.typing}"
                self.typing = None
                self.advance()
            elif key == "esc":
                self.typing = None
            elif key == "backspace":
                self.typing = self.typing[:-1]
            elif len(key) == 1 and key.isdigit() and len(self.typing) < 5:
                self.typing += key
            return True
        if key == "t":
            if it["id"].startswith(REAL_PREFIX):
                self.typing = ""
            else:
                self.message = "only a real flight's terminal frame can move (a simulated one is the endpoint's)"
            return True
        if key == "a":
            self.log.decide(self.reviewer, [{"item": it["id"], "decision": "accept"}])
            self.message = "accepted"
            self.advance()
            return True
        if key == "d":
            self.choosing = True
            return True
        return self.other_key(key)
