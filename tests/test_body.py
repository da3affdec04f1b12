"""Body models: skeleton FK properties, pose representations, and the smplx path on a synthetic SMPL file."""
import pickle

import numpy as np
import pytest
import scipy.sparse
import torch

from glamr import geometry as G
from glamr.body import (
    NUM_JOINTS,
    SMPL_FLIP_PERM,
    SMPL_PARENTS,
    SkeletonBodyModel,
    SMPLBodyModel,
    build_body_model,
    forward_kinematics,
    joint_subset,
)
from glamr.utils.errors import MissingFileError


def bone_lengths(j):
    return torch.stack([(j[..., i, :] - j[..., p, :]).norm(dim=-1) for i, p in enumerate(SMPL_PARENTS) if p >= 0], -1)


def test_skeleton_rest_pose_is_smpl_like():
    m = SkeletonBodyModel()
    rest = m.rest_joints()
    assert rest.shape == (24, 3)
    assert torch.allclose(rest[0], torch.tensor([0.0, -0.2234, 0.028]), atol=2e-3)  # SMPL's pelvis placement
    # left side is +x, head above pelvis, feet below, arms out in a T
    assert rest[16, 0] > 0 > rest[17, 0]
    assert rest[15, 1] > rest[0, 1] > rest[7, 1] > rest[10, 1]
    span = rest[22, 0] - rest[23, 0]
    assert 1.4 < span < 1.7  # arm span ~ height


def test_skeleton_fk_preserves_bones_and_places_pelvis():
    m = SkeletonBodyModel()
    g = torch.Generator().manual_seed(0)
    pose = torch.randn(2, 5, 23, 3, generator=g) * 0.5
    root = torch.randn(2, 5, 3, generator=g)
    transl = torch.randn(2, 5, 3, generator=g)
    j = m(pose, global_orient=root, transl=transl).joints
    assert j.shape == (2, 5, 24, 3)
    rest = m.rest_joints()
    assert torch.allclose(j[..., 0, :], rest[0] + transl, atol=1e-6)
    assert torch.allclose(bone_lengths(j), bone_lengths(rest).expand(2, 5, 23), atol=1e-5)


def test_pose_representations_agree():
    m = SkeletonBodyModel()
    aa = torch.randn(4, 23, 3, dtype=torch.float64) * 0.4
    root = torch.randn(4, 3, dtype=torch.float64)
    ref = m(aa, root).joints
    assert torch.allclose(m(aa.reshape(4, 69), root).joints, ref, atol=1e-10)
    assert torch.allclose(m(G.aa_to_rot6d(aa), G.aa_to_rot6d(root)).joints, ref, atol=1e-10)
    assert torch.allclose(m(G.aa_to_matrix(aa), G.aa_to_matrix(root)).joints, ref, atol=1e-10)
    assert torch.allclose(m(G.aa_to_rot6d(aa).reshape(4, 138), root).joints, ref, atol=1e-10)
    with pytest.raises(ValueError):
        m(torch.zeros(4, 22, 3))


def test_shape_vector_controls_height_and_proportions():
    m = SkeletonBodyModel()
    b = torch.zeros(3, 4)
    b[1, 0] = 2.0  # taller
    b[2, 2] = 2.0  # longer arms
    rest = m.rest_joints(b)
    height = rest[:, 15, 1] - rest[:, 10, 1]
    assert height[1] > height[0] * 1.1
    arm = (rest[:, 20] - rest[:, 16]).norm(dim=-1)
    assert arm[2] > arm[0] * 1.05
    assert torch.allclose(height[2], height[0])
    # betas longer than the backend's are truncated (AMASS gives 16)
    assert torch.allclose(m.rest_joints(torch.zeros(16)), m.rest_joints())


def test_skeleton_gradients_finite():
    m = SkeletonBodyModel()
    pose = (torch.randn(3, 23, 6) * 0.3).requires_grad_(True)
    betas = torch.zeros(3, 4, requires_grad=True)
    m(pose, betas=betas).joints.square().sum().backward()
    assert torch.isfinite(pose.grad).all() and torch.isfinite(betas.grad).all()


