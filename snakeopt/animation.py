"""The maneuver as an animation: the continuous backbone and the fitted arm slithering through.

The obstacle field is drawn once; every frame restores that background, draws the backbone, the arm
and a caption (Agg blitting) and grabs the pixels, so an 80-frame GIF takes about a second.
"""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np

__all__ = ["animate"]


def animate(problem, solution, path, fit="nonlinear", fps=20, max_frames=80, mp4=True, dpi=80, colors=128):
    """Write ``path`` (a GIF) and, when ffmpeg is on the machine, the same as MP4 beside it.

    Returns the list of files written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    from .plotting import plot_field

    frames = solution.frames
    if not frames:
        raise ValueError("the solution has no frames to animate")
    picks = np.unique(np.linspace(0, len(frames) - 1, min(max_frames, len(frames))).round().astype(int))
    fig, ax = plt.subplots(figsize=(5.5, 5.5), dpi=dpi)
    plot_field(problem, ax=ax)
    allx = np.concatenate([f.x1 for f in frames])
    ally = np.concatenate([f.x2 for f in frames])
    pad = 0.05 * problem.length
    ax.set_xlim(min(ax.get_xlim()[0], allx.min() - pad), max(ax.get_xlim()[1], allx.max() + pad))
    ax.set_ylim(min(ax.get_ylim()[0], ally.min() - pad), max(ax.get_ylim()[1], ally.max() + pad))
    ax.set_title(f"{problem.name}: tunneling maneuver", parse_math=False)  # names are plain text
    (curve,) = ax.plot([], [], color="tab:blue", lw=2.5, label="backbone", animated=True)
    has_fit = bool(frames[0].fits) and fit in frames[0].fits
    (arm,) = ax.plot([], [], "-o", color="tab:red", lw=1.2, ms=3, label=f"{fit} fit", animated=True)
    caption = ax.text(0.98, 0.98, "", transform=ax.transAxes, ha="right", va="top", fontsize=9, animated=True,
                      bbox={"fc": "white", "ec": "0.7", "alpha": 0.8})
    ax.legend(handles=[curve, arm] if has_fit else [curve], loc="lower left", fontsize=8)
    fig.tight_layout()
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for k in picks:
        f = frames[k]
        canvas.restore_region(background)
        curve.set_data(f.x1, f.x2)
        ax.draw_artist(curve)
        if has_fit:
            j = f.fits[fit].joints
            arm.set_data(j[:, 0], j[:, 1])
            ax.draw_artist(arm)
        phase = "" if f.phase == "insert" else f"{f.phase}   "
        caption.set_text(f"{phase}depth {f.depth:.3f}   frame {k + 1}/{len(frames)}")
        ax.draw_artist(caption)
        images.append(np.asarray(canvas.buffer_rgba())[:, :, :3].copy())
    plt.close(fig)
    written = []
    tmp = path + ".part.gif"
    pil = [Image.fromarray(im).convert("P", palette=Image.Palette.ADAPTIVE, colors=colors) for im in images]
    pil[0].save(tmp, save_all=True, append_images=pil[1:], duration=int(1000 / fps), loop=0, optimize=False)
    os.replace(tmp, path)
    written.append(path)
    if mp4 and shutil.which("ffmpeg"):
        mp = os.path.splitext(path)[0] + ".mp4"
        tmp = mp + ".part.mp4"
        h, w, _ = images[0].shape
        cmd = ["ffmpeg", "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}",
               "-r", str(fps), "-i", "-", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p",
               "-f", "mp4", tmp]
        proc = subprocess.run(cmd, input=b"".join(im.tobytes() for im in images), capture_output=True)
        if proc.returncode == 0:
            os.replace(tmp, mp)
            written.append(mp)
        elif os.path.exists(tmp):
            os.unlink(tmp)
    return written
