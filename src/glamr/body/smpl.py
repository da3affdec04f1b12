"""The ``smpl`` body model: smplx's SMPL with the user's own model files (licence from the MPI).

``model_path`` is either a model file or a folder holding them: smplx's names
``SMPL_{NEUTRAL,MALE,FEMALE}.pkl`` (in ``<folder>`` or ``<folder>/smpl``) or the SMPL site's own names,
``basicmodel_neutral_lbs_10_207_0_v1.1.0.pkl``, ``basicModel_{f,m}_lbs_10_207_0_v1.1.0.pkl`` (any version
suffix), as downloaded. The site's files are pickles of chumpy arrays: they are read without chumpy through
:mod:`glamr.utils.safe_pickle` (chumpy arrays and the sparse ``J_regressor`` become numpy arrays, no code in
the file runs) and handed to smplx as plain arrays. ``.npz`` model files are read with ``allow_pickle=False``.
"""
from __future__ import annotations

from pathlib import Path

import torch

from ..utils.errors import MissingFileError, UserError
from .base import BodyModel, BodyOutput
from .joints import NUM_JOINTS

__all__ = ["SMPLBodyModel", "resolve_smpl_file", "read_smpl_file"]

_DOWNLOAD = (
    "a folder with SMPL_NEUTRAL.pkl (and SMPL_MALE/FEMALE.pkl) or the site's "
    "basicmodel_neutral_lbs_10_207_0_v1.1.0.pkl / basicModel_{f,m}_lbs_10_207_0_v1.1.0.pkl, downloaded after "
    "registering at https://smpl.is.tue.mpg.de, or use body=skeleton (no files needed)"
)

#: the SMPL site's file-name stems per gender (``basicmodel_neutral_...``, ``basicModel_f_...``), any case
_SITE_STEM = {"neutral": "basicmodel_neutral_lbs_", "female": "basicmodel_f_lbs_", "male": "basicmodel_m_lbs_"}

#: arrays smplx reads from a model file
_MODEL_KEYS = ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table", "f")


def resolve_smpl_file(model_path: str | Path, gender: str = "neutral", key: str = "body.model_path") -> Path:
    """The model file for ``gender`` under ``model_path``; ``MissingFileError`` names the key to set."""
    p = Path(str(model_path)).expanduser()
    if p.is_file():
        return p
    name = f"SMPL_{gender.upper()}"
    for cand in (p / f"{name}.pkl", p / f"{name}.npz", p / "smpl" / f"{name}.pkl", p / "smpl" / f"{name}.npz"):
        if cand.is_file():
            return cand
    stem = _SITE_STEM.get(gender.lower())
    for folder in (p, p / "smpl", p / "models", p / "smpl" / "models"):
        if stem and folder.is_dir():
            site = sorted(c for c in folder.iterdir() if c.is_file() and c.suffix == ".pkl"
                          and c.name.lower().startswith(stem))
            if site:
                return site[-1]  # the newest version suffix when several are present
    raise MissingFileError(p / f"{name}.pkl", key, _DOWNLOAD)


def read_smpl_file(path: str | Path) -> dict:
    """The model arrays of an SMPL ``.pkl`` (chumpy or numpy) or ``.npz`` file, as plain numpy arrays."""
    import numpy as np

    from ..utils.safe_pickle import load_pickle

    path = Path(path)
    if path.suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
        except ValueError as e:
            raise UserError(f"{path}: not a plain-array SMPL .npz ({e}); use the .pkl from the SMPL site") from None
    else:
        d = load_pickle(path)
    if not isinstance(d, dict):
        raise UserError(f"{path}: not an SMPL model file (a {type(d).__name__}, expected a dict of arrays)")
    missing = [k for k in _MODEL_KEYS if k not in d]
    if missing:
        raise UserError(f"{path}: not an SMPL model file (missing {', '.join(missing)}); set body.model_path "
                        "to the SMPL site's basicmodel_*.pkl or SMPL_<GENDER>.pkl")
    out = {k: np.asarray(v) for k, v in d.items() if isinstance(v, np.ndarray) or k in _MODEL_KEYS}
    for k in _MODEL_KEYS:
        if out[k].dtype == object:
            raise UserError(f"{path}: {k} is not a numeric array; re-download the SMPL file")
    return out


class SMPLBodyModel(BodyModel):
    """SMPL (6,890 vertices) through smplx, batched over any leading dims."""

    has_vertices = True

    def __init__(self, model_path: str | Path, gender: str = "neutral", num_betas: int = 10) -> None:
        super().__init__()
        try:
            import smplx  # deferred: importing it is slow-ish and only this backend needs it
        except ModuleNotFoundError:
            raise UserError("body=smpl needs the smplx package: pip install 'glamr[smpl]' "
                            "(or use body=skeleton, which needs nothing)") from None

        from smplx.utils import Struct

        path = resolve_smpl_file(model_path, gender)
        data = Struct(**read_smpl_file(path))  # numpy arrays only: smplx never unpickles the file itself
        self.layer = smplx.SMPLLayer(model_path=str(path), data_struct=data, gender=gender, num_betas=num_betas)
        self.num_betas = self.layer.num_betas
        self.gender = gender

    @property
    def faces(self) -> torch.Tensor:
        return self.layer.faces_tensor

    def rest_joints(self, betas: torch.Tensor | None = None) -> torch.Tensor:
        eye = torch.zeros(23, 3, dtype=self.layer.shapedirs.dtype, device=self.layer.shapedirs.device)
        return self.forward(eye, betas=betas).joints

    def forward(
        self,
        body_pose: torch.Tensor,
        global_orient: torch.Tensor | None = None,
        betas: torch.Tensor | None = None,
        transl: torch.Tensor | None = None,
    ) -> BodyOutput:
        local, _, betas, transl, batch = self._prepare(body_pose, global_orient, betas, transl)
        dtype = self.layer.shapedirs.dtype
        n = int(torch.tensor(batch).prod().item()) if batch else 1
        flat = local.expand(*batch, NUM_JOINTS, 3, 3).reshape(n, NUM_JOINTS, 3, 3).to(dtype)
        b = None if betas is None else betas.expand(*batch, self.num_betas).reshape(n, -1).to(dtype)
        t = None if transl is None else transl.expand(*batch, 3).reshape(n, 3).to(dtype)
        out = self.layer(betas=b, global_orient=flat[:, :1], body_pose=flat[:, 1:], transl=t)
        joints = out.joints[:, :NUM_JOINTS].reshape(*batch, NUM_JOINTS, 3).to(local.dtype)
        verts = out.vertices.reshape(*batch, -1, 3).to(local.dtype)
        return BodyOutput(joints=joints, vertices=verts, global_rots=None)