def test_flip_perm_and_subsets():
    assert sorted(SMPL_FLIP_PERM) == list(range(NUM_JOINTS))
    assert SMPL_FLIP_PERM[1] == 2 and SMPL_FLIP_PERM[0] == 0
    assert len(joint_subset("eval14")) == 14
    with pytest.raises(ValueError, match="eval14"):
        joint_subset("nope")


def write_synthetic_smpl(path, seed=0, wrap=None):
    """A file in SMPL's real .pkl layout (keys, shapes, sparse regressor), random but rigid-skinned content.

    ``wrap`` (array -> object) stores the dense arrays as other objects (the site's files: chumpy arrays).
    """
    rng = np.random.default_rng(seed)
    V = 6890
    rest = SkeletonBodyModel().rest_joints().numpy().astype(np.float64)
    owner = rng.integers(0, 24, size=V)
    v_template = rest[owner] + rng.normal(scale=0.02, size=(V, 3))
    # regressor: each joint = mean of 10 vertices whose mean we force to the joint position
    rows, cols, vals = [], [], []
    for j in range(24):
        idx = np.flatnonzero(owner == j)[:10]
        v_template[idx] += rest[j] - v_template[idx].mean(0)
        rows += [j] * len(idx)
        cols += list(idx)
        vals += [1.0 / len(idx)] * len(idx)
    J_regressor = scipy.sparse.csc_matrix((vals, (rows, cols)), shape=(24, V))
    weights = np.zeros((V, 24))
    weights[np.arange(V), owner] = 1.0
    kintree = np.array([[4294967295] + list(SMPL_PARENTS[1:]), list(range(24))], dtype=np.int64)
    data = {
        "v_template": v_template,
        "shapedirs": rng.normal(scale=1e-3, size=(V, 3, 10)),
        "posedirs": np.zeros((V, 3, 207)),
        "J_regressor": J_regressor,
        "weights": weights,
        "kintree_table": kintree,
        "f": rng.integers(0, V, size=(13776, 3)).astype(np.uint32),
    }
    if wrap is not None:
        data.update({k: wrap(data[k]) for k in ("v_template", "shapedirs", "posedirs", "weights")})
        data["bs_style"], data["bs_type"] = "lbs", "lrotmin"  # plain strings, as in the site's files
    with open(path, "wb") as f:
        pickle.dump(data, f, protocol=2)


def test_smpl_backend_loads_real_layout_and_matches_fk(tmp_path):
    write_synthetic_smpl(tmp_path / "SMPL_NEUTRAL.pkl")
    m = build_body_model({"name": "smpl", "model_path": str(tmp_path), "gender": "neutral", "num_betas": 10})
    assert isinstance(m, SMPLBodyModel) and m.has_vertices
    g = torch.Generator().manual_seed(3)
    pose = torch.randn(2, 3, 23, 3, generator=g) * 0.4
    root = torch.randn(2, 3, 3, generator=g)
    transl = torch.randn(2, 3, 3, generator=g)
    out = m(pose, root, betas=torch.zeros(10), transl=transl)
    assert out.joints.shape == (2, 3, 24, 3) and out.vertices.shape == (2, 3, 6890, 3)
    # rigid skinning + zero pose blend shapes: the joints are exactly FK of the regressed rest joints
    rest = m.rest_joints(torch.zeros(10))
    local = torch.cat([G.aa_to_matrix(root)[..., None, :, :], G.aa_to_matrix(pose)], dim=-3)
    fk, _ = forward_kinematics(local, rest)
    assert torch.allclose(out.joints, fk + transl[..., None, :], atol=1e-4)
    # same semantics as the skeleton backend (rest joints were built from it)
    sk = SkeletonBodyModel()(pose, root, transl=transl).joints
    assert torch.allclose(out.joints, sk, atol=2e-3)


def test_smpl_backend_missing_file_names_key(tmp_path):
    with pytest.raises(MissingFileError, match="body.model_path"):
        SMPLBodyModel(tmp_path / "nowhere")


