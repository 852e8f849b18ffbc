"""telea_fill: known pixels exact, the hole read from known pixels only, analytic cases, errors."""
import pytest
import torch

from hogan.utils.inpaint import telea_fill


def _case(seed=0):
    g = torch.Generator().manual_seed(seed)
    img = torch.rand(2, 3, 24, 20, generator=g) * 2 - 1
    known = torch.ones(2, 1, 24, 20)
    known[0, :, 5:12, 4:15] = 0
    known[1, :, 10:20, 2:6] = 0
    return img, known


def test_known_pixels_are_returned_exactly():
    img, known = _case()
    out = telea_fill(img, known)
    assert out.dtype == img.dtype and out.shape == img.shape
    k = known.expand_as(img) > 0
    assert torch.equal(out[k], img[k])
    assert not torch.equal(out[~k], img[~k])


def test_hole_is_filled_from_known_pixels_only():
    img, known = _case()
    other = img.clone()
    hole = known.expand_as(img) == 0
    other[hole] = torch.rand(int(hole.sum())) * 2 - 1  # change only what lies under the hole
    assert torch.equal(telea_fill(img, known), telea_fill(other, known))


def test_constant_known_background_gives_about_that_constant():
    img = torch.full((1, 3, 16, 16), 0.3)
    img[..., 4:10, 4:10] = -1.0
    known = torch.ones(1, 1, 16, 16)
    known[..., 4:10, 4:10] = 0
    out = telea_fill(img, known)
    # OpenCV's TELEA itself strays by up to 2 levels of 8 bit on a constant image (166 -> 165..168);
    # one level is 2/255 in [-1, 1], plus half a level of our quantisation.
    assert (out - 0.3).abs().max() <= 2.5 * 2.0 / 255
    assert abs(float(out[..., 4:10, 4:10].mean()) - 0.3) < 2.0 / 255


def test_fill_lies_between_a_dark_left_and_a_bright_right_side():
    img = torch.full((1, 1, 8, 30), -1.0)
    img[..., 15:] = 1.0
    known = torch.ones(1, 1, 8, 30)
    known[..., 10:20] = 0
    out = telea_fill(img, known)[0, 0]
    assert out[:, 10].mean() < out[:, 19].mean()
    assert float(out.min()) >= -1.0 and float(out.max()) <= 1.0


def test_no_known_pixel_or_no_hole_leaves_the_sample_unchanged():
    img, _ = _case()
    for known in (torch.zeros(2, 1, 24, 20), torch.ones(2, 1, 24, 20)):
        assert torch.equal(telea_fill(img, known), img)


def test_other_value_range_and_bool_mask():
    img, known = _case()
    img01 = (img + 1) / 2
    a = telea_fill(img, known)
    b = telea_fill(img01, known > 0, value_range=(0.0, 1.0))
    assert torch.allclose((a + 1) / 2, b, atol=1e-6)


def test_input_errors():
    img, known = _case()
    with pytest.raises(ValueError, match="1 or 3 channels"):
        telea_fill(torch.zeros(1, 2, 8, 8), torch.ones(1, 1, 8, 8))
    with pytest.raises(ValueError, match="known"):
        telea_fill(img, known[:, :, :10])
    with pytest.raises(ValueError, match="radius"):
        telea_fill(img, known, radius=0)
