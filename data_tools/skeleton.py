"""The Human3.6M exponential-map skeleton, the paper's 17 joints, and the joint orders of Fig. 4.

A frame of the data is 99 numbers: the root's displacement since the previous frame
(columns 0-2, mm), then 32 axis-angle triples, joint ``j`` (0-based) in columns
``3+3j .. 5+3j``. Joint 0 (Hips) carries the root's rotation *increment*; every other
triple is the joint's rotation relative to its parent.

The paper keeps 17 "representative" joints without listing them; Fig. 4's walks imply
the numbering 1 hip, 2-4 one leg, 5-7 the other, 8 spine, 9 thorax, 10 neck, 11 head,
12-14 one arm, 15-17 the other (reading notes, item 1). Paper joints are 1-based in
the docs and in :data:`JOINT_ORDERS_1BASED`; everything returned by a function here is
0-based.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from .errors import DataError

N_JOINTS_32 = 32
FRAME_DIM = 99  # 3 translation + 32 x 3 axis-angle

JOINT_NAMES_32 = (
    "Hips", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase", "Site",
    "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "Site",
    "Spine", "Spine1", "Neck", "Head", "Site",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftHandThumb", "Site",
    "L_Wrist_End", "Site",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightHandThumb", "Site",
    "R_Wrist_End", "Site",
)  # fmt: skip

PARENTS_32 = (
    -1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 9, 0, 11, 12, 13, 14,
    12, 16, 17, 18, 19, 20, 19, 22, 12, 24, 25, 26, 27, 28, 27, 30,
)  # fmt: skip

# Bone offsets in mm, in the parent's frame (the SRNN / Martinez skeleton).
OFFSETS_32 = np.array(
    [
        [0.0, 0.0, 0.0],
        [-132.948591, 0.0, 0.0],
        [0.0, -442.894612, 0.0],
        [0.0, -454.206447, 0.0],
        [0.0, 0.0, 162.767078],
        [0.0, 0.0, 74.999437],
        [132.948826, 0.0, 0.0],
        [0.0, -442.894413, 0.0],
        [0.0, -454.206590, 0.0],
        [0.0, 0.0, 162.767426],
        [0.0, 0.0, 74.999948],
        [0.0, 0.1, 0.0],
        [0.0, 233.383263, 0.0],
        [0.0, 257.077681, 0.0],
        [0.0, 121.134938, 0.0],
        [0.0, 115.002227, 0.0],
        [0.0, 257.077681, 0.0],
        [0.0, 151.034226, 0.0],
        [0.0, 278.882773, 0.0],
        [0.0, 251.733451, 0.0],
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 99.999627],
        [0.0, 100.000188, 0.0],
        [0.0, 0.0, 0.0],
        [0.0, 257.077681, 0.0],
        [0.0, 151.031437, 0.0],
        [0.0, 278.892924, 0.0],
        [0.0, 251.728680, 0.0],
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 99.999888],
        [0.0, 137.499922, 0.0],
        [0.0, 0.0, 0.0],
    ]
)
OFFSETS_32.setflags(write=False)

# The values that are exactly zero in every frame of every file of the release:
# end sites, thumbs, wrist ends, and the 2nd/3rd components of the six hinge joints.
ALWAYS_ZERO_DIMS = (
    (10, 11) + tuple(range(16, 21)) + (25, 26) + tuple(range(31, 36)) + (48, 49, 50, 58, 59)
    + tuple(range(63, 75)) + (82, 83) + tuple(range(87, 99))
)  # fmt: skip

# --- joint sets: which 32-skeleton joint each model joint is --------------------------

# Paper joint k (1-based) -> 32-skeleton index, side_convention "h36m" (item 1):
# 2-4 right leg, 5-7 left leg, 12-14 left arm, 15-17 right arm.
_JOINT_SETS_32 = {
    "paper17": (0, 1, 2, 3, 6, 7, 8, 11, 12, 13, 14, 17, 18, 19, 25, 26, 27),
    "paper17_clavicles": (0, 1, 2, 3, 6, 7, 8, 11, 12, 13, 14, 16, 17, 18, 24, 25, 26),
    "varying21": (0, 1, 2, 3, 4, 6, 7, 8, 9, 11, 12, 13, 14, 16, 17, 18, 19, 24, 25, 26, 27),
}
JOINT_SETS = tuple(_JOINT_SETS_32)
SIDE_CONVENTIONS = ("h36m", "mirrored")

# --- the joint orders of Fig. 4, in paper numbering (1-based) -------------------------

JOINT_ORDERS_1BASED = {
    "id": tuple(range(1, 18)),
    # Fig. 4a with the misprint of entries 22-27 corrected (reading notes, item 7).
    "traveling": (9, 8, 1, 2, 3, 4, 3, 2, 1, 5, 6, 7, 6, 5, 1, 8, 9, 10, 11, 10, 9,
                  15, 16, 17, 16, 15, 9, 12, 13, 14, 13, 12, 9),
    "surrounding": (9, 15, 16, 17, 16, 15, 9, 8, 1, 2, 3, 4, 3, 2, 1, 5, 6, 7, 6, 5, 1,
                    8, 9, 12, 13, 14, 13, 12, 9, 10, 11, 10, 9),
    # Fig. 4a exactly as printed: 15 -> 15 and 15 -> 17 are not bones.
    "traveling-as-printed": (9, 8, 1, 2, 3, 4, 3, 2, 1, 5, 6, 7, 6, 5, 1, 8, 9, 10, 11, 10,
                             9, 15, 15, 17, 16, 15, 9, 12, 13, 14, 13, 12, 9),
}  # fmt: skip
JOINT_ORDERS = tuple(JOINT_ORDERS_1BASED)


def joint_indices_32(joint_set: str = "paper17", side_convention: str = "h36m") -> tuple[int, ...]:
    """The 32-skeleton index of each model joint, in model (paper ID) order."""
    if joint_set not in _JOINT_SETS_32:
        raise DataError(f"unknown joint_set {joint_set!r}; choose one of {JOINT_SETS}")
    if side_convention not in SIDE_CONVENTIONS:
        raise DataError(
            f"unknown side_convention {side_convention!r}; choose one of {SIDE_CONVENTIONS}"
        )
    idx = _JOINT_SETS_32[joint_set]
    if side_convention == "mirrored":
        if not joint_set.startswith("paper17"):
            raise DataError(
                f"side_convention 'mirrored' is defined for paper17 sets only, not {joint_set!r}"
            )
        # swap legs (2-4 <-> 5-7) and arms (12-14 <-> 15-17), paper numbering
        idx = idx[0:1] + idx[4:7] + idx[1:4] + idx[7:11] + idx[14:17] + idx[11:14]
    return idx


def reduced_parents(joints_32: tuple[int, ...]) -> tuple[int, ...]:
    """Parent of each kept joint in the reduced tree (index into ``joints_32``; -1 = root).

    A dropped joint between two kept ones (a clavicle, say) is contracted: the parent is
    the nearest kept ancestor.
    """
    position = {j: i for i, j in enumerate(joints_32)}
    parents = []
    for j in joints_32:
        p = PARENTS_32[j]
        while p != -1 and p not in position:
            p = PARENTS_32[p]
        parents.append(position[p] if p != -1 else -1)
    return tuple(parents)


def joint_columns(joints_32: tuple[int, ...]) -> np.ndarray:
    """The 99-d frame columns of the joints, joint by joint: [3K] (int)."""
    return np.array([3 + 3 * j + c for j in joints_32 for c in range(3)], dtype=np.int64)


def non_bone_steps(order: tuple[int, ...], parents: tuple[int, ...]) -> list[int]:
    """The steps of a walk that do not follow a bone: every ``s`` (0-based) for which
    ``order[s] -> order[s + 1]`` is not an edge of the tree ``parents`` (-1 = root).

    Staying on a joint is not a bone. On the traveling order as printed (Fig. 4a) this
    finds the misprint, steps 21 and 22: 15 -> 15 and 15 -> 17 in paper numbering.
    """
    edges = {(c, p) for c, p in enumerate(parents) if p >= 0}
    edges |= {(p, c) for c, p in edges}
    return [s for s, step in enumerate(zip(order[:-1], order[1:])) if step not in edges]


def is_bone_walk(order: tuple[int, ...], parents: tuple[int, ...]) -> bool:
    """True when every consecutive pair of ``order`` (0-based) is a bone of the tree."""
    return not non_bone_steps(order, parents)


def joint_order(name: str = "traveling", n_joints: int = 17) -> tuple[int, ...]:
    """The walk of the spatial GRU, 0-based model joints (Fig. 4).

    ``id`` exists for every joint count; the tours are defined on the paper's 17 joints.
    """
    if name not in JOINT_ORDERS_1BASED:
        raise DataError(f"unknown joint_order {name!r}; choose one of {JOINT_ORDERS}")
    if name == "id":
        return tuple(range(n_joints))
    if n_joints != 17:
        raise DataError(
            f"joint_order {name!r} is defined on the paper's 17 joints, not {n_joints}; "
            "use joint_order 'id' for other joint sets"
        )
    return tuple(k - 1 for k in JOINT_ORDERS_1BASED[name])


@dataclass(frozen=True)
class JointLayout:
    """Where the model's joints live in the 99-d frame.

    ``columns`` [d] are the frame columns the model reads and predicts, joint by joint
    (d = 3K). ``translation_as_joint`` appends columns 0-2 as an extra pseudo-joint;
    ``zero_root`` makes joint 1 a constant zero joint (root_channels = "zero").
    """

    joint_set: str
    side_convention: str
    joints_32: tuple[int, ...]
    parents: tuple[int, ...]
    names: tuple[str, ...]
    columns: tuple[int, ...]
    zero_root: bool

    @property
    def n_joints(self) -> int:
        return len(self.names)

    @property
    def dim(self) -> int:
        return len(self.columns)


@cache
def joint_layout(
    joint_set: str = "paper17",
    side_convention: str = "h36m",
    root_channels: str = "rotation_increment",
    include_translation: bool | str = False,
) -> JointLayout:
    """The joint layout of a model config (reading notes, item 1)."""
    if root_channels not in ("rotation_increment", "zero"):
        raise DataError(
            f"unknown root_channels {root_channels!r}; choose 'rotation_increment' or 'zero'"
        )
    if include_translation not in (False, "as_joint"):
        raise DataError(
            f"unknown include_translation {include_translation!r}; choose false or 'as_joint'"
        )
    joints = joint_indices_32(joint_set, side_convention)
    parents = reduced_parents(joints)
    names = tuple(JOINT_NAMES_32[j] for j in joints)
    columns = tuple(int(c) for c in joint_columns(joints))
    if include_translation == "as_joint":
        columns = columns + (0, 1, 2)
        parents = parents + (0,)
        names = names + ("RootTranslation",)
    return JointLayout(
        joint_set=joint_set,
        side_convention=side_convention,
        joints_32=joints,
        parents=parents,
        names=names,
        columns=columns,
        zero_root=root_channels == "zero",
    )


def paper17_table() -> list[tuple[int, str, int, tuple[int, int, int]]]:
    """Rows (paper joint, name, 32-index, columns) of the default mapping, for docs."""
    joints = joint_indices_32("paper17")
    return [
        (k + 1, JOINT_NAMES_32[j], j, (3 + 3 * j, 4 + 3 * j, 5 + 3 * j))
        for k, j in enumerate(joints)
    ]
