"""The skeleton, the paper's 17 joints and the joint orders of Fig. 4 against the reading
notes (item 1: the mapping table and the reduced tree; item 7: the walks and the misprint)
and the data README (the always-zero values)."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from data_tools.errors import DataError
from data_tools.skeleton import (
    ALWAYS_ZERO_DIMS,
    FRAME_DIM,
    JOINT_NAMES_32,
    JOINT_ORDERS_1BASED,
    OFFSETS_32,
    PARENTS_32,
    is_bone_walk,
    joint_columns,
    joint_indices_32,
    joint_layout,
    joint_order,
    non_bone_steps,
    paper17_table,
    reduced_parents,
)

# Reading notes, item 1, "Default mapping": paper joint -> (H3.6M name, 32-index, columns).
PAPER17_TABLE = {
    1: ("Hips", 0, (3, 4, 5)),
    2: ("RightUpLeg", 1, (6, 7, 8)),
    3: ("RightLeg", 2, (9, 10, 11)),
    4: ("RightFoot", 3, (12, 13, 14)),
    5: ("LeftUpLeg", 6, (21, 22, 23)),
    6: ("LeftLeg", 7, (24, 25, 26)),
    7: ("LeftFoot", 8, (27, 28, 29)),
    8: ("Spine", 11, (36, 37, 38)),
    9: ("Spine1", 12, (39, 40, 41)),
    10: ("Neck", 13, (42, 43, 44)),
    11: ("Head", 14, (45, 46, 47)),
    12: ("LeftArm", 17, (54, 55, 56)),
    13: ("LeftForeArm", 18, (57, 58, 59)),
    14: ("LeftHand", 19, (60, 61, 62)),
    15: ("RightArm", 25, (78, 79, 80)),
    16: ("RightForeArm", 26, (81, 82, 83)),
    17: ("RightHand", 27, (84, 85, 86)),
}

# Reading notes, item 1, "Reduced tree": child <- parent, paper numbering.
REDUCED_TREE = {
    2: 1, 3: 2, 4: 3, 5: 1, 6: 5, 7: 6, 8: 1, 9: 8, 10: 9, 11: 10,
    12: 9, 13: 12, 14: 13, 15: 9, 16: 15, 17: 16,
}  # fmt: skip

# Reading notes, item 7, the corrected lists.
TRAVELING = (9, 8, 1, 2, 3, 4, 3, 2, 1, 5, 6, 7, 6, 5, 1, 8, 9, 10, 11, 10, 9,
             15, 16, 17, 16, 15, 9, 12, 13, 14, 13, 12, 9)  # fmt: skip
SURROUNDING = (9, 15, 16, 17, 16, 15, 9, 8, 1, 2, 3, 4, 3, 2, 1, 5, 6, 7, 6, 5, 1,
               8, 9, 12, 13, 14, 13, 12, 9, 10, 11, 10, 9)  # fmt: skip

# Data README: "45 values are exactly zero in every frame of every file".
README_ZERO_LIST = "10 11 16-20 25 26 31-35 48-50 58 59 63-74 82 83 87-98"
# Reading notes, item 1: "the dims with std > 1e-4 are exactly 54".
VARYING_LIST = "0-9, 12-15, 21-24, 27-30, 36-47, 51-57, 60-62, 75-81, 84-86"


def expand_ranges(text: str) -> list[int]:
    out = []
    for part in text.replace(",", " ").split():
        lo, _, hi = part.partition("-")
        out.extend(range(int(lo), int(hi or lo) + 1))
    return out


def paper17_parents() -> tuple[int, ...]:
    return reduced_parents(joint_indices_32("paper17"))


# --- the 32-joint skeleton -------------------------------------------------------------


def test_32_skeleton_shapes_and_tree():
    assert len(JOINT_NAMES_32) == len(PARENTS_32) == len(OFFSETS_32) == 32
    assert FRAME_DIM == 99
    # parents precede children, so one pass in index order is a valid FK order
    assert PARENTS_32[0] == -1
    assert all(0 <= p < j for j, p in enumerate(PARENTS_32) if j > 0)
    with pytest.raises(ValueError):
        OFFSETS_32[0, 0] = 1.0  # read-only


def test_always_zero_dims_match_the_readme():
    assert len(ALWAYS_ZERO_DIMS) == 45
    assert list(ALWAYS_ZERO_DIMS) == expand_ranges(README_ZERO_LIST)
    # and they are the complement of the 54 varying dims of item 1
    varying = expand_ranges(VARYING_LIST)
    assert len(varying) == 54
    assert sorted(set(range(99)) - set(ALWAYS_ZERO_DIMS)) == varying


# --- the paper's 17 joints --------------------------------------------------------------


def test_paper17_mapping_equals_the_table_of_item_1():
    joints = joint_indices_32("paper17")
    assert joints == tuple(row[1] for row in PAPER17_TABLE.values())
    for k, j in enumerate(joints, start=1):
        name, idx, cols = PAPER17_TABLE[k]
        assert JOINT_NAMES_32[j] == name
        assert tuple(joint_columns((j,))) == cols
    assert paper17_table() == [(k, *row) for k, row in PAPER17_TABLE.items()]
    expected_cols = [c for _, _, cols in PAPER17_TABLE.values() for c in cols]
    assert joint_columns(joints).tolist() == expected_cols
    assert joint_columns(joints).dtype == np.int64


def test_paper17_reduced_parents_equal_the_reduced_tree():
    parents = paper17_parents()
    as_paper = {k + 1: p + 1 for k, p in enumerate(parents) if p >= 0}
    assert parents[0] == -1
    assert as_paper == REDUCED_TREE


def test_paper17_drops_exactly_the_clavicles_toes_and_end_joints_of_item_1():
    joints = set(joint_indices_32("paper17"))
    assert {4, 9, 16, 24}.isdisjoint(joints)  # toe bases and clavicles dropped
    # of the 8 model dims that never vary, all are the y, z of the four hinges 3, 6, 13, 16
    layout = joint_layout("paper17")
    constant = [k for k, c in enumerate(layout.columns) if c in ALWAYS_ZERO_DIMS]
    assert layout.dim == 51
    assert [(k // 3 + 1, k % 3) for k in constant] == [
        (3, 1), (3, 2), (6, 1), (6, 2), (13, 1), (13, 2), (16, 1), (16, 2)
    ]  # fmt: skip


def test_contracted_edges_skip_the_clavicle():
    # paper 12 (j17) and 15 (j25) hang from paper 9 (j12) through a dropped clavicle
    parents = paper17_parents()
    assert PARENTS_32[17] == 16 and PARENTS_32[16] == 12
    assert parents[11] == 8 and parents[14] == 8


def test_paper17_clavicles_every_edge_is_a_direct_bone():
    joints = joint_indices_32("paper17_clavicles")
    assert joints[11:] == (16, 17, 18, 24, 25, 26)
    parents = reduced_parents(joints)
    for k, p in enumerate(parents):
        if p >= 0:
            assert PARENTS_32[joints[k]] == joints[p], (k, joints[k], joints[p])
    # and it has the same tree shape as paper17, so the walks of Fig. 4 apply to it
    assert parents == paper17_parents()


def test_varying21_holds_every_joint_with_a_varying_dim():
    joints = joint_indices_32("varying21")
    varying = set(expand_ranges(VARYING_LIST)) - {0, 1, 2}
    assert len(joints) == 21
    assert set(joints) == {(c - 3) // 3 for c in varying}
    # no joint between two kept ones is dropped: every edge is a direct bone
    parents = reduced_parents(joints)
    assert [joints[p] if p >= 0 else -1 for p in parents] == [PARENTS_32[j] for j in joints]


def test_mirrored_swaps_sides():
    h36m = joint_indices_32("paper17", "h36m")
    mirrored = joint_indices_32("paper17", "mirrored")
    assert mirrored[0] == h36m[0]
    assert mirrored[1:4] == h36m[4:7] and mirrored[4:7] == h36m[1:4]  # legs
    assert mirrored[7:11] == h36m[7:11]  # spine, thorax, neck, head
    assert mirrored[11:14] == h36m[14:17] and mirrored[14:17] == h36m[11:14]  # arms
    names = [JOINT_NAMES_32[j] for j in mirrored]
    assert names[1] == "LeftUpLeg" and names[4] == "RightUpLeg"
    assert names[11] == "RightArm" and names[14] == "LeftArm"
    # the tree shape in paper numbering is unchanged
    assert reduced_parents(mirrored) == paper17_parents()


# --- the joint orders of Fig. 4 ---------------------------------------------------------


@pytest.mark.parametrize("name, printed", [("traveling", TRAVELING), ("surrounding", SURROUNDING)])
def test_tours_are_bone_walks_with_the_stated_visit_counts(name, printed):
    order = joint_order(name)
    assert order == tuple(k - 1 for k in printed)
    assert len(order) == 33 == 2 * 16 + 1
    assert order[0] == order[-1] == 8  # paper joint 9
    assert is_bone_walk(order, paper17_parents())
    visits = Counter(k + 1 for k in order)
    assert visits[9] == 5
    assert visits[1] == 3
    assert {k for k, n in visits.items() if n == 1} == {4, 7, 11, 14, 17}
    assert {k for k, n in visits.items() if n == 2} == set(range(1, 18)) - {1, 4, 7, 9, 11, 14, 17}
    assert sum(visits.values()) == 33


def test_traveling_and_surrounding_differ_only_in_subtree_order_at_joint_9():
    def excursions(printed):
        # split the tour at its visits to 9: the subtrees in visiting order
        parts, cur = [], []
        for k in printed[1:]:
            if k == 9:
                parts.append(tuple(cur))
                cur = []
            else:
                cur.append(k)
        return parts

    trav, surr = excursions(TRAVELING), excursions(SURROUNDING)
    assert sorted(trav) == sorted(surr)
    assert [p[0] for p in trav] == [8, 10, 15, 12]
    assert [p[0] for p in surr] == [15, 8, 12, 10]


def test_traveling_as_printed_is_not_a_bone_walk():
    order = joint_order("traveling-as-printed")
    parents = paper17_parents()
    assert len(order) == 33
    assert not is_bone_walk(order, parents)
    edges = {(c, p) for c, p in enumerate(parents) if p >= 0}
    edges |= {(p, c) for c, p in edges}
    bad = [(a + 1, b + 1) for a, b in zip(order[:-1], order[1:]) if (a, b) not in edges]
    assert bad == [(15, 15), (15, 17)]
    visits = Counter(k + 1 for k in order)
    assert visits[16] == 1 and visits[15] == 3
    # it differs from the corrected list exactly at entries 23 (1-based)
    diff = [i + 1 for i, (a, b) in enumerate(zip(order, joint_order("traveling"))) if a != b]
    assert diff == [23]


def test_is_bone_walk_rejects_a_jump_and_accepts_a_single_bone():
    parents = paper17_parents()
    assert is_bone_walk((0, 1), parents)
    assert is_bone_walk((1, 0), parents)
    assert not is_bone_walk((0, 2), parents)  # hip to knee skips the thigh
    assert not is_bone_walk((3, 3), parents)  # staying is not a bone


def test_non_bone_steps_finds_the_misprint_and_nothing_in_the_tours():
    parents = paper17_parents()
    printed = joint_order("traveling-as-printed")
    steps = non_bone_steps(printed, parents)
    assert steps == [21, 22]
    assert [(printed[s] + 1, printed[s + 1] + 1) for s in steps] == [(15, 15), (15, 17)]
    assert non_bone_steps(joint_order("traveling"), parents) == []
    assert non_bone_steps(joint_order("surrounding"), parents) == []
    # the ID order jumps between limbs: 4 -> 5, 7 -> 8, 11 -> 12, 14 -> 15 (1-based)
    assert non_bone_steps(joint_order("id"), parents) == [3, 6, 10, 13]
    assert non_bone_steps((0,), parents) == []


def test_id_order():
    assert joint_order("id") == tuple(range(17))
    assert joint_order("id", n_joints=21) == tuple(range(21))
    assert JOINT_ORDERS_1BASED["id"] == tuple(range(1, 18))


# --- layouts ----------------------------------------------------------------------------


def test_joint_layout_default():
    layout = joint_layout()
    assert layout.n_joints == 17 and layout.dim == 51
    assert layout.joints_32 == joint_indices_32("paper17")
    assert layout.columns == tuple(c for _, _, cols in PAPER17_TABLE.values() for c in cols)
    assert layout.names == tuple(name for name, _, _ in PAPER17_TABLE.values())
    assert layout.parents == paper17_parents()
    assert layout.zero_root is False


def test_joint_layout_translation_as_joint_and_zero_root():
    layout = joint_layout(include_translation="as_joint", root_channels="zero")
    assert layout.n_joints == 18 and layout.dim == 54
    assert layout.columns[-3:] == (0, 1, 2)
    assert layout.columns[:51] == joint_layout().columns
    assert layout.parents[-1] == 0
    assert layout.names[-1] == "RootTranslation"
    assert layout.zero_root is True


# --- unknown names ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "call, bad",
    [
        (lambda: joint_indices_32("paper18"), "paper18"),
        (lambda: joint_indices_32("paper17", "left-handed"), "left-handed"),
        (lambda: joint_indices_32("varying21", "mirrored"), "varying21"),
        (lambda: joint_order("zigzag"), "zigzag"),
        (lambda: joint_order("traveling", n_joints=21), "21"),
        (lambda: joint_layout(root_channels="absolute"), "absolute"),
        (lambda: joint_layout(include_translation="as_channels"), "as_channels"),
        (lambda: joint_layout(include_translation=True), "True"),
        (lambda: joint_layout(joint_set="all32"), "all32"),
    ],
)
def test_unknown_names_raise_data_error_naming_the_value(call, bad):
    with pytest.raises(DataError, match=bad):
        call()
