"""Joint tables of the SMPL kinematic tree (24 joints) and the evaluation subsets."""
from __future__ import annotations

SMPL_JOINT_NAMES: tuple[str, ...] = (
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hand",
    "right_hand",
)

#: Parent of every joint (-1 for the root); parents always precede their children.
SMPL_PARENTS: tuple[int, ...] = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)

NUM_JOINTS = 24
NUM_BODY_JOINTS = 23  # all but the root: the body pose theta

JOINT_INDEX = {name: i for i, name in enumerate(SMPL_JOINT_NAMES)}

#: Left/right mirror permutation of the 24 joints.
SMPL_FLIP_PERM: tuple[int, ...] = tuple(
    JOINT_INDEX[n.replace("left_", "@").replace("right_", "left_").replace("@", "right_")] for n in SMPL_JOINT_NAMES
)

#: The 14 joints commonly used for evaluation (LSP-style: limbs, neck, head), SMPL indices.
EVAL_JOINTS_14: tuple[int, ...] = tuple(
    JOINT_INDEX[n]
    for n in (
        "right_ankle", "right_knee", "right_hip", "left_hip", "left_knee", "left_ankle",
        "right_wrist", "right_elbow", "right_shoulder", "left_shoulder", "left_elbow", "left_wrist",
        "neck", "head",
    )
)

#: Named evaluation subsets; metrics take one by name (config ``eval.joints``).
JOINT_SUBSETS: dict[str, tuple[int, ...]] = {
    "all": tuple(range(NUM_JOINTS)),
    "eval14": EVAL_JOINTS_14,
    "body22": tuple(range(22)),  # without the two hand tips
}

FOOT_JOINTS: tuple[int, ...] = (JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"],
                                JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"])


def joint_subset(name: str) -> tuple[int, ...]:
    """Indices of a named joint subset; ``ValueError`` names the valid ones."""
    try:
        return JOINT_SUBSETS[name]
    except KeyError:
        raise ValueError(f"unknown joint subset {name!r}; choose one of {sorted(JOINT_SUBSETS)}") from None
