"""Warping conventions: pixel centres, flows in pixels, flow resizing."""
import torch

from hogan.render import grid_to_pixel, pixel_grid, pixel_to_grid, resize_flow, sample_at, warp_by_flow


def test_sampling_at_pixel_centres_returns_pixels():
    img = torch.rand(2, 3, 5, 7)
    xy = pixel_grid(5, 7)[None].expand(2, -1, -1, -1)
    torch.testing.assert_close(sample_at(img, xy), img)
    g = pixel_to_grid(xy, 5, 7)
    torch.testing.assert_close(grid_to_pixel(g, 5, 7), xy)
    # Between two horizontal neighbours: the average.
    mid = xy.clone()
    mid[..., 0] += 0.5
    out = sample_at(img, mid)
    torch.testing.assert_close(out[..., :-1], 0.5 * (img[..., :-1] + img[..., 1:]))


def test_integer_flow_is_a_shift():
    img = torch.rand(1, 2, 8, 9)
    flow = torch.zeros(1, 2, 8, 9)
    flow[:, 0] = 2.0   # sample 2 px to the right
    flow[:, 1] = -1.0  # and 1 px up
    out = warp_by_flow(img, flow)
    torch.testing.assert_close(out[:, :, 1:, :-2], img[:, :, :-1, 2:])
    assert (out[:, :, 0] == 0).all() and (out[:, :, :, -2:] == 0).all()  # zeros padding


def test_resize_flow_rescales_values():
    flow = torch.zeros(1, 2, 16, 16)
    flow[:, 0] = 8.0
    flow[:, 1] = -4.0
    small = resize_flow(flow, (4, 4))
    assert small.shape == (1, 2, 4, 4)
    torch.testing.assert_close(small[:, 0], torch.full((1, 4, 4), 2.0))
    torch.testing.assert_close(small[:, 1], torch.full((1, 4, 4), -1.0))
    # A shift at full resolution, warped at a quarter resolution, is the same shift in those pixels.
    img = torch.rand(1, 1, 4, 4)
    torch.testing.assert_close(warp_by_flow(img, small)[:, :, 1:, :2], img[:, :, :3, 2:])
    odd = resize_flow(flow, (5, 6))
    torch.testing.assert_close(odd[:, 0], torch.full((1, 5, 6), 8.0 * 6 / 16))
