"""PoseMaps / GeneratorInputs contracts: shapes and dtypes always, ranges and binary masks in debug
mode, device moves."""
import dataclasses

import pytest
import torch

from hogan.models import GeneratorInputs, PoseMaps, make_dummy_inputs, pose_condition, pose_condition_channels
from hogan.utils.checks import debug_checks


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


def test_missing_topology_is_caught_at_the_entry_point():
    # The streams and U-Nets no longer check their condition maps: a missing one stops here.
    for field in ("topo_hand", "topo_obj"):
        with pytest.raises(TypeError, match=f"PoseMaps.{field} must be a torch.Tensor, got NoneType"):
            _maps(**{field: None})


def test_dtypes_are_checked_always():
    with debug_checks(False), pytest.raises(TypeError, match="dtype"):
        _maps(mask_hand=torch.zeros(2, 1, 8, 8, dtype=torch.int64))
    with pytest.raises(TypeError, match="src_image must have dtype float"):
        GeneratorInputs(torch.zeros(2, 3, 8, 8, dtype=torch.uint8), _maps(), _maps(), torch.ones(2, 1, 8, 8))
    with debug_checks(False), pytest.raises(TypeError, match="dtype"):
        _maps(flow=torch.zeros(2, 2, 8, 8, dtype=torch.int32))


_BAD_MAPS = [
    (dict(coarse=torch.full((2, 3, 8, 8), 1.5)), r"coarse must lie in \[-1, 1\]"),
    (dict(mask_obj=torch.full((2, 1, 8, 8), 0.5)), "mask_obj must contain only 0 and 1"),
    (dict(flow_valid=torch.full((2, 1, 8, 8), 2.0)), "flow_valid must contain only 0 and 1"),
    (dict(flow=torch.full((2, 2, 8, 8), float("nan"))), "flow contains NaN"),
    (dict(topo_hand=torch.full((2, 3, 8, 8), float("inf"))), "topo_hand contains NaN or inf"),
]


@pytest.mark.parametrize("override,match", _BAD_MAPS)
def test_pose_map_values_are_scanned_in_debug_mode_only(override, match):
    with debug_checks(False):                # off (the default): no value scan
        assert isinstance(_maps(**override), PoseMaps)
    with debug_checks():
        with pytest.raises(ValueError, match=match):
            _maps(**override)
        _maps()                              # good values pass


def test_generator_input_values_are_scanned_in_debug_mode_only():
    src, tgt = _maps(), _maps()
    img = torch.zeros(2, 3, 8, 8)
    bg = torch.ones(2, 1, 8, 8)
    half = torch.full((2, 1, 8, 8), 0.5)
    bad = [
        (dict(src_image=img + 2), "src_image must lie in"),
        (dict(bg_mask=half), "bg_mask must contain only 0 and 1"),
        (dict(paste_mask=half), "paste_mask must contain only 0 and 1"),
        (dict(bg_fill=img - 3), "bg_fill must lie in"),
        (dict(aux_known=half, aux_fill=img), "aux_known must contain only 0 and 1"),
        (dict(aux_known=bg, aux_fill=img + 1.5), "aux_fill must lie in"),
    ]
    base = dict(src_image=img, src=src, tgt=tgt, bg_mask=bg)
    for override, match in bad:
        with debug_checks(False):
            GeneratorInputs(**dict(base, **override))
        with debug_checks():
            with pytest.raises(ValueError, match=match):
                GeneratorInputs(**dict(base, **override))
    with debug_checks():
        # The renderers' float slack on [-1, 1] is accepted.
        GeneratorInputs(**dict(base, src_image=img + 1 + 5e-5, bg_fill=img - 1 - 5e-5, paste_mask=bg))


def test_generator_inputs_checks():
    src, tgt = _maps(), _maps()
    img = torch.zeros(2, 3, 8, 8)
    bg = torch.ones(2, 1, 8, 8)
    GeneratorInputs(img, src, tgt, bg)
    with pytest.raises(ValueError, match="bg_mask"):
        GeneratorInputs(img, src, tgt, torch.ones(2, 1, 4, 4))
    with pytest.raises(ValueError, match="tgt.coarse"):
        GeneratorInputs(img, src, _maps(h=4, w=4), bg)
    with pytest.raises(ValueError, match="topo_hand"):
        GeneratorInputs(img, src, _maps(ch=4), bg)
    with pytest.raises(TypeError, match="PoseMaps"):
        GeneratorInputs(img, src, {"coarse": img}, bg)
    with pytest.raises(ValueError, match="paste_mask must have shape"):
        GeneratorInputs(img, src, tgt, bg, paste_mask=torch.ones(2, 3, 8, 8))
    with pytest.raises(ValueError, match="aux_known and aux_fill must be given together"):
        GeneratorInputs(img, src, tgt, bg, aux_known=bg)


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
