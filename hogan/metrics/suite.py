"""Evaluation suite: metrics registered by name, fed batch by batch, reduced to one number each.

Registered metrics (``METRICS``):

- ``psnr``, ``ssim``, ``l1``: per-image values on ``[0, 1]`` images, averaged over images.
- ``psnr_fg``, ``ssim_fg``, ``l1_fg``: the same inside ``mask_fg`` (see :mod:`hogan.metrics.image`
  for the masked definitions), averaged over the images whose mask is not empty.
- ``lpips``: AlexNet LPIPS v0.1 on ``[-1, 1]`` images at their own resolution, averaged over images.
- ``fid``: Fréchet distance between the pool3 statistics of the generated and the target images,
  both through the same pytorch-fid InceptionV3.

The six weight-free metrics are plain functions ``(pred01, target01, mask_fg) -> (B,)`` registered
with :func:`register_per_image` (and listed in ``PER_IMAGE_METRICS``); ``lpips`` is a factory that
builds its network once, ``fid`` the one class with state beyond a running mean.

A metric whose pretrained weights are absent is reported as unavailable with the reason (file name
and folder), never computed from random weights. Networks are built only when a suite that needs
them is constructed.
"""
from __future__ import annotations

import abc
import importlib.metadata
import json
import os
from dataclasses import dataclass
from typing import Callable, Dict, Mapping, Optional, Sequence, Tuple

import torch

import hogan
from hogan.metrics.image import check_images, l1, psnr, ssim
from hogan.utils.weights import WeightsUnavailable

__all__ = [
    "METRICS", "PER_IMAGE_METRICS", "DEFAULT_METRICS", "register_metric", "register_per_image",
    "Metric", "MetricBatch", "MetricContext", "MetricUnavailable", "MetricSuite", "package_versions",
]

DEFAULT_METRICS = ("psnr", "ssim", "l1", "psnr_fg", "ssim_fg", "lpips", "fid")


class MetricUnavailable(RuntimeError):
    """A metric has no value for this run; the message says why."""


@dataclass(frozen=True)
class MetricContext:
    """What a metric is built with: the device, the protocol dict and the reference-statistics cache folder."""

    device: torch.device
    protocol: Mapping
    stats_cache_dir: Optional[str] = None


@dataclass(frozen=True)
class MetricBatch:
    """One batch in both value ranges, on the suite's device.

    ``pred``, ``target``: ``(B, 3, H, W)`` float in ``[-1, 1]``; ``pred01``, ``target01``: the same
    in ``[0, 1]``; ``mask_fg``: ``(B, 1, H, W)`` in ``{0, 1}`` or ``None``.
    """

    pred: torch.Tensor
    target: torch.Tensor
    pred01: torch.Tensor
    target01: torch.Tensor
    mask_fg: Optional[torch.Tensor]


class Metric(abc.ABC):
    """Interface of a registered metric: built from a :class:`MetricContext`, fed batches, reduced once.

    ``__init__`` may raise :class:`~hogan.utils.weights.WeightsUnavailable`; ``compute`` may raise
    :class:`MetricUnavailable`. ``needs_mask`` says whether ``update`` reads ``mask_fg``.
    """

    needs_mask = False

    def __init__(self, ctx: MetricContext):
        self.ctx = ctx

    @abc.abstractmethod
    def update(self, batch: MetricBatch) -> None:
        """Add one batch."""

    @abc.abstractmethod
    def compute(self) -> float:
        """The value over all batches so far."""


METRICS: Dict[str, Callable[[MetricContext], Metric]] = {}


def register_metric(name: str) -> Callable[[Callable], Callable]:
    """Decorator adding a metric factory to :data:`METRICS` under ``name``.

    The factory is a :class:`Metric` subclass or a function ``ctx -> Metric``; it is called once per
    :class:`MetricSuite` and may raise :class:`~hogan.utils.weights.WeightsUnavailable`. For a
    per-image mean use :func:`register_per_image` instead.
    """

    def deco(factory: Callable) -> Callable:
        if name in METRICS:
            raise ValueError(f"metric {name!r} is already registered")
        METRICS[name] = factory
        return factory

    return deco


