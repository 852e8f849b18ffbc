"""MetricSuite: registry, range handling, masked averages, unavailable metrics, FID and its cache."""
import math
import os
import subprocess
import sys

import lpips
import numpy as np
import pytest
import torch
from torch import nn

import hogan
from hogan.metrics import METRICS, PER_IMAGE_METRICS, Metric, MetricSuite, register_metric, register_per_image
from hogan.metrics import fid as fid_module
from hogan.metrics import lpips_metric
from hogan.metrics.fid import frechet_distance
from hogan.metrics.image import ssim

PROTO = {"name": "unit_test_32", "resolution": 32, "split": "test", "data_seed": 0}
WEIGHT_FREE = ("psnr", "ssim", "l1", "psnr_fg", "ssim_fg", "l1_fg")


def _offset_batch(seed, b=2, h=24, w=20, d=0.1, e=0.02):
    """Targets in [0.1, 0.8]; prediction = target + d inside the mask, + e outside (in [0, 1] units)."""
    g = torch.Generator().manual_seed(seed)
    target01 = 0.1 + 0.7 * torch.rand(b, 3, h, w, generator=g, dtype=torch.float64)
    mask = torch.zeros(b, 1, h, w, dtype=torch.float64)
    mask[:, :, 4:16, 3:13] = 1
    pred01 = target01 + d * mask + e * (1 - mask)
    return pred01 * 2 - 1, target01 * 2 - 1, mask


def test_registry_has_the_protocol_metrics():
    for name in ("psnr", "ssim", "l1", "psnr_fg", "ssim_fg", "l1_fg", "lpips", "fid"):
        assert name in METRICS
    with pytest.raises(ValueError, match="already registered"):
        register_metric("psnr")(type("Dup", (), {}))


def test_custom_metric_through_the_decorator():
    @register_metric("_test_mean_abs_target")
    class MeanAbsTarget(Metric):
        def __init__(self, ctx):
            super().__init__(ctx)
            self.values = []

        def update(self, batch):
            self.values.append(float(batch.target01.mean()))

        def compute(self):
            return sum(self.values) / len(self.values)

    try:
        suite = MetricSuite(names=("_test_mean_abs_target",), protocol=PROTO)
        suite.update(torch.zeros(1, 3, 12, 12), torch.ones(1, 3, 12, 12))  # target01 = 1
        values, unavailable = suite.compute()
        assert values == {"_test_mean_abs_target": 1.0} and unavailable == {}
    finally:
        del METRICS["_test_mean_abs_target"]


def test_per_image_functions_are_plain_and_registered():
    assert set(PER_IMAGE_METRICS) == set(WEIGHT_FREE)
    d, e = 0.1, 0.02
    pred, target, mask = _offset_batch(0, b=3, d=d, e=e)
    p01, t01 = (pred + 1) / 2, (target + 1) / 2
    l1_fg = PER_IMAGE_METRICS["l1_fg"](p01, t01, mask)
    assert l1_fg.shape == (3,) and l1_fg.dtype == torch.float64
    torch.testing.assert_close(l1_fg, torch.full((3,), d, dtype=torch.float64), rtol=0, atol=1e-12)
    torch.testing.assert_close(PER_IMAGE_METRICS["psnr_fg"](p01, t01, mask),
                               torch.full((3,), -10 * math.log10(d * d), dtype=torch.float64), rtol=0, atol=1e-8)
    # the unmasked functions ignore the mask argument
    torch.testing.assert_close(PER_IMAGE_METRICS["l1"](p01, t01, mask), PER_IMAGE_METRICS["l1"](p01, t01, None))
    with pytest.raises(ValueError, match="already registered"):
        register_per_image("l1")(lambda p, t, m: p.mean((1, 2, 3)))


