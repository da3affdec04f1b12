"""body=anny: the anny mesh skinned on the skeleton's SMPL-tree joints (template from anny's base mesh)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("anny")

from glamr.body import SkeletonBodyModel, build_body_model  # noqa: E402
from glamr.body.anny import (BONE_TO_JOINT, JOINT_FROM_BONE, AnnyBodyModel, build_template,  # noqa: E402
                             load_template, template_file)
from glamr.body.joints import NUM_JOINTS, SMPL_JOINT_NAMES  # noqa: E402


@pytest.fixture(scope="session")
def anny_cache(tmp_path_factory):
    """A cache folder with the base-mesh template, built once per test session (seconds)."""
    d = tmp_path_factory.mktemp("anny-cache")
    build_template(d, "base")
    return d


def _poses(n=6, seed=0, scale=0.35):
    g = torch.Generator().manual_seed(seed)
    bp = torch.randn(n, 23, 3, generator=g) * scale
    go = torch.randn(n, 3, generator=g) * 0.5
    betas = torch.randn(n, 4, generator=g)
    tr = torch.randn(n, 3, generator=g)
    return bp, go, betas, tr


def test_anny_config_builds_the_mesh_body_on_the_skeleton_joints(anny_cache):
    from conftest import compose

    cfg = compose("optimize", ["body=anny", "body.source=base", f"body.cache_dir={anny_cache}", "body.height=1.85"])
    body = build_body_model(cfg.body)
    assert isinstance(body, AnnyBodyModel) and body.has_vertices and body.source == "base"
    bp, go, betas, tr = _poses()
    out = body(bp, go, betas, tr)
    ref = SkeletonBodyModel(height=1.85)(bp, go, betas, tr)
    assert out._vertices is None  # joint-only callers never pay for skinning
    assert out.vertices.shape == (6, body.num_vertices, 3) and body.num_vertices > 10000
    assert torch.allclose(out.joints, ref.joints, atol=1e-5)  # the same joints as body=skeleton
    def stature(v):
        return float(v[:, 1].max() - v[:, 1].min())

    h = stature(body.rest_vertices(None))
    # body.height scales the mesh (the sole-to-crown span is ~96% of the skeleton's nominal height)
    assert h / stature(AnnyBodyModel(load_template(anny_cache, "base")).rest_vertices(None)) == pytest.approx(
        1.85 / 1.70, rel=0.005)
    assert 0.93 < h / 1.85 < 1.0
    assert stature(body.rest_vertices(torch.tensor([2.0, 0, 0, 0]))) / h == pytest.approx(np.exp(0.12), rel=0.01)


def test_retargeting_tables_cover_the_tree(anny_cache):
    tpl = load_template(anny_cache, "base")
    assert set(JOINT_FROM_BONE) == set(SMPL_JOINT_NAMES)
    assert set(JOINT_FROM_BONE.values()) <= set(BONE_TO_JOINT)
    assert tpl.weights.shape[1] == NUM_JOINTS
    assert np.allclose(tpl.weights.sum(1), 1.0, atol=1e-5)
    # every joint moves some of the surface (hand tips and toes included; the collars share theirs: max 0.48)
    assert (tpl.weights.max(0) > 0.4).all(), tpl.weights.max(0)
    # the template's T-pose: arms along x, legs down
    body = AnnyBodyModel(tpl)
    rest = body.rest_joints(None).numpy()
    wrist = body.rest_vertices(None).numpy()[tpl.weights[:, SMPL_JOINT_NAMES.index("left_hand")] > 0.5]
    assert wrist[:, 0].min() > rest[SMPL_JOINT_NAMES.index("left_wrist"), 0] - 0.02  # fingers beyond the wrist
    assert (tpl.foot_vertices >= 0).sum(1).min() > 20


def test_mesh_joint_centres_follow_the_joints(anny_cache):
    body = AnnyBodyModel(load_template(anny_cache, "base"))
    zero = torch.zeros(1, 23, 3)
    out = body(zero)
    d0 = (body.joint_centres(out.vertices) - out.joints).norm(dim=-1)
    assert float(d0.max()) < 1e-4  # exact at rest by construction
    bp, go, betas, tr = _poses(n=8, seed=1, scale=0.3)
    out = body(bp, go, betas, tr)
    d = (body.joint_centres(out.vertices) - out.joints).norm(dim=-1)
    assert 0.001 < float(d.mean()) < 0.03 and float(d.max()) < 0.12  # measured: docs/RESULTS.md (issue 20)


def test_template_is_built_once_and_missing_extra_is_one_line(anny_cache, tmp_path, monkeypatch):
    import sys

    from glamr.utils.errors import UserError

    p = template_file(anny_cache, "base")
    mtime = p.stat().st_mtime_ns
    assert build_template(anny_cache, "base") == p and p.stat().st_mtime_ns == mtime
    monkeypatch.setitem(sys.modules, "anny", None)  # as if the [mesh] extra were not installed
    with pytest.raises(UserError, match=r"\[mesh\]"):
        build_template(tmp_path, "base")
    assert not any(tmp_path.rglob("*.npz"))
    # an existing template needs no anny at all
    assert AnnyBodyModel(load_template(anny_cache, "base")).num_vertices > 0


def test_gpve_for_a_result_from_its_pose_parameters(anny_cache, tmp_path):
    from conftest import compose
    from test_scenes_synthetic import walk_fn

    from glamr.eval.report import evaluate_sequence, metric_set
    from glamr.eval.results import result_from_scene
    from glamr.scenes.datasets import load_dataset

    cfg = compose("evaluate", ["dataset.num_sequences=1", "dataset.seconds=[3.0,3.0]", "dataset.people=[1,1]",
                               "body=anny", "body.source=base", f"body.cache_dir={anny_cache}"], output_dir=tmp_path)
    body = build_body_model(cfg.body)
    sc = load_dataset(cfg.dataset, cfg.body, motion_fn=walk_fn)[0]
    perfect = result_from_scene(sc)
    assert perfect.vertices is None and perfect.body_pose is not None
    m = metric_set(["global"])
    evaluate_sequence(sc, perfect, m, body)
    assert int(m["G-PVE"].count) > 0 and float(m["G-PVE"].compute()) < 1e-3
    bent = result_from_scene(sc)
    bent.body_pose[..., 15, :] += np.array([0.0, 0.0, 0.5])  # the left shoulder (joint 16) 0.5 rad off
    m2 = metric_set(["global"])
    evaluate_sequence(sc, bent, m2, body)
    assert float(m2["G-PVE"].compute()) > 5.0  # mm: the arm's vertices moved
    m3 = metric_set(["global"])
    evaluate_sequence(sc, bent, m3, SkeletonBodyModel())  # no mesh: no G-PVE
    assert int(m3["G-PVE"].count) == 0