PerImageFn = Callable[[torch.Tensor, torch.Tensor, Optional[torch.Tensor]], torch.Tensor]

#: Plain per-image metric functions by name: ``fn(pred01, target01, mask_fg) -> (B,)`` float64,
#: NaN where undefined (an empty mask). Each is also in :data:`METRICS` as a mean over images.
PER_IMAGE_METRICS: Dict[str, PerImageFn] = {}


class _PerImageMean(Metric):
    """Mean over images of a per-image function of the batch; NaN values (empty masks) are skipped.

    Args:
        ctx: the suite's context.
        per_image: ``MetricBatch -> (B,)`` float64 values, NaN where undefined.
        needs_mask: whether ``per_image`` reads ``batch.mask_fg``.
    """

    def __init__(self, ctx: MetricContext, per_image: Callable[[MetricBatch], torch.Tensor],
                 needs_mask: bool = False):
        super().__init__(ctx)
        self.per_image = per_image
        self.needs_mask = needs_mask
        self.total = 0.0
        self.count = 0

    def update(self, batch: MetricBatch) -> None:
        values = self.per_image(batch)
        keep = ~torch.isnan(values)
        self.total += float(values[keep].sum())
        self.count += int(keep.sum())

    def compute(self) -> float:
        if self.count == 0:
            reason = "no image had foreground pixels to evaluate" if self.needs_mask else "no images were evaluated"
            raise MetricUnavailable(reason)
        return self.total / self.count


def register_per_image(name: str, needs_mask: bool = False) -> Callable[[PerImageFn], PerImageFn]:
    """Function decorator: register ``fn(pred01, target01, mask_fg) -> (B,)`` under ``name``.

    The function gets the batch's ``[0, 1]`` images ``(B, 3, H, W)`` and ``mask_fg`` (``(B, 1, H,
    W)`` in ``{0, 1}``, or ``None``; the suite requires it when ``needs_mask``) and returns one
    float64 value per image, NaN where undefined. It is added to :data:`PER_IMAGE_METRICS` and, as
    the mean over images of its non-NaN values, to :data:`METRICS`. Returns ``fn`` unchanged.
    """

    def deco(fn: PerImageFn) -> PerImageFn:
        def build(ctx: MetricContext) -> Metric:
            return _PerImageMean(ctx, lambda b: fn(b.pred01, b.target01, b.mask_fg), needs_mask)

        register_metric(name)(build)
        PER_IMAGE_METRICS[name] = fn
        return fn

    return deco


@register_per_image("psnr")
def psnr_image(pred01: torch.Tensor, target01: torch.Tensor, mask_fg: Optional[torch.Tensor]) -> torch.Tensor:
    """Per-image PSNR (dB) on [0, 1] images; ``inf`` for an image reproduced exactly."""
    return psnr(pred01, target01)


@register_per_image("ssim")
def ssim_image(pred01: torch.Tensor, target01: torch.Tensor, mask_fg: Optional[torch.Tensor]) -> torch.Tensor:
    """Per-image SSIM on [0, 1] images."""
    return ssim(pred01, target01)


@register_per_image("l1")
def l1_image(pred01: torch.Tensor, target01: torch.Tensor, mask_fg: Optional[torch.Tensor]) -> torch.Tensor:
    """Per-image L1 error on [0, 1] images."""
    return l1(pred01, target01)


@register_per_image("psnr_fg", needs_mask=True)
def psnr_fg_image(pred01: torch.Tensor, target01: torch.Tensor, mask_fg: Optional[torch.Tensor]) -> torch.Tensor:
    """PSNR of the MSE inside ``mask_fg``; NaN for an empty mask."""
    return psnr(pred01, target01, mask=mask_fg)