def test_custom_per_image_function_through_the_decorator():
    @register_per_image("_test_max_target", needs_mask=True)
    def max_target(pred01, target01, mask_fg):
        # NaN for images with an empty mask: skipped by the mean
        values = target01.amax(dim=(1, 2, 3)).double()
        return torch.where(mask_fg.flatten(1).sum(1) > 0, values, torch.full_like(values, float("nan")))

    try:
        assert PER_IMAGE_METRICS["_test_max_target"] is max_target
        target = torch.tensor([0.2, 0.6, 1.0]).view(3, 1, 1, 1).expand(3, 3, 4, 4) * 2 - 1
        mask = torch.ones(3, 1, 4, 4)
        mask[2] = 0
        suite = MetricSuite(names=("_test_max_target",), protocol=PROTO)
        with pytest.raises(ValueError, match="mask_fg is required by _test_max_target"):
            suite.update(target, target)
        suite.update(target, target, mask)
        values, unavailable = suite.compute()
        assert values["_test_max_target"] == pytest.approx(0.4, abs=1e-7) and unavailable == {}
        empty = MetricSuite(names=("_test_max_target",), protocol=PROTO)
        empty.update(target, target, torch.zeros_like(mask))
        values, unavailable = empty.compute()
        assert values["_test_max_target"] is None and "foreground" in unavailable["_test_max_target"]
    finally:
        del METRICS["_test_max_target"], PER_IMAGE_METRICS["_test_max_target"]


def test_weight_free_values_analytic():
    d, e = 0.1, 0.02
    suite = MetricSuite(names=WEIGHT_FREE, protocol=PROTO)
    batches = [_offset_batch(0), _offset_batch(1, b=3)]
    for pred, target, mask in batches:
        suite.update(pred, target, mask)
    values, unavailable = suite.compute()
    assert unavailable == {} and suite.num_images == 5
    frac = 120 / 480  # mask pixels / all pixels
    assert values["psnr_fg"] == pytest.approx(-10 * math.log10(d * d), abs=1e-8)
    assert values["l1_fg"] == pytest.approx(d, abs=1e-10)
    assert values["psnr"] == pytest.approx(-10 * math.log10(frac * d * d + (1 - frac) * e * e), abs=1e-8)
    assert values["l1"] == pytest.approx(frac * d + (1 - frac) * e, abs=1e-10)
    # SSIM: the image-level function on [0, 1] images, averaged over the 5 images
    per_image = torch.cat([ssim((p + 1) / 2, (t + 1) / 2) for p, t, _ in batches])
    per_image_fg = torch.cat([ssim((p + 1) / 2, (t + 1) / 2, m) for p, t, m in batches])
    assert values["ssim"] == pytest.approx(float(per_image.mean()), abs=1e-12)
    assert values["ssim_fg"] == pytest.approx(float(per_image_fg.mean()), abs=1e-12)
    assert 0 < values["ssim_fg"] < 1


def test_images_with_empty_masks_are_skipped():
    pred, target, mask = _offset_batch(0, b=2)
    mask[1] = 0
    target[1] = pred[1]  # would give psnr_fg = inf if it were counted
    suite = MetricSuite(names=("psnr_fg", "l1_fg"), protocol=PROTO)
    suite.update(pred, target, mask)
    values, _ = suite.compute()
    assert values["psnr_fg"] == pytest.approx(20.0, abs=1e-8)
    assert values["l1_fg"] == pytest.approx(0.1, abs=1e-10)
    empty = MetricSuite(names=("psnr_fg", "psnr"), protocol=PROTO)
    empty.update(pred, target, torch.zeros_like(mask))
    values, unavailable = empty.compute()
    assert values["psnr_fg"] is None and "foreground" in unavailable["psnr_fg"]
    assert values["psnr"] is not None


def test_update_checks():
    suite = MetricSuite(names=("psnr", "psnr_fg"), protocol=PROTO)
    x = torch.rand(1, 3, 16, 16)
    with pytest.raises(ValueError, match="mask_fg is required by psnr_fg"):
        suite.update(x, x)
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        suite.update(x + 1.5, x, torch.ones(1, 1, 16, 16))
    MetricSuite(names=("psnr",), protocol=PROTO).update(x, x)  # no mask needed


