"""Geometry: rotations (roma), rigid transforms, camera, heading and egocentric trajectories, temporal
masked-signal helpers and point-set alignment.

Every function is batched over leading dimensions and documents its shapes; conventions are fixed in
each submodule's docstring (column vectors, quaternions xyzw, world z up, OpenCV camera).
"""
from .alignment import align, apply_similarity, procrustes_align, rigid_align, similarity_transform
from .camera import DEFAULT_FOV_DEG, focal_from_fov, intrinsics_from_image_size, project, project_np
from .ground import align_ground, foot_height_stats
from .rotation import (
    aa_to_matrix,
    aa_to_quat,
    aa_to_rot6d,
    check_shape,
    matrix_to_aa,
    matrix_to_quat,
    matrix_to_rot6d,
    quat_to_aa,
    quat_to_matrix,
    rot6d_to_aa,
    rot6d_to_matrix,
    rot_z,
    rotation_between,
)
from .trajectory import (
    PSI_DIM,
    ego_to_global,
    global_to_ego,
    heading_angle,
    heading_rotation,
    heading_vector,
    world_to_heading_transform,
    wrap_angle,
)
from .temporal import (
    fill_nearest,
    interpolate_linear,
    nearest_visible,
    nearest_visible_index,
    quat_slerp,
    slerp_fill,
    slerp_rotvec,
    smooth_rotations,
    smooth_visible,
)
from .transform import apply, compose, invert, make_transform, omega, split_transform

__all__ = [name for name in dir() if not name.startswith("_")]
