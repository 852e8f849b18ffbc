"""Region masks, pooled region PSNR / L1, and period-2 spectral energy against hand-built expectations."""
import json
import math

import numpy as np
import pytest
import torch

from hogan.metrics.regions import REGIONS, RegionMetrics, period2_energy, region_masks


def _t(a):
    return torch.tensor(np.asarray(a, dtype=np.float32)).reshape(1, 1, *np.asarray(a).shape)


def _random_inputs(gen, b, h, w):
    """Random binary (hand, obj, src_fg, visible) with hand and object disjoint."""
    label = torch.randint(0, 3, (b, 1, h, w), generator=gen)  # 0 bg, 1 hand, 2 object
    hand = (label == 1).float()
    obj = (label == 2).float()
    src = (torch.rand(b, 1, h, w, generator=gen) < 0.5).float()
    vis = (torch.rand(b, 1, h, w, generator=gen) < 0.5).float()
    return hand, obj, src, vis


# ----------------------------------------------------------------------------------- region_masks

def test_region_masks_hand_built():
    # One pixel per case; comments give (hand, obj, src_fg, visible) -> region.
    hand = _t([[1, 0, 1, 1],
               [0, 0, 0, 0]])
    obj = _t([[0, 1, 0, 0],
              [1, 0, 0, 0]])
    src = _t([[0, 1, 1, 0],
              [1, 1, 0, 0]])
    vis = _t([[1, 1, 0, 0],
              [0, 1, 0, 1]])
    expected = np.array([
        # (1,0,0,1) fg_vis, (0,1,1,1) fg_vis, (1,0,1,0) hand_unseen, (1,0,0,0) hand_unseen
        ["fg_visible", "fg_visible", "hand_unseen", "hand_unseen"],
        # (0,1,1,0) obj_unseen, (0,0,1,1) hole (vis ignored on bg), (0,0,0,0) known, (0,0,0,1) known
        ["object_unseen", "hole", "known_bg", "known_bg"],
    ])
    masks = region_masks(hand, obj, src, vis)
    assert tuple(masks) == REGIONS
    for r in REGIONS:
        assert masks[r].shape == (1, 1, 2, 4)
        assert masks[r].dtype == torch.float32
        np.testing.assert_array_equal(masks[r][0, 0].numpy(), (expected == r).astype(np.float32), err_msg=r)
    total = sum(masks[r] for r in REGIONS)
    assert torch.equal(total, torch.ones_like(total))


def test_region_masks_random_partition_matches_per_pixel_rules():
    gen = torch.Generator().manual_seed(0)
    hand, obj, src, vis = _random_inputs(gen, 2, 6, 5)
    masks = region_masks(hand, obj, src, vis.bool())  # bool accepted too
    stacked = torch.cat([masks[r] for r in REGIONS], dim=1)
    assert torch.equal(stacked.sum(1), torch.ones(2, 6, 5))
    for b in range(2):
        for i in range(6):
            for j in range(5):
                hd, ob, sf, vi = (int(x[b, 0, i, j]) for x in (hand, obj, src, vis))
                if hd or ob:
                    want = "fg_visible" if vi else ("hand_unseen" if hd else "object_unseen")
                else:
                    want = "hole" if sf else "known_bg"
                got = [r for r in REGIONS if masks[r][b, 0, i, j] == 1]
                assert got == [want], (b, i, j)


def test_region_masks_errors():
    z = torch.zeros(1, 1, 3, 3)
    half = z.clone()
    half[0, 0, 1, 1] = 0.5
    with pytest.raises(ValueError, match="mask_obj_tgt must contain only 0 and 1"):
        region_masks(z, half, z, z)
    with pytest.raises(ValueError, match="tgt_visible must contain only 0 and 1"):
        region_masks(z, z, z, half)
    one = z.clone()
    one[0, 0, 0, 0] = 1
    with pytest.raises(ValueError, match="disjoint.*1 pixels"):
        region_masks(one, one, z, z)
    with pytest.raises(ValueError, match="mask_fg_src must have shape"):
        region_masks(z, z, torch.zeros(1, 1, 3, 4), z)
    with pytest.raises(ValueError, match="mask_hand_tgt must have shape"):
        region_masks(torch.zeros(1, 3, 3, 3), z, z, z)
    with pytest.raises(TypeError, match="tgt_visible must be a torch.Tensor"):
        region_masks(z, z, z, np.zeros((1, 1, 3, 3)))
    with pytest.raises(TypeError, match="mask_obj_tgt must have dtype"):
        region_masks(z, z.long(), z, z)


