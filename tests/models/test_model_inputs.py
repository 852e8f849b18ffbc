"""PoseMaps / GeneratorInputs contracts: shapes, ranges, binary masks, device moves."""
import dataclasses

import pytest
import torch

from hogan.models import GeneratorInputs, PoseMaps, make_dummy_inputs, pose_condition, pose_condition_channels


def _maps(b=2, h=8, w=8, ch=3, co=3, **override):
    fields = dict(
        coarse=torch.zeros(b, 3, h, w),
        topo_hand=torch.zeros(b, ch, h, w),
        topo_obj=torch.zeros(b, co, h, w),
        mask_hand=torch.zeros(b, 1, h, w),
        mask_obj=torch.zeros(b, 1, h, w),
        flow=torch.zeros(b, 2, h, w),
        flow_valid=torch.zeros(b, 1, h, w),
    )
    fields.update(override)
    return PoseMaps(**fields)


def test_mask_fg_is_the_union():
    hand = torch.zeros(1, 1, 4, 4)
    obj = torch.zeros(1, 1, 4, 4)
    hand[..., 0, :2] = 1
    obj[..., 0, 1:3] = 1
    maps = _maps(1, 4, 4, mask_hand=hand, mask_obj=obj)
    expected = torch.zeros(1, 1, 4, 4)
    expected[..., 0, :3] = 1
    assert torch.equal(maps.mask_fg, expected)


@pytest.mark.parametrize("field,value,match", [
    ("coarse", torch.zeros(2, 4, 8, 8), "coarse"),
    ("mask_hand", torch.zeros(2, 1, 8, 9), "mask_hand"),
    ("flow", torch.zeros(2, 3, 8, 8), "flow"),
    ("topo_obj", torch.zeros(3, 3, 8, 8), "topo_obj"),
])
def test_bad_shapes_name_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        _maps(**{field: value})


def test_ranges_and_binary_masks_are_checked():
    with pytest.raises(ValueError, match=r"coarse must lie in \[-1"):
        _maps(coarse=torch.full((2, 3, 8, 8), 1.5))
    with pytest.raises(ValueError, match="mask_obj must contain only 0 and 1"):
        _maps(mask_obj=torch.full((2, 1, 8, 8), 0.5))
    with pytest.raises(ValueError, match="flow contains NaN"):
        _maps(flow=torch.full((2, 2, 8, 8), float("nan")))
    with pytest.raises(TypeError, match="dtype"):
        _maps(mask_hand=torch.zeros(2, 1, 8, 8, dtype=torch.int64))


def test_generator_inputs_checks():
    src, tgt = _maps(), _maps()
    img = torch.zeros(2, 3, 8, 8)
    bg = torch.ones(2, 1, 8, 8)
    GeneratorInputs(img, src, tgt, bg)
    with pytest.raises(ValueError, match="src_image must lie"):
        GeneratorInputs(img + 2, src, tgt, bg)
    with pytest.raises(ValueError, match="bg_mask"):
        GeneratorInputs(img, src, tgt, torch.ones(2, 1, 4, 4))
    with pytest.raises(ValueError, match="tgt.coarse"):
        GeneratorInputs(img, src, _maps(h=4, w=4), bg)
    with pytest.raises(ValueError, match="topo_hand"):
        GeneratorInputs(img, src, _maps(ch=4), bg)
    with pytest.raises(TypeError, match="PoseMaps"):
        GeneratorInputs(img, src, {"coarse": img}, bg)


def test_frozen_and_to_casts_every_tensor():
    inputs = make_dummy_inputs(2, 16, 16, generator=torch.Generator().manual_seed(0))
    with pytest.raises(dataclasses.FrozenInstanceError):
        inputs.src_image = None
    moved = inputs.to(torch.float64)
    assert moved.src_image.dtype == torch.float64
    for maps in (moved.src, moved.tgt):
        for f in dataclasses.fields(maps):
            assert getattr(maps, f.name).dtype == torch.float64
    assert moved.bg_mask.dtype == torch.float64


def test_dummy_inputs_are_consistent():
    inputs = make_dummy_inputs(3, 32, 32, shift=2.0, generator=torch.Generator().manual_seed(1))
    assert inputs.shape == (3, 32, 32)
    assert torch.count_nonzero(inputs.src.flow) == 0
    # The target hand is the source hand moved right by 2 px: flow -2 on the hand, 0 elsewhere.
    fx = inputs.tgt.flow[:, 0]
    assert torch.all(fx[inputs.tgt.mask_hand[:, 0] > 0] == -2)
    assert torch.all(fx[inputs.tgt.mask_hand[:, 0] == 0] == 0)
    # The background mask excludes every foreground pixel of both poses.
    assert torch.all(inputs.bg_mask * inputs.src.mask_fg == 0)
    assert torch.all(inputs.bg_mask * inputs.tgt.mask_fg == 0)


def test_pose_condition_layout():
    maps = _maps(1, 4, 4, ch=3, co=5, mask_obj=torch.ones(1, 1, 4, 4))
    cond = pose_condition(maps)
    assert cond.shape == (1, pose_condition_channels(3, 5), 4, 4)
    assert torch.equal(cond[:, -1:], maps.mask_obj)
    assert torch.equal(cond[:, 3:8], maps.topo_obj)
