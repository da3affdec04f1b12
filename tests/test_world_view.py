"""World-view video frames (glamr.video.world_view): drawn in place, the same picture as a full redraw."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from glamr.body import SMPL_PARENTS
from glamr.eval.results import ResultRecord
from glamr.scenes.synthetic import look_at
from glamr.video import world_view as wv

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")


def _tiny(F: int = 30, fps: float = 10.0):
    rng = np.random.default_rng(3)
    t = np.arange(F) / fps
    offsets = rng.normal(0, 0.2, (24, 3))
    J = np.zeros((2, F, 24, 3))
    J[0] = np.stack([1.2 * t, 0.3 * np.sin(t), 0 * t], -1)[:, None] + offsets
    J[1] = np.stack([2 - 0.5 * t, 1.5 + 0 * t, 0 * t], -1)[:, None] + offsets
    J[1, :8] = np.nan  # enters late
    J[1, 20:23] = np.nan  # and is hidden for a while
    cam = J[0, :, 0] + np.array([-4.0, -2.0, 1.5])
    T = look_at(cam, J[0, :, 0])
    f = 0.5 * 320 / math.tan(math.radians(30))
    scene = SimpleNamespace(name="tiny", fps=fps, num_frames=F, image_size=np.array([320, 180]),
                            K=np.array([[f, 0, 160], [0, f, 90], [0, 0, 1.0]]))
    res = ResultRecord(T_w2c=T.astype(np.float32), joints=J.astype(np.float32),
                       root_orient=np.zeros((2, F, 3), np.float32), trans=J[:, :, 0].astype(np.float32))
    return scene, res


def _full_redraw(fig, ax, ctx, f):
    """The frame drawn from scratch: everything cleared and plotted again (one artist per mark and bone)."""
    C, fwd, hfov, span, fps = (ctx[k] for k in ("C", "fwd", "hfov", "span", "fps"))
    joints = ctx["joints"]
    pel = joints[:, :, 0, :]
    ax.clear()
    wv._world_view_axes(ax, ctx)
    ax.plot(C[: f + 1, 0], C[: f + 1, 1], "-", color="k", lw=1.5)
    for g in range(0, f + 1, max(1, int(round(fps)))):
        tri = wv._frustum_xy(C[g], fwd[g], hfov, 0.08 * span)
        if tri is not None:
            ax.plot(tri[:, 0], tri[:, 1], "-", color="0.45", lw=0.8)
    for i in range(pel.shape[0]):
        col = np.array(wv.PALETTE[i % len(wv.PALETTE)]) / 255
        xy = pel[i, : f + 1, :2]
        ok = np.isfinite(xy).all(-1)
        if ok.any():
            ax.plot(xy[ok, 0], xy[ok, 1], "-", color=col, lw=2)
            ax.plot(*xy[np.nonzero(ok)[0][0]], "o", color=col, ms=6)
    tri = wv._frustum_xy(C[f], fwd[f], hfov, 0.15 * span)
    ax.fill(tri[:, 0], tri[:, 1], color="k", alpha=0.25)
    for i in range(joints.shape[0]):
        jf = joints[i, f]
        if np.isfinite(jf).all():
            col = np.array(wv.PALETTE[i % len(wv.PALETTE)]) / 255
            for j, p in enumerate(SMPL_PARENTS):
                if p >= 0:
                    ax.plot([jf[p, 0], jf[j, 0]], [jf[p, 1], jf[j, 1]], "-", color=col, lw=1.5)
    ax.set_title(f"t = {f / fps:5.2f} s")
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def test_frames_drawn_in_place_match_a_full_redraw():
    import matplotlib.pyplot as plt

    scene, res = _tiny()
    fig, ax, ctx = wv._world_view_figure(scene, res, size_px=240)
    fast = [img.copy() for img in wv._world_view_frames(fig, ax, ctx)]
    plt.close(fig)
    assert len(fast) == scene.num_frames
    fig, ax, ctx = wv._world_view_figure(scene, res, size_px=240)
    for f in (0, 9, 21, 29):  # before/after person 1 enters, while hidden, the last frame
        ref = _full_redraw(fig, ax, ctx, f)
        assert fast[f].shape == ref.shape == (240, 240, 3)
        diff = np.abs(fast[f].astype(int) - ref.astype(int))
        # the same picture: only antialiasing where the field of view's shade meets grid lines differs
        assert diff.mean() < 0.15, f  # two neighbouring frames differ by ~0.45
        assert (diff.max(-1) > 40).mean() < 0.002, f  # ... and on ~0.4% of the pixels
    plt.close(fig)
    # the frames change over time (the skeleton moves, the paths grow)
    assert np.abs(fast[0].astype(int) - fast[29].astype(int)).max(-1).astype(bool).mean() > 0.01


def test_world_view_writes_png_and_mp4(tmp_path):
    from glamr.video.frames import probe_video, read_frames

    scene, res = _tiny()
    s = wv.render_world_view(scene, res, tmp_path / "w.png", tmp_path / "w.mp4", progress=False, size_px=240)
    assert (tmp_path / "w.png").stat().st_size > 0
    info = probe_video(tmp_path / "w.mp4")
    assert info.num_frames == scene.num_frames and (info.width, info.height) == (240, 240)
    assert s["people"][0]["path_m"] == pytest.approx(np.linalg.norm(np.diff(res.joints[0, :, 0, :2], axis=0),
                                                                     axis=-1).sum(), rel=1e-5)
    import matplotlib.pyplot as plt

    video, _ = read_frames(tmp_path / "w.mp4")
    fig, ax, ctx = wv._world_view_figure(scene, res, size_px=240)
    frames = [img.copy() for img in wv._world_view_frames(fig, ax, ctx)]
    plt.close(fig)
    for f in (0, 15, 29):  # the video holds these frames, up to the codec's loss
        assert np.abs(video[f].astype(int) - frames[f].astype(int)).mean() < 3.0
    assert np.abs(video[0].astype(int) - frames[29].astype(int)).mean() > np.abs(
        video[29].astype(int) - frames[29].astype(int)).mean()