# ---------------------------------------------------------------------------------- RegionMetrics

def _naive_pooled(preds, targets, masks_list):
    """numpy reference: concatenate every (pixel, channel) error of each region over all images."""
    out = {}
    total = sum(p.shape[0] * p.shape[2] * p.shape[3] for p in preds)
    for r in REGIONS:
        errs = []
        for p, t, m in zip(preds, targets, masks_list):
            sel = np.broadcast_to(m[r].numpy().astype(bool), p.shape)
            errs.append(p.numpy().astype(np.float64)[sel] - t.numpy().astype(np.float64)[sel])
        e = np.concatenate(errs)
        n = e.size // 3
        if n == 0:
            out[r] = (None, None, 0, 0.0)
        else:
            mse = np.mean(e ** 2)
            out[r] = (10 * np.log10(1 / mse), np.mean(np.abs(e)), n, n / total)
    return out


def test_region_metrics_pooled_matches_numpy_over_two_updates():
    gen = torch.Generator().manual_seed(1)
    rm = RegionMetrics()
    preds, targets, masks_list = [], [], []
    for b, h, w in ((2, 8, 8), (3, 8, 8)):
        masks = region_masks(*_random_inputs(gen, b, h, w))
        p = torch.rand(b, 3, h, w, generator=gen)
        t = torch.rand(b, 3, h, w, generator=gen)
        rm.update(p, t, masks)
        preds.append(p), targets.append(t), masks_list.append(masks)
    res = rm.compute()
    ref = _naive_pooled(preds, targets, masks_list)
    assert rm.num_images == 5
    for r in REGIONS:
        psnr, l1, n, frac = ref[r]
        assert n > 0
        assert res[r]["pixels"] == n and isinstance(res[r]["pixels"], int)
        assert res[r]["psnr"] == pytest.approx(psnr, abs=1e-9)
        assert res[r]["l1"] == pytest.approx(l1, abs=1e-12)
        assert res[r]["fraction"] == pytest.approx(frac, abs=1e-15)
    assert sum(res[r]["fraction"] for r in REGIONS) == pytest.approx(1.0, abs=1e-12)


def test_region_metrics_pooling_is_not_mean_of_per_image_psnr():
    # Image 0: one known_bg pixel with error 0.5; image 1: all 15 known_bg pixels with error 0.01.
    h, w = 4, 4
    z = torch.zeros(2, 1, h, w)
    hand = torch.ones(2, 1, h, w)
    hand[0, 0, 0, 0] = 0  # image 0: hand everywhere except pixel (0, 0)
    hand[1] = 0
    hand[1, 0, 0, 0] = 1  # image 1: hand only at pixel (0, 0)
    masks = region_masks(hand, z, z, z)
    assert masks["known_bg"][0].sum() == 1 and masks["known_bg"][1].sum() == 15
    target = torch.full((2, 3, h, w), 0.25)
    pred = target.clone()
    pred[0] += 0.5
    pred[1] += 0.01
    rm = RegionMetrics()
    rm.update(pred, target, masks)
    got = rm.compute()["known_bg"]["psnr"]
    pooled = 10 * math.log10(1 / ((0.5 ** 2 * 1 + 0.01 ** 2 * 15) / 16))
    per_image = (10 * math.log10(1 / 0.25) + 10 * math.log10(1 / 1e-4)) / 2
    assert got == pytest.approx(pooled, abs=1e-5)
    assert abs(got - per_image) > 4  # 18.04 dB pooled vs 23.01 dB mean of per-image PSNRs
    # Splitting the batch over two update() calls changes nothing.
    rm2 = RegionMetrics()
    m0 = {r: v[:1] for r, v in masks.items()}
    m1 = {r: v[1:] for r, v in masks.items()}
    rm2.update(pred[:1], target[:1], m0)
    rm2.update(pred[1:], target[1:], m1)
    for r in REGIONS:
        for k in ("psnr", "l1", "fraction", "pixels"):
            a, b = rm.compute()[r][k], rm2.compute()[r][k]
            assert (a is None and b is None) or a == pytest.approx(b, abs=1e-12)