@register_per_image("ssim_fg", needs_mask=True)
def ssim_fg_image(pred01: torch.Tensor, target01: torch.Tensor, mask_fg: Optional[torch.Tensor]) -> torch.Tensor:
    """SSIM averaged over the window centres inside ``mask_fg``; NaN without such centres."""
    return ssim(pred01, target01, mask=mask_fg)


@register_per_image("l1_fg", needs_mask=True)
def l1_fg_image(pred01: torch.Tensor, target01: torch.Tensor, mask_fg: Optional[torch.Tensor]) -> torch.Tensor:
    """L1 error inside ``mask_fg``; NaN for an empty mask."""
    return l1(pred01, target01, mask=mask_fg)


@register_metric("lpips")
def lpips_mean(ctx: MetricContext) -> Metric:
    """AlexNet LPIPS on the ``[-1, 1]`` images, averaged over images.

    Building it raises ``WeightsUnavailable`` without the backbone weights.
    """
    from hogan.metrics import lpips_metric

    distance = lpips_metric.lpips_distance
    net = lpips_metric.load_lpips(ctx.device, net="alex")
    return _PerImageMean(ctx, lambda b: distance(net, b.pred, b.target))


@register_metric("fid")
class FIDMetric(Metric):
    """FID of the generated images against the target images.

    Both sets go through the same network, at its ``feature_dim``; the generated and target
    statistics are accumulated in float64 (:class:`~hogan.metrics.fid.FeatureStats`).

    With ``ctx.stats_cache_dir`` set, the target statistics are read from (or, on a miss, written
    to) the cache file for ``ctx.protocol``; on a hit the target images are not passed through the
    network at all, so the protocol must identify the target set completely.
    """

    def __init__(self, ctx: MetricContext):
        super().__init__(ctx)
        from hogan.metrics import fid

        self._fid = fid
        self.net = fid.load_fid_inception(ctx.device)
        dim = self.net.feature_dim
        self.generated = fid.FeatureStats(dim)
        cached = (ctx.stats_cache_dir is not None
                  and os.path.isfile(fid.stats_cache_path(ctx.stats_cache_dir, ctx.protocol)))
        self.reference: Optional[fid.FeatureStats] = None if cached else fid.FeatureStats(dim)
        self.reference_from_cache: Optional[bool] = None

    def update(self, batch: MetricBatch) -> None:
        self.generated.update(self.net(batch.pred01))
        if self.reference is not None:
            self.reference.update(self.net(batch.target01))

    def _reference_stats(self):
        if self.reference is None:
            raise MetricUnavailable("the cached reference statistics disappeared during the run")
        if self.reference.n < 2:
            raise MetricUnavailable(f"FID needs at least 2 target images, got {self.reference.n}")
        return self.reference

    def compute(self) -> float:
        fid = self._fid
        if self.generated.n < 2:
            raise MetricUnavailable(f"FID needs at least 2 generated images, got {self.generated.n}")
        if self.ctx.stats_cache_dir is not None:
            mu2, sigma2, n2, hit = fid.cached_reference_stats(self.ctx.stats_cache_dir, self.ctx.protocol,
                                                              self._reference_stats)
            self.reference_from_cache = hit
            if n2 != self.generated.n:
                raise MetricUnavailable(f"cached reference statistics hold {n2} images but {self.generated.n} "
                                        f"were generated; the protocol does not describe this run")
        else:
            ref = self._reference_stats()
            mu2, sigma2 = ref.mean(), ref.cov()
            self.reference_from_cache = False
        return fid.frechet_distance(self.generated.mean(), self.generated.cov(), mu2, sigma2)


