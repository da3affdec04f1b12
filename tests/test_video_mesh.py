"""Mesh drawing: headless pyrender renders, the mesh overlay on a two-person clip, the viser scene, the viewer."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("anny")
pytest.importorskip("pyrender")
pytest.importorskip("av")

from glamr.body.anny import AnnyBodyModel, build_template, load_template  # noqa: E402


@pytest.fixture(scope="module")
def mesh_body(tmp_path_factory):
    d = tmp_path_factory.mktemp("anny-cache-video")
    build_template(d, "base")
    return AnnyBodyModel(load_template(d, "base"))


@pytest.fixture(scope="module")
def two_people(tmp_path_factory):
    """A 32-frame, 160x120 synthetic scene with two people and its exact result."""
    from conftest import compose
    from test_scenes_synthetic import walk_fn

    from glamr.eval.results import result_from_scene
    from glamr.scenes.datasets import load_dataset

    tmp = tmp_path_factory.mktemp("two")
    cfg = compose("evaluate", ["dataset.num_sequences=1", "dataset.seconds=[1.07,1.07]", "dataset.people=[2,2]",
                               "dataset.image_size=[160,120]"], output_dir=tmp)
    sc = load_dataset(cfg.dataset, cfg.body, motion_fn=walk_fn)[0]
    return sc, result_from_scene(sc)


def _pixels(scene, result, person, f):
    from glamr.video.export import project_result

    uv, z = project_result(result, np.asarray(scene.K))
    return uv[person, f], z[person, f]


def test_tiny_render_is_deterministic_and_covers_the_body(mesh_body, two_people):
    from glamr.video.export import posed_vertices
    from glamr.video.render import MeshRenderer

    sc, res = two_people
    assert sc.num_frames == 32 and tuple(sc.image_size) == (160, 120)
    faces = mesh_body.faces.numpy()
    V = posed_vertices(mesh_body, res, 0, np.arange(32))
    with MeshRenderer(160, 120, np.asarray(sc.K)) as r:
        masks = [r.render([(V[f], faces, (0.8, 0.3, 0.3))], res.T_w2c[f])[0][..., 3] > 0 for f in range(32)]
        again = r.render([(V[5], faces, (0.8, 0.3, 0.3))], res.T_w2c[5])[0]
        first = r.render([(V[5], faces, (0.8, 0.3, 0.3))], res.T_w2c[5])[0]
    assert np.array_equal(again, first)
    hits = []
    for f in range(32):
        uv, z = _pixels(sc, res, 0, f)
        p = np.round(uv[0]).astype(int)  # the pelvis lies inside the body's silhouette
        if z[0] > 0 and 0 <= p[0] < 160 and 0 <= p[1] < 120:
            hits.append(masks[f][max(0, p[1] - 1): p[1] + 2, max(0, p[0] - 1): p[0] + 2].any())
    assert len(hits) > 10 and np.mean(hits) > 0.9


def test_mesh_overlay_on_a_two_person_clip(mesh_body, two_people, tmp_path):
    from glamr.video.export import PALETTE, render_overlay
    from glamr.video.frames import read_frames

    sc, res = two_people
    gray = [np.full((120, 160, 3), 128, np.uint8) for _ in range(32)]
    mesh = render_overlay(iter(gray), sc, res, tmp_path / "mesh.mp4", progress=False, mesh_body=mesh_body)
    stick = render_overlay(iter(gray), sc, res, tmp_path / "stick.mp4", progress=False, mesh_body=mesh_body,
                           draw="skeleton")
    (fm, _), (fs, _) = read_frames(mesh), read_frames(stick)
    assert len(fm) == 32
    seen = 0
    for f in (4, 16, 28):
        for i in range(2):
            uv, z = _pixels(sc, res, i, f)
            p = np.round(uv[6]).astype(int)  # spine2: inside the torso, away from the keypoint dots
            if not (z[6] > 0 and 2 <= p[0] < 158 and 2 <= p[1] < 118):
                continue
            patch = fm[f][p[1] - 2: p[1] + 3, p[0] - 2: p[0] + 3].reshape(-1, 3).astype(float)
            coloured = patch[patch.max(1) - patch.min(1) > 30]  # not the gray frame, not a white keypoint dot
            assert len(coloured) >= 3, (f, i, patch)
            # the person's own colour: its strongest palette channel is the strongest there
            assert np.mean(coloured.argmax(1) == int(np.argmax(PALETTE[i]))) > 0.7, (f, i, coloured)
            seen += 1
    assert seen >= 3
    # draw=skeleton draws bones instead of the shaded mesh: the frames differ
    changed = np.abs(fm[16].astype(int) - fs[16].astype(int)).max(-1) > 30
    assert changed.mean() > 0.01


def test_viser_scene_frames_the_people_and_draws_meshes(mesh_body, two_people, tmp_path):
    import contextlib
    import io
    import math

    import viser

    from glamr.video.scene3d import framing_camera, viser_scene

    sc, res = two_people
    pos, look = framing_camera(res)
    J = np.asarray(res.joints).reshape(-1, 3)
    J = J[np.isfinite(J).all(-1)]
    axis = (look - pos) / np.linalg.norm(look - pos)
    ang = np.degrees(np.arccos(np.clip(((J - pos) / np.linalg.norm(J - pos, axis=1)[:, None]) @ axis, -1, 1)))
    assert ang.max() < 30.0  # every joint of every frame inside a 60-deg view
    with contextlib.redirect_stdout(io.StringIO()):
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        viser_scene(sc, res, tmp_path / "mesh.viser", mesh_body=mesh_body, server=server)
        assert np.allclose(server.initial_camera.look_at, look) and np.allclose(server.initial_camera.position, pos)
    finally:
        server.stop()
    viser_scene(sc, res, tmp_path / "stick.viser", mesh_body=mesh_body, draw="skeleton")
    big, small = (tmp_path / "mesh.viser").stat().st_size, (tmp_path / "stick.viser").stat().st_size
    assert big > 3 * small  # the per-frame mesh vertices are in the recording
    assert not math.isnan(float(pos.sum()))


def test_view_opens_an_existing_result_without_writing(two_people, tmp_path, monkeypatch):
    from glamr.eval.results import save_result
    from glamr.scenes.record import save_scene
    from glamr.video import scene3d, view

    sc, res = two_people
    save_scene(sc, tmp_path / "scene.npz")
    save_result(tmp_path / "result.npz", res)
    before = {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
    calls = []
    monkeypatch.setattr(scene3d, "viser_scene", lambda *a, **k: calls.append((a, k)))
    assert view.main([str(tmp_path), "--draw", "skeleton", "--follow", "1"]) == 0
    (scene, result, path), kw = calls[0]
    assert path is None and kw["serve"] and kw["follow"] == 1 and kw["draw"] == "skeleton"
    assert np.allclose(np.nan_to_num(result.joints), np.nan_to_num(res.joints))
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()} == before
    assert view.main([str(tmp_path), "--draw", "skeleton", "--follow", "5"]) == 2
    assert view.main([str(tmp_path / "nothing")]) == 2


def test_export_draw_key_picks_the_drawn_body(mesh_body, tmp_path_factory):
    from glamr.body import SkeletonBodyModel, build_body_model
    from glamr.utils.errors import UserError
    from glamr.video.demo import compose_video_config
    from glamr.video.export import mesh_body_for

    cache = tmp_path_factory.mktemp("draw-cache")
    build_template(cache, "base")
    cfg = compose_video_config(["export.draw=skeleton"])
    assert mesh_body_for(SkeletonBodyModel(), str(cfg.export.draw), cfg.paths.cache_dir) is None
    cfg = compose_video_config(["export.draw=both", "body=anny", "body.source=base", f"paths.cache_dir={cache}"])
    body = build_body_model(cfg.body)
    assert mesh_body_for(body, str(cfg.export.draw), cfg.paths.cache_dir) is body  # the body's own mesh
    with pytest.raises(UserError, match="export.draw"):
        mesh_body_for(body, "wire", cfg.paths.cache_dir)


def test_mesh_drawing_without_the_extra_is_one_line(tmp_path, monkeypatch):
    import sys

    from glamr.body import SkeletonBodyModel
    from glamr.utils.errors import UserError
    from glamr.video.export import mesh_body_for

    monkeypatch.setitem(sys.modules, "anny", None)  # as if the [mesh] extra were not installed
    with pytest.raises(UserError, match=r"\[mesh\].*export\.draw=skeleton"):
        mesh_body_for(SkeletonBodyModel(), "mesh", tmp_path)  # an empty cache folder: the template must be built
    assert mesh_body_for(SkeletonBodyModel(), "skeleton", tmp_path) is None