def test_constructor_checks():
    with pytest.raises(ValueError, match="unknown metrics.*registered"):
        MetricSuite(names=("psnr", "nope"), protocol=PROTO)
    with pytest.raises(ValueError, match="name"):
        MetricSuite(names=("psnr",), protocol={"resolution": 32})
    with pytest.raises(TypeError, match="JSON"):
        MetricSuite(names=("psnr",), protocol={"name": "x", "path": object()})
    with pytest.raises(ValueError, match="repeat"):
        MetricSuite(names=("psnr", "psnr"), protocol=PROTO)


def test_num_images_fixed_by_protocol():
    suite = MetricSuite(names=("psnr",), protocol=dict(PROTO, num_images=3))
    pred, target, _ = _offset_batch(0, b=2)
    suite.update(pred, target)
    with pytest.raises(ValueError, match="num_images=3"):
        suite.compute()
    suite.update(pred[:1], target[:1])
    values, _ = suite.compute()
    assert values["psnr"] is not None


def test_weighted_metrics_unavailable_without_weights(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    monkeypatch.delenv("HOGAN_ALLOW_DOWNLOAD", raising=False)
    suite = MetricSuite(protocol=PROTO)  # the default metric list
    assert suite.names == ("psnr", "ssim", "l1", "psnr_fg", "ssim_fg", "lpips", "fid")
    pred, target, mask = _offset_batch(0)
    suite.update(pred, target, mask)
    values, unavailable = suite.compute()
    folder = os.path.join(str(tmp_path), "hub", "checkpoints")
    assert values["lpips"] is None and "alexnet-owt-7be5be79.pth" in unavailable["lpips"]
    assert values["fid"] is None and "pt_inception-2015-12-05-6726825d.pth" in unavailable["fid"]
    assert folder in unavailable["lpips"] and folder in unavailable["fid"]
    assert set(unavailable) == {"lpips", "fid"}
    assert all(isinstance(values[n], float) for n in ("psnr", "ssim", "l1", "psnr_fg", "ssim_fg"))


def test_versions():
    v = MetricSuite(names=("psnr",), protocol=PROTO).versions
    assert set(v) == {"torch", "torchvision", "lpips", "scipy", "numpy", "hogan"}
    assert v["torch"] == torch.__version__ and v["hogan"] == hogan.__version__
    assert v["numpy"] == np.__version__ and v["lpips"] == "0.1.4"


@pytest.mark.filterwarnings("ignore:.*(pretrained|weight enum).*:UserWarning")
def test_lpips_in_suite_uses_minus_one_to_one(monkeypatch):
    torch.manual_seed(0)
    net = lpips.LPIPS(net="alex", pretrained=True, pnet_rand=True, verbose=False).eval()
    monkeypatch.setattr(lpips_metric, "load_lpips", lambda device, **kwargs: net)
    pred, target, _ = _offset_batch(0, h=64, w=64)
    suite = MetricSuite(names=("lpips",), protocol=PROTO)
    suite.update(pred, target)
    values, _ = suite.compute()
    with torch.no_grad():
        expected = float(net(pred.float(), target.float(), normalize=False).mean())
    assert values["lpips"] == pytest.approx(expected, rel=1e-6)
    assert values["lpips"] > 0


class _ProjectionExtractor(nn.Module):
    """Stand-in feature network: a fixed random projection of 4x4-pooled images to 6 features.

    Small enough that the test's covariances are full rank and the expected FID is easy to compute.
    """

    feature_dim = 6

    def __init__(self):
        super().__init__()
        g = torch.Generator().manual_seed(5)
        self.proj = torch.randn(3 * 4 * 4, 6, generator=g, dtype=torch.float64)
        self.calls = 0

    def forward(self, images01):
        assert images01.min() >= 0 and images01.max() <= 1  # the suite hands FID [0, 1] images
        self.calls += images01.shape[0]
        return torch.nn.functional.adaptive_avg_pool2d(images01.double(), 4).flatten(1) @ self.proj


def _fid_batches(seed, n_batches=3, b=8):
    g = torch.Generator().manual_seed(seed)
    return [(torch.rand(b, 3, 16, 16, generator=g) * 2 - 1, torch.rand(b, 3, 16, 16, generator=g) ** 2 * 2 - 1)
            for _ in range(n_batches)]


def _expected_fid(extractor, batches):
    gen = torch.cat([extractor((p + 1) / 2) for p, _ in batches]).numpy()
    ref = torch.cat([extractor((t + 1) / 2) for _, t in batches]).numpy()
    return frechet_distance(gen.mean(0), np.cov(gen, rowvar=False), ref.mean(0), np.cov(ref, rowvar=False))


def test_fid_generated_against_targets(monkeypatch):
    extractor = _ProjectionExtractor()
    monkeypatch.setattr(fid_module, "load_fid_inception", lambda device: extractor)
    batches = _fid_batches(0)
    suite = MetricSuite(names=("fid",), protocol=PROTO)
    for p, t in batches:
        suite.update(p, t)
    values, unavailable = suite.compute()
    assert unavailable == {}
    assert values["fid"] == pytest.approx(_expected_fid(_ProjectionExtractor(), batches), rel=1e-9)
    assert values["fid"] > 0
    same = MetricSuite(names=("fid",), protocol=PROTO)
    for p, _ in batches:
        same.update(p, p)
    assert same.compute()[0]["fid"] == pytest.approx(0.0, abs=1e-8)


def test_fid_needs_two_images(monkeypatch):
    monkeypatch.setattr(fid_module, "load_fid_inception", lambda device: _ProjectionExtractor())
    suite = MetricSuite(names=("fid", "psnr"), protocol=PROTO)
    x = torch.rand(1, 3, 16, 16) * 2 - 1
    suite.update(x, x)
    values, unavailable = suite.compute()
    assert values["fid"] is None and "at least 2" in unavailable["fid"]


def test_fid_reference_cache(tmp_path, monkeypatch):
    extractor = _ProjectionExtractor()
    monkeypatch.setattr(fid_module, "load_fid_inception", lambda device: extractor)
    batches = _fid_batches(1)
    first = MetricSuite(names=("fid",), protocol=PROTO, stats_cache_dir=str(tmp_path))
    for p, t in batches:
        first.update(p, t)
    fid_first = first.compute()[0]["fid"]
    assert first.metrics["fid"].reference_from_cache is False
    assert extractor.calls == 48 and len(os.listdir(tmp_path)) == 1
    # same protocol: targets come from the cache and are never passed through the network
    extractor.calls = 0
    second = MetricSuite(names=("fid",), protocol=PROTO, stats_cache_dir=str(tmp_path))
    for p, _ in batches:
        second.update(p, torch.zeros_like(p))
    assert second.compute()[0]["fid"] == pytest.approx(fid_first, rel=1e-12)
    assert second.metrics["fid"].reference_from_cache is True and extractor.calls == 24
    # another protocol misses, uses the targets given, and writes its own file
    third = MetricSuite(names=("fid",), protocol=dict(PROTO, data_seed=1), stats_cache_dir=str(tmp_path))
    for p, _ in batches:
        third.update(p, torch.zeros_like(p))
    fid_third = third.compute()[0]["fid"]
    assert third.metrics["fid"].reference_from_cache is False and fid_third != pytest.approx(fid_first)
    assert len(os.listdir(tmp_path)) == 2
    # a run with a different image count than the cached reference is refused
    short = MetricSuite(names=("fid",), protocol=PROTO, stats_cache_dir=str(tmp_path))
    for p, _ in batches[:2]:
        short.update(p, p)
    values, unavailable = short.compute()
    assert values["fid"] is None and "24 images but 16" in unavailable["fid"]


def test_import_is_light():
    code = ("import sys, hogan.metrics; "
            "print(sorted(m for m in ('lpips', 'torchvision', 'hogan.metrics.fid', 'hogan.metrics.lpips_metric') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
