"""An animation of a run, rendered offscreen from its log (any backend): a side view along the main
tilt direction with the ground, the two wheels' edge, the base and upper-body CoMs, the push arrow and
the supervisor state. GIF through Pillow (shipped with matplotlib); MP4 when ffmpeg is installed.

The tilted positions of the two CoMs come from the exact rotation (3)
(:func:`toolbox.model.equations.tilt_rotation`).
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import animation  # noqa: E402

from toolbox.control.supervisor import STATES  # noqa: E402
from toolbox.exceptions import ToolboxError  # noqa: E402
from toolbox.model.config import AXIS_NAMES  # noqa: E402
from toolbox.model.equations import tilt_rotation  # noqa: E402
from toolbox.model.robot import Robot  # noqa: E402


def _main_axis(log: dict[str, np.ndarray]) -> str:
    codes = log["tilt_axis"][log["tilt_axis"] >= 0]
    return AXIS_NAMES[int(np.bincount(codes).argmax())] if codes.size else "front"


def render_video(
    log: dict[str, np.ndarray], summary: dict[str, Any], robot: Robot, path: str | Path, fps: int = 25
) -> Path:
    """Write the animation of a run to ``path`` (.gif, or .mp4 with ffmpeg); returns the path."""
    out = Path(path)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ToolboxError(f"--video {out}: the file must end in .gif or .mp4")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise ToolboxError(f"--video {out}: MP4 needs ffmpeg, which is not installed here; use a .gif name")
    axis = robot.axis(_main_axis(log))
    P = robot.params
    t = log["t"]
    step = max(1, int(round(1.0 / (fps * (t[1] - t[0]))))) if len(t) > 1 else 1
    frames = list(range(0, len(t), step))
    fig, ax = plt.subplots(figsize=(6, 4.5))
    (base_dot,) = ax.plot([], [], "o", color="0.3", ms=14)
    (body_dot,) = ax.plot([], [], "o", color="C0", ms=18)
    (link,) = ax.plot([], [], "-", color="0.5", lw=3)
    (foot,) = ax.plot([], [], "-", color="k", lw=5)
    arrow = ax.annotate("", xy=(0, 0), xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "C3", "lw": 2})
    label = ax.text(0.02, 0.95, "", transform=ax.transAxes, va="top", fontsize=9)
    ax.axhline(0.0, color="k", lw=1)
    ax.set_aspect("equal")
    ax.set_ylim(-0.05, 1.1)
    ax.set_xlabel(f"along the {axis.name} tilt direction [m]")
    ax.set_ylabel("height [m]")

    def draw(k: int):
        phi = log["yaw"][k] + axis.normal_angle
        u = np.array([math.cos(phi), math.sin(phi)])
        bx, cx = float(u @ log["b"][k, :, 0]), float(u @ log["c"][k, :, 0])
        psi = float(log["psi"][k]) if log["tilt_axis"][k] >= 0 else 0.0
        px = bx + axis.d
        xb, zb = (float(v) for v in tilt_rotation(bx, P.l, px, psi))
        xc, zc = (float(v) for v in tilt_rotation(cx, P.h, px, psi))
        back_x, back_z = (float(v) for v in tilt_rotation(bx - 2 * axis.d, 0.0, px, psi))
        base_dot.set_data([xb], [zb])
        body_dot.set_data([xc], [zc])
        link.set_data([xb, xc], [zb, zc])
        foot.set_data([back_x, px], [back_z, 0.0])
        f = float(u @ log["push_force"][k, :2])
        if abs(f) > 1e-6:
            arrow.set_position((xc - 0.004 * f, zc))
            arrow.xy = (xc, zc)
            arrow.set_visible(True)
        else:
            arrow.set_visible(False)
        ax.set_xlim(bx - 0.6, bx + 0.6)
        label.set_text(f"t = {t[k]:.2f} s   state: {STATES[int(log['state'][k])]}   ψ = {psi:.3f} rad")
        return base_dot, body_dot, link, foot, arrow, label

    anim = animation.FuncAnimation(fig, draw, frames=frames, blit=False)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp{out.suffix}")
    writer = animation.PillowWriter(fps=fps) if suffix == ".gif" else animation.FFMpegWriter(fps=fps)
    anim.save(str(tmp), writer=writer)
    plt.close(fig)
    tmp.replace(out)
    return out


def write_frames(frames: list[np.ndarray], path: str | Path, fps: float) -> Path:
    """Write camera pictures (RGB uint8 arrays of one size) as an animation: .gif (Pillow) or .mp4
    (ffmpeg); written to a temporary name first, so that a failure leaves no partial file."""
    out = Path(path)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ToolboxError(f"--video {out}: the file must end in .gif or .mp4")
    if not frames:
        raise ToolboxError(f"--video {out}: no frames were recorded")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp{out.suffix}")
    if suffix == ".gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        images[0].save(tmp, save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0)
    else:
        if shutil.which("ffmpeg") is None:
            raise ToolboxError(
                f"--video {out}: MP4 needs ffmpeg, which is not installed here; use a .gif name"
            )
        h, w = frames[0].shape[:2]
        fig = plt.figure(figsize=(w / 100, h / 100), dpi=100)
        ax = fig.add_axes((0, 0, 1, 1))
        ax.axis("off")
        image = ax.imshow(frames[0])
        anim = animation.FuncAnimation(
            fig, lambda k: (image.set_data(frames[k]), image)[1:], frames=len(frames)
        )
        anim.save(str(tmp), writer=animation.FFMpegWriter(fps=fps))
        plt.close(fig)
    tmp.replace(out)
    return out