def test_region_metrics_exact_copy_empty_region_and_json():
    gen = torch.Generator().manual_seed(2)
    b, h, w = 2, 5, 6
    z = torch.zeros(b, 1, h, w)
    obj = (torch.rand(b, 1, h, w, generator=gen) < 0.5).float()
    src = (torch.rand(b, 1, h, w, generator=gen) < 0.5).float()
    masks = region_masks(z, obj, src, z)  # no hand, nothing visible: fg_visible and hand_unseen empty
    img = torch.rand(b, 3, h, w, generator=gen)
    rm = RegionMetrics()
    rm.update(img, img.clone(), masks)
    res = rm.compute()
    for r in ("fg_visible", "hand_unseen"):
        assert res[r] == {"psnr": None, "l1": None, "fraction": 0.0, "pixels": 0}
    for r in ("object_unseen", "hole", "known_bg"):
        assert res[r]["pixels"] > 0
        assert res[r]["psnr"] == 100.0
        assert res[r]["l1"] == 0.0
    assert sum(res[r]["fraction"] for r in REGIONS) == pytest.approx(1.0, abs=1e-12)
    json.dumps(res, allow_nan=False)
    # A tiny error (MSE 1e-12 < floor) is capped at 100 dB as well.
    rm.reset()
    rm.update((img + 1e-6).clamp(max=1.0), img, masks)
    assert all(rm.compute()[r]["psnr"] == 100.0 for r in ("object_unseen", "hole", "known_bg"))


def test_region_metrics_errors():
    gen = torch.Generator().manual_seed(3)
    masks = region_masks(*_random_inputs(gen, 1, 4, 4))
    img = torch.rand(1, 3, 4, 4, generator=gen)
    rm = RegionMetrics()
    with pytest.raises(RuntimeError, match="before any update"):
        rm.compute()
    for bad in (torch.full_like(img, 1.01), torch.full_like(img, -0.01), img * 2 - 1):
        with pytest.raises(ValueError, match=r"pred01 must have values in \[0, 1\]"):
            rm.update(bad, img, masks)
    with pytest.raises(ValueError, match="target01 must have values"):
        rm.update(img, torch.full_like(img, 1.001), masks)
    rm.update(torch.full_like(img, 1 + 5e-5), torch.full_like(img, -5e-5), masks)  # within tolerance
    with pytest.raises(ValueError, match="target01 must have shape"):
        rm.update(img, torch.rand(1, 3, 4, 5), masks)
    with pytest.raises(ValueError, match="pred01 must have shape"):
        rm.update(torch.rand(1, 1, 4, 4), img, masks)
    with pytest.raises(ValueError, match="missing regions \\['hole'\\]"):
        rm.update(img, img, {r: v for r, v in masks.items() if r != "hole"})
    with pytest.raises(ValueError, match="masks\\['known_bg'\\] must have shape"):
        rm.update(img, img, {**masks, "known_bg": torch.zeros(1, 1, 4, 3)})
    both = {**masks, "hole": masks["hole"] + masks["known_bg"]}
    with pytest.raises(ValueError, match="exactly once"):
        rm.update(img, img, both)
    with pytest.raises(ValueError, match="masks\\['hole'\\] must contain only 0 and 1"):
        rm.update(img, img, {**masks, "hole": masks["hole"] * 0.5})
    with pytest.raises(TypeError, match="masks must be the dict"):
        rm.update(img, img, [masks[r] for r in REGIONS])


# --------------------------------------------------------------------------------- period2_energy

def _grid(h, w):
    i = torch.arange(h, dtype=torch.float64).view(h, 1).expand(h, w)
    j = torch.arange(w, dtype=torch.float64).view(1, w).expand(h, w)
    return i, j


