"""The ``smpl`` body model: smplx's SMPL with the user's own model files (licence from the MPI).

``model_path`` is either a ``SMPL_{NEUTRAL,MALE,FEMALE}.pkl`` file or a folder holding them (smplx's own
layouts, ``<folder>/SMPL_NEUTRAL.pkl`` or ``<folder>/smpl/SMPL_NEUTRAL.pkl``, both work).
"""
from __future__ import annotations

from pathlib import Path

import torch

from ..utils.errors import MissingFileError, UserError
from .base import BodyModel, BodyOutput
from .joints import NUM_JOINTS

__all__ = ["SMPLBodyModel", "resolve_smpl_file"]

_DOWNLOAD = (
    "a folder with SMPL_NEUTRAL.pkl (and SMPL_MALE/FEMALE.pkl), downloaded after registering at "
    "https://smpl.is.tue.mpg.de, or use body=skeleton (no files needed)"
)


def resolve_smpl_file(model_path: str | Path, gender: str = "neutral", key: str = "body.model_path") -> Path:
    """The model file for ``gender`` under ``model_path``; ``MissingFileError`` names the key to set."""
    p = Path(str(model_path)).expanduser()
    if p.is_file():
        return p
    name = f"SMPL_{gender.upper()}"
    for cand in (p / f"{name}.pkl", p / f"{name}.npz", p / "smpl" / f"{name}.pkl", p / "smpl" / f"{name}.npz"):
        if cand.is_file():
            return cand
    raise MissingFileError(p / f"{name}.pkl", key, _DOWNLOAD)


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

        path = resolve_smpl_file(model_path, gender)
        self.layer = smplx.SMPLLayer(model_path=str(path), gender=gender, num_betas=num_betas)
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
