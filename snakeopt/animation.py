"""The maneuver as an animation: the continuous backbone and the fitted arm slithering through.

Two files from one rendering pass: ``maneuver.mp4`` holds **every** frame of the plan at
:data:`MP4_FPS` frames per second (H.264 through the ffmpeg binary that the imageio-ffmpeg wheel
carries, so no system ffmpeg is needed), and ``maneuver.gif`` holds at most :data:`GIF_FRAMES` of
them, evenly spaced over the maneuver (first and last included) at :data:`GIF_FPS` frames per second,
to keep a README-sized file. The obstacle field is drawn once; every frame restores that background,
draws the backbone, the arm and a caption (Agg blitting) and grabs the pixels.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["animate", "render_frames", "render_spatial_frames", "gif_picks", "GIF_FRAMES", "GIF_FPS", "MP4_FPS"]

#: At most this many frames go into ``maneuver.gif`` (evenly spaced; the MP4 has all of them).
GIF_FRAMES = 80
#: Frames per second of the GIF (its frames are thinned, so it plays the maneuver faster).
GIF_FPS = 20
#: Frames per second of ``maneuver.mp4``: one plan step per video frame.
MP4_FPS = 30


def gif_picks(count, max_frames=GIF_FRAMES) -> np.ndarray:
    """Indices of the frames the GIF shows: ``min(max_frames, count)`` evenly spaced, first and last
    included. Returns an int array, increasing."""
    return np.unique(np.linspace(0, count - 1, min(max_frames, count)).round().astype(int))


def _grab(canvas):
    """The canvas's RGB pixels, cropped to even height and width (shape (h, w, 3), uint8)."""
    im = np.asarray(canvas.buffer_rgba())[:, :, :3]
    h, w = im.shape[0] // 2 * 2, im.shape[1] // 2 * 2
    return im[:h, :w].copy()


def render_frames(problem, solution, fit="nonlinear", dpi=80):
    """Yield ``(k, image)`` for every frame ``k`` of ``solution``: ``image`` an RGB uint8 array of
    shape (h, w, 3) with even ``h`` and ``w`` (the codec's 4:2:0 chroma needs them)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plotting import plot_field

    frames = solution.frames
    if not frames:
        raise ValueError("the solution has no frames to animate")
    fig, ax = plt.subplots(figsize=(5.5, 5.5), dpi=dpi)
    try:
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
        caption = ax.text(0.98, 0.98, "", transform=ax.transAxes, ha="right", va="top", fontsize=9,
                          animated=True, bbox={"fc": "white", "ec": "0.7", "alpha": 0.8})
        ax.legend(handles=[curve, arm] if has_fit else [curve], loc="lower left", fontsize=8)
        fig.tight_layout()
        canvas = fig.canvas
        canvas.draw()
        background = canvas.copy_from_bbox(fig.bbox)
        for k, f in enumerate(frames):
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
            yield k, _grab(canvas)
    finally:
        plt.close(fig)


def render_spatial_frames(problem, solution, fit="nonlinear", dpi=80):
    """As :func:`render_frames` for a spatial plan (a :class:`snakeopt.solution3.SpatialSolution` of
    a :class:`snakeopt.problem3.SpatialProblem`): the tube and obstacles drawn once in the fixed view
    :data:`snakeopt.plotting3.VIEW` on cube limits holding every frame, the backbone and its tip
    drawn per frame, and the discrete arm of ``fit`` (its joints and links) where the frames have
    that fit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plotting3 import VIEW, equal_limits, plot_spatial_field, scene_points

    frames = solution.frames
    if not frames:
        raise ValueError("the solution has no frames to animate")
    xs = [solution.samples(k)[2] for k in range(len(frames))]
    fig = plt.figure(figsize=(5.5, 5.5), dpi=dpi)
    try:
        ax = fig.add_subplot(projection="3d")
        ax.view_init(*VIEW)
        plot_spatial_field(problem, ax=ax)
        equal_limits(ax, [*xs, scene_points(problem)])
        ax.set_title(f"{problem.name}: tunneling maneuver", parse_math=False)  # names are plain text
        (curve,) = ax.plot([], [], [], color="tab:red", lw=2.5, label="backbone", animated=True)
        (tip,) = ax.plot([], [], [], "o", color="tab:red", ms=4, animated=True)
        has_fit = bool(frames[0].fits) and fit in frames[0].fits
        (arm,) = ax.plot([], [], [], "-o", color="tab:blue", lw=1.0, ms=2.5, label=f"{fit} fit", animated=True)
        if has_fit:
            ax.legend(handles=[curve, arm], loc="lower left", fontsize=8)
        caption = ax.text2D(0.98, 0.98, "", transform=ax.transAxes, ha="right", va="top", fontsize=9,
                            animated=True, bbox={"fc": "white", "ec": "0.7", "alpha": 0.8})
        fig.tight_layout()
        canvas = fig.canvas
        canvas.draw()
        background = canvas.copy_from_bbox(fig.bbox)
        for k, (f, x) in enumerate(zip(frames, xs)):
            canvas.restore_region(background)
            curve.set_data_3d(x[:, 0], x[:, 1], x[:, 2])
            tip.set_data_3d(x[-1:, 0], x[-1:, 1], x[-1:, 2])
            if has_fit:
                j = np.asarray(f.fits[fit].joints)
                arm.set_data_3d(j[:, 0], j[:, 1], j[:, 2])
            for a in (curve, tip, arm) if has_fit else (curve, tip):
                ax.draw_artist(a)
            caption.set_text(f"depth {f.depth:.3f}   frame {k + 1}/{len(frames)}")
            ax.draw_artist(caption)
            yield k, _grab(canvas)
    finally:
        plt.close(fig)


