"""PSNR, SSIM and L1 against closed forms and a naive SSIM loop."""
import math

import numpy as np
import pytest
import torch

from hogan.metrics.image import SSIM_K1, SSIM_K2, l1, psnr, ssim, ssim_map

from conftest import DEVICES

C1 = SSIM_K1 ** 2
C2 = SSIM_K2 ** 2


def _gauss1d():
    k = np.arange(11) - 5.0
    g = np.exp(-k ** 2 / (2 * 1.5 ** 2))
    return g / g.sum()


def ssim_map_naive(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Loop over every valid 11x11 window of (C, H, W) images, central moments with Gaussian weights."""
    w = np.outer(_gauss1d(), _gauss1d())
    c, h, wd = x.shape
    out = np.empty((c, h - 10, wd - 10))
    for ch in range(c):
        for i in range(h - 10):
            for j in range(wd - 10):
                px = x[ch, i:i + 11, j:j + 11]
                py = y[ch, i:i + 11, j:j + 11]
                mx, my = (w * px).sum(), (w * py).sum()
                vx = (w * (px - mx) ** 2).sum()
                vy = (w * (py - my) ** 2).sum()
                cxy = (w * (px - mx) * (py - my)).sum()
                out[ch, i, j] = ((2 * mx * my + C1) * (2 * cxy + C2)) / ((mx ** 2 + my ** 2 + C1) * (vx + vy + C2))
    return out


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_identical_images(device, dtype):
    x = torch.rand(3, 3, 20, 24, dtype=dtype, device=device)
    p, s, e = psnr(x, x), ssim(x, x), l1(x, x)
    for v in (p, s, e):
        assert v.shape == (3,) and v.dtype == torch.float64
    assert torch.isinf(p).all() and (p > 0).all()
    torch.testing.assert_close(s, torch.ones(3, dtype=torch.float64, device=device), rtol=0, atol=1e-12)
    assert (e == 0).all()


@pytest.mark.parametrize("d", [0.01, 0.05, 0.2])
def test_psnr_constant_offset_exact(d):
    target = torch.rand(2, 3, 16, 16, dtype=torch.float64) * (1 - d)
    pred = target + d
    expected = -10 * math.log10(d ** 2)
    torch.testing.assert_close(psnr(pred, target), torch.full((2,), expected, dtype=torch.float64),
                               rtol=0, atol=1e-9)
    torch.testing.assert_close(l1(pred, target), torch.full((2,), d, dtype=torch.float64), rtol=0, atol=1e-12)
    # data_range L adds 20 log10(L) dB
    torch.testing.assert_close(psnr(pred / 2, target / 2, data_range=0.5),
                               torch.full((2,), expected, dtype=torch.float64), rtol=0, atol=1e-9)


def test_psnr_float32_input_close_to_float64():
    target = torch.rand(2, 3, 16, 16, dtype=torch.float64) * 0.9
    pred = target + 0.05
    torch.testing.assert_close(psnr(pred.float(), target.float()), psnr(pred, target), rtol=0, atol=1e-4)


def test_ssim_matches_naive_loop():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(2, 3, 13, 15, generator=g, dtype=torch.float64)
    y = (x + 0.2 * torch.rand(2, 3, 13, 15, generator=g, dtype=torch.float64)).clamp(0, 1)
    smap = ssim_map(x, y)
    assert smap.shape == (2, 3, 3, 5)
    for b in range(2):
        expected = ssim_map_naive(x[b].numpy(), y[b].numpy())
        np.testing.assert_allclose(smap[b].numpy(), expected, rtol=0, atol=1e-12)
        assert abs(float(ssim(x, y)[b]) - expected.mean()) < 1e-12


@pytest.mark.parametrize("a,b", [(0.2, 0.2), (0.3, 0.7), (0.0, 1.0), (0.9, 0.1)])
def test_ssim_constant_images_closed_form(a, b):
    # sigma = 0 everywhere, so only the luminance term is left
    x = torch.full((1, 3, 12, 12), a, dtype=torch.float64)
    y = torch.full((1, 3, 12, 12), b, dtype=torch.float64)
    expected = (2 * a * b + C1) / (a * a + b * b + C1)
    assert abs(float(ssim(x, y)[0]) - expected) < 1e-12


@pytest.mark.parametrize("c", [0.5, 1.0, 1.5])
def test_ssim_contrast_scaled_checkerboard_closed_form(c):
    # x = m + s p, y = m + c s p with p = (-1)^(i+j). With r = sum_k g_k (-1)^k, each window has
    # E[p] = +-r^2 and E[p^2] = 1, hence mu_x = m + s q, mu_y = m + c s q (q = +-r^2),
    # var_x = v = s^2 (1 - r^4), var_y = c^2 v, cov = c v.
    m, s, h, w = 0.5, 0.2, 17, 14
    ii, jj = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    p = (-1.0) ** (ii + jj)
    x = torch.from_numpy(np.broadcast_to(m + s * p, (1, 3, h, w)).copy())
    y = torch.from_numpy(np.broadcast_to(m + c * s * p, (1, 3, h, w)).copy())
    g = _gauss1d()
    r = float((g * (-1.0) ** np.arange(11)).sum())
    q = p[: h - 10, : w - 10] * r * r
    v = s * s * (1 - r ** 4)
    mu_x, mu_y = m + s * q, m + c * s * q
    expected = ((2 * mu_x * mu_y + C1) * (2 * c * v + C2)) / ((mu_x ** 2 + mu_y ** 2 + C1) * ((1 + c * c) * v + C2))
    smap = ssim_map(x, y)
    for ch in range(3):
        np.testing.assert_allclose(smap[0, ch].numpy(), expected, rtol=0, atol=1e-12)
    assert abs(float(ssim(x, y)[0]) - expected.mean()) < 1e-12
    if c != 1.0:
        assert float(ssim(x, y)[0]) < 1.0


def test_masked_psnr_and_l1_analytic():
    d, e = 0.1, 0.02
    target = torch.rand(2, 3, 8, 10, dtype=torch.float64) * 0.8
    mask = torch.zeros(2, 1, 8, 10, dtype=torch.float64)
    mask[0, :, 2:5, 3:9] = 1  # 18 pixels
    mask[1, :, :, :4] = 1  # 32 pixels
    pred = target + d * mask + e * (1 - mask)
    torch.testing.assert_close(psnr(pred, target, mask), torch.full((2,), -10 * math.log10(d * d), dtype=torch.float64),
                               rtol=0, atol=1e-9)
    torch.testing.assert_close(l1(pred, target, mask), torch.full((2,), d, dtype=torch.float64), rtol=0, atol=1e-12)
    k = torch.tensor([18.0, 32.0], dtype=torch.float64)
    mse_all = (k * d * d + (80 - k) * e * e) / 80
    torch.testing.assert_close(psnr(pred, target), -10 * torch.log10(mse_all), rtol=0, atol=1e-9)
    # bool masks mean the same
    torch.testing.assert_close(psnr(pred, target, mask.bool()), psnr(pred, target, mask))


def test_masked_empty_mask_is_nan():
    x = torch.rand(2, 3, 16, 16)
    y = torch.rand(2, 3, 16, 16)
    mask = torch.ones(2, 1, 16, 16)
    mask[1] = 0
    for fn in (psnr, l1, ssim):
        v = fn(x, y, mask)
        assert torch.isfinite(v[0]) and torch.isnan(v[1])


def test_masked_ssim_analytic():
    # Left 14 columns identical, right part different: windows centred at columns 5..8 never
    # see the right part, so SSIM over those centres is exactly 1.
    g = torch.Generator().manual_seed(1)
    x = torch.rand(1, 3, 16, 28, generator=g, dtype=torch.float64)
    y = x.clone()
    y[..., 14:] = torch.rand(1, 3, 16, 14, generator=g, dtype=torch.float64)
    mask = torch.zeros(1, 1, 16, 28)
    mask[..., 5:9] = 1
    assert abs(float(ssim(x, y, mask)[0]) - 1.0) < 1e-12
    assert float(ssim(x, y)[0]) < 0.99
    # a full mask is the unmasked SSIM; a mask only on the 5-pixel border has no window centre
    torch.testing.assert_close(ssim(x, y, torch.ones(1, 1, 16, 28)), ssim(x, y), rtol=0, atol=1e-14)
    border = torch.ones(1, 1, 16, 28)
    border[..., 5:-5, 5:-5] = 0
    assert torch.isnan(ssim(x, y, border)).all()
    # the masked value is the mean of the map over the centres in the mask
    m2 = torch.zeros(1, 1, 16, 28)
    m2[0, 0, 7, 20] = 1
    m2[0, 0, 9, 6] = 1
    smap = ssim_map(x, y)[0]  # (3, 6, 18)
    expected = (smap[:, 2, 15].sum() + smap[:, 4, 1].sum()) / 6
    assert abs(float(ssim(x, y, m2)[0]) - float(expected)) < 1e-14


@pytest.mark.parametrize("fn", [psnr, ssim, l1])
def test_input_checks(fn):
    x = torch.rand(1, 3, 12, 12)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        fn(x * 2 - 1, x)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        fn(x, x + 1.5)
    bad = x.clone()
    bad[0, 0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        fn(bad, x)
    with pytest.raises(ValueError, match="shape"):
        fn(x, torch.rand(1, 3, 12, 13))
    with pytest.raises(ValueError, match="shape"):
        fn(torch.rand(1, 1, 12, 12), torch.rand(1, 1, 12, 12))
    with pytest.raises(TypeError, match="dtype"):
        fn((x * 255).to(torch.uint8), (x * 255).to(torch.uint8))
    with pytest.raises(ValueError, match="0 and 1"):
        fn(x, x, torch.full((1, 1, 12, 12), 0.5))
    with pytest.raises(ValueError, match="mask"):
        fn(x, x, torch.ones(1, 3, 12, 12))


def test_ssim_needs_11_pixels():
    x = torch.rand(1, 3, 10, 40)
    with pytest.raises(ValueError, match="11x11"):
        ssim(x, x)