def package_versions() -> Dict[str, str]:
    """Versions of the packages the metric values depend on, for the results JSON."""
    out = {"torch": torch.__version__, "hogan": hogan.__version__}
    for pkg in ("torchvision", "lpips", "scipy", "numpy"):
        try:
            out[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


class MetricSuite:
    """Accumulate the named metrics over an evaluation run.

    Args:
        names: metric names from :data:`METRICS`.
        device: where metrics (and their networks) run.
        protocol: JSON-serialisable dict with a string ``"name"`` and every setting that fixes the
            evaluation (split, resolution, number of images, data seed...). If it has
            ``"num_images"``, :meth:`compute` checks that exactly that many images were fed.
        stats_cache_dir: folder for cached FID reference statistics, or ``None`` for no cache.

    Attributes:
        versions: package versions (:func:`package_versions`).
        num_images: images fed so far.
    """

    def __init__(self, names: Sequence[str] = DEFAULT_METRICS, device: torch.device | str = "cpu",
                 protocol: Optional[Mapping] = None, stats_cache_dir: Optional[str] = None):
        if not isinstance(protocol, Mapping) or not isinstance(protocol.get("name"), str) or not protocol["name"]:
            raise ValueError("protocol must be a dict with a non-empty string 'name'")
        try:
            json.dumps(protocol, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"protocol must contain only JSON values: {exc}") from exc
        unknown = [n for n in names if n not in METRICS]
        if unknown:
            raise ValueError(f"unknown metrics {unknown}; registered: {sorted(METRICS)}")
        if len(set(names)) != len(names):
            raise ValueError(f"metric names repeat: {list(names)}")
        self.names = tuple(names)
        self.device = torch.device(device)
        self.protocol = dict(protocol)
        self.versions = package_versions()
        self.num_images = 0
        ctx = MetricContext(self.device, self.protocol, stats_cache_dir)
        self._metrics: Dict[str, Metric] = {}
        self._unavailable: Dict[str, str] = {}
        for name in self.names:
            try:
                self._metrics[name] = METRICS[name](ctx)
            except WeightsUnavailable as exc:
                self._unavailable[name] = str(exc)

    @property
    def metrics(self) -> Dict[str, Metric]:
        """The metrics that could be built, by name."""
        return dict(self._metrics)

    def update(self, pred: torch.Tensor, target: torch.Tensor, mask_fg: Optional[torch.Tensor] = None) -> None:
        """Add a batch.

        Args:
            pred: generated images ``(B, 3, H, W)`` float in ``[-1, 1]``.
            target: ground-truth images, same shape and range.
            mask_fg: ``(B, 1, H, W)`` in ``{0, 1}``, required when a ``*_fg`` metric is in the suite.
        """
        check_images(pred, target, mask_fg, value_range=(-1.0, 1.0))
        if mask_fg is None and any(m.needs_mask for m in self._metrics.values()):
            raise ValueError("mask_fg is required by " + ", ".join(n for n, m in self._metrics.items() if m.needs_mask))
        pred = pred.to(self.device)
        target = target.to(self.device)
        mask_fg = None if mask_fg is None else mask_fg.to(self.device)
        # (x + 1) / 2 of a float in [-1, 1] stays in [0, 1] exactly (both steps are exact or monotone).
        batch = MetricBatch(pred, target, (pred + 1) / 2, (target + 1) / 2, mask_fg)
        with torch.no_grad():
            for metric in self._metrics.values():
                metric.update(batch)
        self.num_images += pred.shape[0]

    def compute(self) -> Tuple[Dict[str, Optional[float]], Dict[str, str]]:
        """Reduce the run.

        Returns:
            ``(metrics, unavailable)``: ``metrics`` maps every requested name to a float or ``None``;
            ``unavailable`` maps each name without a value to the reason.

        Raises:
            ValueError: the protocol's ``num_images`` differs from the number of images fed.
        """
        want = self.protocol.get("num_images")
        if want is not None and want != self.num_images:
            raise ValueError(f"protocol {self.protocol['name']!r} fixes num_images={want}, "
                             f"but {self.num_images} images were fed")
        values: Dict[str, Optional[float]] = {name: None for name in self.names}
        unavailable = dict(self._unavailable)
        for name, metric in self._metrics.items():
            try:
                values[name] = float(metric.compute())
            except MetricUnavailable as exc:
                unavailable[name] = str(exc)
        return values, unavailable
