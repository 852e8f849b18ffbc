"""Joint tables and the native <-> SNAP keypoint orders."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import DEVICES
from hogan.hand import joints as J


def test_tables_are_consistent():
    assert len(J.MANO_JOINT_NAMES) == len(J.MANO_PARENTS) == 16
    assert len(J.NATIVE21_NAMES) == len(J.NATIVE21_PARENTS) == len(J.SNAP21_NAMES) == len(J.SNAP21_PARENTS) == 21
    assert J.MANO_PARENTS == (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14)
    assert J.MANO_JOINT_NAMES[7:10] == ("pinky1", "pinky2", "pinky3")  # native finger order: ..., pinky, ring
    assert J.MANO_JOINT_NAMES[10] == "ring1" and J.MANO_JOINT_NAMES[13] == "thumb1"
    assert sorted(J.NATIVE_TO_SNAP) == list(range(21))
    for parents in (J.NATIVE21_PARENTS, J.SNAP21_PARENTS):
        assert parents[0] == -1 and all(0 <= p < k for k, p in enumerate(parents) if k)


def test_tip_vertex_ids():
    assert J.tip_vertex_ids() == (745, 317, 444, 556, 673)
    assert J.tip_vertex_ids("manopth", "left") == (745, 317, 445, 556, 673)
    assert J.tip_vertex_ids("ho3d", "left") == (744, 333, 444, 555, 672)
    assert J.tip_vertex_ids("smplx") == (744, 320, 443, 554, 671)
    with pytest.raises(ValueError, match="convention"):
        J.tip_vertex_ids("openpose")
    with pytest.raises(ValueError, match="side"):
        J.tip_vertex_ids("manopth", "up")


def test_known_permutation_entries():
    snap = J.native_to_snap(np.arange(21)[:, None])[:, 0]
    assert snap.tolist() == [0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20]
    # Slot by slot, by name: SNAP's thumb chain is native 13, 14, 15 and tip 16, "little" is pinky.
    named = dict(zip(J.SNAP21_NAMES, (J.NATIVE21_NAMES[i] for i in snap)))
    assert named["thumb_mcp"] == "thumb1" and named["thumb_tip"] == "thumb_tip"
    assert named["index_dip"] == "index3" and named["ring_mcp"] == "ring1"
    assert named["little_pip"] == "pinky2" and named["little_tip"] == "pinky_tip"


def test_permutation_maps_tree_to_tree():
    # The parent of every SNAP point is the SNAP image of its native parent.
    for k, p in enumerate(J.SNAP21_PARENTS):
        if p >= 0:
            assert J.NATIVE21_PARENTS[J.NATIVE_TO_SNAP[k]] == J.NATIVE_TO_SNAP[p]


@pytest.mark.parametrize("device", DEVICES)
def test_round_trip_torch(device):
    x = torch.randn(4, 21, 3, dtype=torch.float64, device=device, requires_grad=True)
    snap = J.native_to_snap(x)
    assert snap.device == x.device and snap.dtype == x.dtype and snap.shape == x.shape
    assert torch.equal(J.snap_to_native(snap), x)
    assert torch.equal(J.native_to_snap(J.snap_to_native(x)), x)
    assert torch.equal(snap[:, 4], x[:, 16])
    snap.sum().backward()
    assert torch.equal(x.grad, torch.ones_like(x))


def test_round_trip_numpy_and_axis():
    x = np.random.default_rng(0).normal(size=(2, 21, 2)).astype(np.float32)
    assert np.array_equal(J.snap_to_native(J.native_to_snap(x)), x)
    y = np.moveaxis(x, 1, 2)  # (2, 2, 21): keypoints last
    np.testing.assert_array_equal(np.moveaxis(J.native_to_snap(y, axis=-1), 2, 1), J.native_to_snap(x))
    with pytest.raises(ValueError, match="21 keypoints"):
        J.native_to_snap(np.zeros((16, 3)))
    with pytest.raises(TypeError):
        J.native_to_snap([[0.0] * 3] * 21)
