"""push_pull_fill against analytic cases and a brute-force convexity check."""
import pytest
import torch

from hogan.models import push_pull_fill
from hogan.utils.checks import debug_checks


def _holey_mask(b, h, w, seed):
    g = torch.Generator().manual_seed(seed)
    m = (torch.rand(b, 1, h, w, generator=g) > 0.3).float()
    m[:, :, h // 4: 3 * h // 4, w // 5: 4 * w // 5] = 0   # one big hole
    return m


@pytest.mark.parametrize("size", [(32, 32), (37, 21), (1, 9)])
def test_known_pixels_unchanged_and_fill_in_the_known_range(size):
    h, w = size
    g = torch.Generator().manual_seed(1)
    img = torch.rand(2, 3, h, w, generator=g) * 2 - 1
    mask = _holey_mask(2, h, w, 2)
    mask[:, :, 0, 0] = 1                                   # at least one known pixel
    out = push_pull_fill(img, mask)
    assert out.shape == img.shape
    known = mask.expand_as(img) > 0
    assert torch.equal(out[known], img[known])
    for b in range(2):
        for c in range(3):
            vals = img[b, c][mask[b, 0] > 0]
            assert out[b, c].min() >= vals.min() - 1e-6 and out[b, c].max() <= vals.max() + 1e-6


def test_constant_image_is_filled_with_the_constant_and_nothing_known_gives_zero():
    img = torch.full((1, 3, 24, 40), 0.37)
    mask = _holey_mask(1, 24, 40, 3)
    torch.testing.assert_close(push_pull_fill(img, mask), img)
    torch.testing.assert_close(push_pull_fill(img, torch.zeros(1, 1, 24, 40)), torch.zeros_like(img))


def test_fill_follows_the_nearer_side():
    """Left half known at -1, right half known at +1, a hole in the middle column band: the filled
    values rise from left to right (a smooth continuation, not a constant)."""
    img = torch.cat([torch.full((1, 1, 16, 16), -1.0), torch.full((1, 1, 16, 16), 1.0)], -1)
    mask = torch.ones(1, 1, 16, 32)
    mask[..., 8:24] = 0
    out = push_pull_fill(img, mask)[0, 0, 8]
    hole = out[8:24]
    assert torch.all(hole[1:] >= hole[:-1] - 1e-6) and hole[0] < -0.3 and hole[-1] > 0.3


def test_gradient_and_input_checks():
    img = torch.rand(1, 3, 8, 8, dtype=torch.float64, requires_grad=True)
    mask = _holey_mask(1, 8, 8, 4).double()
    mask[..., 0, 0] = 1
    assert torch.autograd.gradcheck(lambda x: push_pull_fill(x, mask), (img,))
    with pytest.raises(ValueError, match="mask"):
        push_pull_fill(img, mask.expand(1, 2, 8, 8))
    with debug_checks(False):            # the value range is scanned in debug mode only
        push_pull_fill(img, mask * 2)
    with debug_checks():
        with pytest.raises(ValueError, match="in \\[0, 1\\]"):
            push_pull_fill(img, mask * 2)
