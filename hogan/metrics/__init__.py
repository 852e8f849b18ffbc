"""Evaluation metrics.

- :mod:`hogan.metrics.image` -- PSNR, SSIM, L1 and their masked variants (no weights needed).
- :mod:`hogan.metrics.fid` -- the pytorch-fid InceptionV3, Fréchet distance, cached statistics.
- :mod:`hogan.metrics.lpips_metric` -- AlexNet LPIPS through the ``lpips`` package.
- :mod:`hogan.metrics.suite` -- the metric registry and :class:`MetricSuite`.

Importing this package loads neither ``lpips`` nor torchvision and builds no network; ``fid`` and
``lpips_metric`` are imported when first used.
"""
from hogan.metrics.image import l1, psnr, ssim, ssim_map
from hogan.metrics.suite import (
    DEFAULT_METRICS,
    METRICS,
    Metric,
    MetricBatch,
    MetricContext,
    MetricSuite,
    MetricUnavailable,
    package_versions,
    register_metric,
)

__all__ = [
    "psnr", "ssim", "ssim_map", "l1",
    "DEFAULT_METRICS", "METRICS", "Metric", "MetricBatch", "MetricContext", "MetricSuite",
    "MetricUnavailable", "package_versions", "register_metric",
]