def animate(problem, solution, path, fit="nonlinear", fps=GIF_FPS, max_frames=GIF_FRAMES, mp4=True, dpi=80,
            colors=128):
    """Write ``path`` (a GIF of at most ``max_frames`` frames, see :func:`gif_picks`) and, with
    ``mp4``, every frame as ``maneuver.mp4`` beside it (same stem, :data:`MP4_FPS`).

    Both files are written under temporary names and renamed when complete. Returns the paths written.
    A spatial plan (:class:`snakeopt.solution3.SpatialSolution`) is drawn by
    :func:`render_spatial_frames`.
    """
    from PIL import Image

    from .solution3 import SpatialSolution

    picks = set(gif_picks(len(solution.frames), max_frames).tolist())
    mp = os.path.splitext(path)[0] + ".mp4"
    tmp_mp = mp + ".part.mp4"
    writer = None
    gif = []
    try:
        images = (render_spatial_frames(problem, solution, fit=fit, dpi=dpi) if isinstance(solution, SpatialSolution)
                  else render_frames(problem, solution, fit=fit, dpi=dpi))
        for k, im in images:
            if k in picks:
                gif.append(Image.fromarray(im).convert("P", palette=Image.Palette.ADAPTIVE, colors=colors))
            if mp4:
                if writer is None:
                    import imageio_ffmpeg

                    writer = imageio_ffmpeg.write_frames(
                        tmp_mp, (im.shape[1], im.shape[0]), fps=MP4_FPS, codec="libx264", pix_fmt_out="yuv420p",
                        macro_block_size=2, ffmpeg_log_level="error", output_params=["-movflags", "+faststart"])
                    writer.send(None)  # start the ffmpeg process
                writer.send(im)
        if writer is not None:
            writer.close()
            writer = None
        tmp = path + ".part.gif"
        gif[0].save(tmp, save_all=True, append_images=gif[1:], duration=int(1000 / fps), loop=0, optimize=False)
        os.replace(tmp, path)
        written = [path]
        if mp4:
            os.replace(tmp_mp, mp)
            written.append(mp)
        return written
    finally:
        if writer is not None:
            writer.close()
        for t in (tmp_mp, path + ".part.gif"):
            if os.path.exists(t):
                os.unlink(t)
