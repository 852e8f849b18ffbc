"""Evaluation metrics.

- :mod:`hogan.metrics.image` -- PSNR, SSIM, L1 and their masked variants (no weights needed).
- :mod:`hogan.metrics.fid` -- the pytorch-fid InceptionV3, Fréchet distance, cached statistics.
- :mod:`hogan.metrics.lpips_metric` -- AlexNet LPIPS through the ``lpips`` package.
- :mod:`hogan.metrics.suite` -- the metric registry (per-image functions, LPIPS, FID) and
  :class:`MetricSuite`.
- :mod:`hogan.metrics.regions` -- error by image region, period-2 (checkerboard) energy.
- :mod:`hogan.metrics.evaluate` -- the evaluation loop over test pairs that writes ``metrics.json``
  (the generation is passed in, so this layer needs neither the pipeline nor the inference code).

Importing this package loads neither ``lpips`` nor torchvision and builds no network; ``fid`` and
``lpips_metric`` are imported when first used, ``regions`` and ``evaluate`` when imported by name.
"""
from hogan.metrics.image import l1, psnr, ssim, ssim_map
from hogan.metrics.suite import (
    DEFAULT_METRICS,
    METRICS,
    PER_IMAGE_METRICS,
    Metric,
    MetricBatch,
    MetricContext,
    MetricSuite,
    MetricUnavailable,
    package_versions,
    register_metric,
    register_per_image,
)

__all__ = [
    "psnr", "ssim", "ssim_map", "l1",
    "DEFAULT_METRICS", "METRICS", "PER_IMAGE_METRICS", "Metric", "MetricBatch", "MetricContext",
    "MetricSuite", "MetricUnavailable", "package_versions", "register_metric", "register_per_image",
]