def _chumpy_standin():
    """A class pickled as ``chumpy.ch.Ch`` with chumpy's state layout (``__dict__`` with the array in ``x``)."""
    import types

    mod = types.ModuleType("chumpy.ch")

    class Ch:
        def __init__(self, x):
            self.x = np.asarray(x)
            self._dirty_vars = set()
            self.label = None

        def __getstate__(self):
            return dict(self.__dict__)

    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    mod.Ch = Ch
    return mod


def test_smpl_site_file_with_chumpy_arrays_loads_without_chumpy(tmp_path):
    import sys
    import types

    mod = _chumpy_standin()
    pkg = types.ModuleType("chumpy")
    pkg.ch = mod
    modules = sys.modules  # registered only while the file is written: the reader never sees chumpy
    modules["chumpy"], modules["chumpy.ch"] = pkg, mod
    (tmp_path / "site").mkdir()
    try:
        write_synthetic_smpl(tmp_path / "site" / "basicmodel_neutral_lbs_10_207_0_v1.1.0.pkl", wrap=mod.Ch)
    finally:
        del modules["chumpy"], modules["chumpy.ch"]
    site = tmp_path / "site" / "basicmodel_neutral_lbs_10_207_0_v1.1.0.pkl"
    # the file really needs chumpy for a plain unpickler: the bare error the issue reports
    with open(site, "rb") as f, pytest.raises(ModuleNotFoundError, match="chumpy"):
        pickle.load(f, encoding="latin1")
    (tmp_path / "plain").mkdir()
    write_synthetic_smpl(tmp_path / "plain" / "SMPL_NEUTRAL.pkl")
    # the site's file name is found in the folder, read without chumpy, and gives the same body as numpy arrays
    m = build_body_model({"name": "smpl", "model_path": str(tmp_path / "site"), "gender": "neutral", "num_betas": 10})
    ref = build_body_model({"name": "smpl", "model_path": str(tmp_path / "plain"), "gender": "neutral",
                            "num_betas": 10})
    assert "chumpy" not in sys.modules and "chumpy.ch" not in sys.modules
    for buf in ("v_template", "shapedirs", "J_regressor", "lbs_weights", "posedirs"):
        a, b = getattr(m.layer, buf), getattr(ref.layer, buf)
        assert a.dtype == torch.float32 and torch.equal(a, b), buf
    pose = torch.randn(4, 23, 3, generator=torch.Generator().manual_seed(0)) * 0.3
    betas = torch.randn(10, generator=torch.Generator().manual_seed(1))
    assert torch.equal(m(pose, betas=betas).vertices, ref(pose, betas=betas).vertices)
    assert m.rest_joints(betas).abs().sum() > 0


def test_smpl_site_names_per_gender_and_refused_payload(tmp_path):
    from glamr.body.smpl import resolve_smpl_file
    from glamr.utils.errors import UserError

    models = tmp_path / "smpl" / "models"
    models.mkdir(parents=True)
    for n in ("basicModel_f_lbs_10_207_0_v1.0.0.pkl", "basicmodel_m_lbs_10_207_0_v1.1.0.pkl"):
        (models / n).write_bytes(b"")
    assert resolve_smpl_file(tmp_path, "female").name == "basicModel_f_lbs_10_207_0_v1.0.0.pkl"
    assert resolve_smpl_file(tmp_path, "male").name == "basicmodel_m_lbs_10_207_0_v1.1.0.pkl"
    with pytest.raises(MissingFileError, match="basicmodel_neutral_lbs_10_207_0_v1.1.0.pkl"):
        resolve_smpl_file(tmp_path, "neutral")
    # a model file whose pickle calls a function is refused before anything runs
    marker = tmp_path / "ran"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    with open(tmp_path / "SMPL_NEUTRAL.pkl", "wb") as f:
        pickle.dump({"v_template": Payload()}, f, protocol=2)
    with pytest.raises(UserError, match=r"SMPL_NEUTRAL.pkl: refused to load: the pickle asks for (io|builtins)\.open"):
        SMPLBodyModel(tmp_path / "SMPL_NEUTRAL.pkl")
    assert not marker.exists()