def _naive_period2(x: np.ndarray) -> np.ndarray:
    """Explicit DFT matrices in numpy: (B, C, H, W) -> (B,)."""
    b, c, h, w = x.shape
    ah = np.exp(-2j * np.pi * np.outer(np.arange(h), np.arange(h)) / h)
    aw = np.exp(-2j * np.pi * np.outer(np.arange(w), np.arange(w)) / w)
    out = np.zeros(b)
    for n in range(b):
        tot = nyq = 0.0
        for ch in range(c):
            xc = x[n, ch] - x[n, ch].mean()
            p = np.abs(ah @ xc @ aw.T) ** 2
            tot += p.sum()
            sel = np.zeros((h, w), bool)
            if h % 2 == 0:
                sel[h // 2] = True
            if w % 2 == 0:
                sel[:, w // 2] = True
            nyq += p[sel].sum()
        out[n] = nyq / tot if tot > 0 else 0.0
    return out


def test_period2_constant_checkerboard_stripes():
    assert torch.equal(period2_energy(torch.zeros(2, 3, 8, 8)), torch.zeros(2, dtype=torch.float64))
    const = period2_energy(torch.full((2, 3, 9, 8), 0.3))
    assert const.dtype == torch.float64 and const.shape == (2,)
    assert float(const.abs().max()) < 1e-12
    i, j = _grid(8, 6)
    for pattern in ((-1.0) ** (i + j), (-1.0) ** i, (-1.0) ** j):
        img = torch.stack([0.5 + 0.2 * pattern, 0.1 * pattern, -pattern]).unsqueeze(0).float()
        img = torch.cat([img, 3 * img])
        got = period2_energy(img)
        assert torch.allclose(got, torch.ones(2, dtype=torch.float64), atol=1e-9, rtol=0), got


def test_period2_smooth_and_mix():
    h, w = 32, 32
    i, j = _grid(h, w)
    blob = torch.exp(-((i - 15.5) ** 2 + (j - 15.5) ** 2) / (2 * 4.0 ** 2))
    smooth = blob + 0.3 * torch.cos(2 * math.pi * i / h) + 0.2 * torch.sin(2 * math.pi * 2 * j / w)
    img = smooth.expand(1, 3, h, w)
    assert float(period2_energy(img)[0]) < 1e-3
    # Mix with a checkerboard of amplitude a orthogonal to the cos/sin terms: by Parseval the
    # Nyquist share is a^2 HW / (a^2 HW + sum((s - mean s)^2)) per channel, up to the blob's tiny
    # Nyquist content (removed here by using only the exactly band-limited part).
    band = 0.3 * torch.cos(2 * math.pi * i / h) + 0.2 * torch.sin(2 * math.pi * 2 * j / w)
    checker = (-1.0) ** (i + j)
    for a in (0.05, 0.3, 1.0):
        x = torch.stack([band + a * checker, 2 * band + a * checker]).unsqueeze(0)  # C = 2
        e_check = 2 * a ** 2 * h * w
        e_band = float(((band - band.mean()) ** 2).sum()) * (1 + 4)
        want = e_check / (e_check + e_band)
        assert float(period2_energy(x)[0]) == pytest.approx(want, abs=1e-12)
    mixed = (smooth + 0.1 * checker).expand(1, 3, h, w)
    assert float(period2_energy(mixed)[0]) == pytest.approx(_naive_period2(mixed.numpy())[0], abs=1e-12)


@pytest.mark.parametrize("h,w", [(5, 7), (5, 6), (6, 7), (6, 4)])
def test_period2_matches_naive_dft_any_size(h, w):
    gen = torch.Generator().manual_seed(h * 10 + w)
    x = torch.rand(3, 2, h, w, generator=gen, dtype=torch.float64)
    got = period2_energy(x)
    np.testing.assert_allclose(got.numpy(), _naive_period2(x.numpy()), atol=1e-12, rtol=0)
    if h % 2 and w % 2:
        assert torch.equal(got, torch.zeros(3, dtype=torch.float64))
    else:
        assert bool((got > 0).all())
    # Per-image: each batch entry is independent of the others.
    assert float(period2_energy(x[1:2])[0]) == pytest.approx(float(got[1]), abs=1e-15)


def test_period2_errors():
    with pytest.raises(ValueError, match="image must have shape"):
        period2_energy(torch.zeros(3, 8, 8))
    with pytest.raises(TypeError, match="image must have dtype"):
        period2_energy(torch.zeros(1, 3, 8, 8, dtype=torch.long))
    with pytest.raises(ValueError, match="NaN or inf"):
        period2_energy(torch.full((1, 1, 4, 4), float("nan")))
