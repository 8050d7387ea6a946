"""The shared vocabulary (psk_verify/vocabulary.py) against the orders the outputs promise."""
from __future__ import annotations

import numpy as np

from psk_verify import vocabulary as v


def test_leg_pairs_order_and_index_arrays():
    want = [(j, k) for j in range(6) for k in range(j + 1, 6)]  # (1,2), (1,3), ... (5,6): the column order of every (N, 15) array
    assert list(v.LEG_PAIRS) == want and len(want) == 15
    assert v.LEG_PAIR_J.tolist() == [j for j, _ in want] and v.LEG_PAIR_K.tolist() == [k for _, k in want]
    assert v.LEG_PAIR_NAMES[0] == "1-2" and v.LEG_PAIR_NAMES[-1] == "5-6" and v.LEG_PAIR_NAMES[5] == "2-3"
    assert [v.pair_label(j, k) for j, k in want] == list(v.LEG_PAIR_NAMES)


def test_eq34_pairs_are_legs_12_34_56():
    assert v.EQ34_PAIR_NAMES == ("1-2", "3-4", "5-6")
    assert v.EQ34_J.tolist() == [0, 2, 4] and v.EQ34_K.tolist() == [1, 3, 5]
    assert all(p in v.LEG_PAIRS for p in v.EQ34_PAIRS)


def test_bodies_groups_and_pair_names():
    assert len(v.BODY_NAMES) == 16 and v.BODY_NAMES[:6] == tuple(f"leg{j}" for j in range(1, 7))
    assert [v.BODY_INDEX[n] for n in v.BODY_NAMES] == list(range(16))
    assert v.pair_name("part", "spindle") == "spindle-part" == v.pair_name("spindle", "part")
    groups = {n: v.body_group(n) for n in v.BODY_NAMES}
    assert {n for n, g in groups.items() if g == "platform"} == set(v.PLATFORM_GROUP)
    assert {n for n, g in groups.items() if g == "table"} == set(v.TABLE_GROUP)
    assert [n for n, g in groups.items() if g == "fixed"] == ["base"]
    assert not set(v.PLATFORM_GROUP) & set(v.TABLE_GROUP)


def test_old_names_are_the_same_objects():
    from psk_verify.kinematics import constraints
    from psk_verify.scene import bodies, results

    assert constraints.LEG_PAIRS is v.LEG_PAIRS and constraints.EQ34_PAIRS is v.EQ34_PAIRS
    assert bodies.LEG_PAIRS is v.LEG_PAIRS and bodies.BODY_NAMES is v.BODY_NAMES and bodies.pair_name is v.pair_name
    assert results.LEG_PAIR_NAMES is v.LEG_PAIR_NAMES
    assert isinstance(v.LEG_PAIR_J, np.ndarray)
