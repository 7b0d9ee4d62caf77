"""maneuver.mp4 (every frame, MP4_FPS) and maneuver.gif (at most GIF_FRAMES, evenly spaced)."""

import numpy as np
import pytest
from PIL import Image

import snakeopt.animation as animation
from snakeopt.animation import GIF_FRAMES, MP4_FPS, animate, gif_picks, render_frames
from snakeopt.fitting import fit_solution
from snakeopt.planner import Planner
from snakeopt.problem import load_problem


@pytest.fixture(scope="module")
def fitted():
    pb = load_problem("paper_fig5").with_options(steps=GIF_FRAMES + 10)  # more frames than the GIF keeps
    sol = Planner(pb).plan()
    assert sol.success
    sol, _ = fit_solution(pb, sol, links=pb.links)
    return pb, sol


def _decode(path):
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    w, h = meta["size"]
    return meta, [np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in reader]


def test_the_mp4_has_every_frame_and_the_gif_the_picks(fitted, tmp_path):
    pb, sol = fitted
    n = len(sol.frames)
    written = animate(pb, sol, str(tmp_path / "maneuver.gif"))
    assert [p.rsplit("/", 1)[1] for p in written] == ["maneuver.gif", "maneuver.mp4"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maneuver.gif", "maneuver.mp4"]  # no .part left
    meta, video = _decode(tmp_path / "maneuver.mp4")
    assert meta["codec"] == "h264" and meta["fps"] == MP4_FPS and len(video) == n
    rendered = dict(render_frames(pb, sol))
    assert sorted(rendered) == list(range(n))
    # the decoded video against the rendering, frame by frame: lossy, but each frame nearest its own
    for k in (0, n // 3, n - 1):
        err = [np.abs(video[k].astype(int) - rendered[j].astype(int)).mean() for j in (k - 1, k, k + 1) if 0 <= j < n]
        own = np.abs(video[k].astype(int) - rendered[k].astype(int)).mean()
        assert own <= 3.0 and own == min(err)
    picks = gif_picks(n)
    assert picks.size == GIF_FRAMES < n and picks[0] == 0 and picks[-1] == n - 1
    with Image.open(tmp_path / "maneuver.gif") as im:
        assert im.n_frames == GIF_FRAMES
        for i in (0, GIF_FRAMES // 2, GIF_FRAMES - 1):
            im.seek(i)
            got = np.asarray(im.convert("RGB"), dtype=int)
            assert np.abs(got - rendered[picks[i]].astype(int)).mean() <= 3.0  # palette of 128 colours


def test_few_frames_are_all_in_the_gif():
    assert np.array_equal(gif_picks(7), np.arange(7))
    assert np.array_equal(gif_picks(GIF_FRAMES), np.arange(GIF_FRAMES))
    assert gif_picks(GIF_FRAMES + 1).size == GIF_FRAMES


def test_a_failure_while_rendering_leaves_no_file(fitted, tmp_path, monkeypatch):
    pb, sol = fitted
    real = animation.render_frames

    def failing(*args, **kwargs):
        for k, im in real(*args, **kwargs):
            if k == 30:
                raise KeyboardInterrupt
            yield k, im

    monkeypatch.setattr(animation, "render_frames", failing)
    with pytest.raises(KeyboardInterrupt):
        animate(pb, sol, str(tmp_path / "maneuver.gif"))
    assert list(tmp_path.iterdir()) == []
