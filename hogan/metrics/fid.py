"""Fréchet Inception Distance with the standard pytorch-fid InceptionV3 (2048-d pool3 features).

The network is the TensorFlow FID Inception graph (``inception-2015-12-05``) ported to PyTorch and
published by pytorch-fid as ``pt_inception-2015-12-05-6726825d.pth``. Its Inception blocks are
pytorch-fid's own (:mod:`pytorch_fid.inception`, the ``pytorch-fid`` package): torchvision's
``Inception3`` with 1008 output classes and no auxiliary head, whose pooling branches follow the
TensorFlow graph (border-aware average pooling; 3x3 *max* pooling in ``Mixed_7c``). pytorch-fid's
own constructor downloads the weights from the internet; here the network is built without weights
and the file resolved by :func:`hogan.utils.weights.resolve_weights` is loaded strictly.

What this module adds is the evaluation protocol around that network: inputs ``(B, 3, H, W)`` in
``[0, 1]`` are checked, resized to 299x299 bilinearly (``align_corners=False``, no antialiasing)
and mapped to ``[-1, 1]``; features are the global average of ``Mixed_7c``; statistics are
accumulated in float64; the Fréchet distance; and reference statistics cached on disk under a hash
of the evaluation protocol. Without the weight file :class:`~hogan.utils.weights.WeightsUnavailable`
is raised and no FID is computed.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import re
from typing import Callable, Mapping, Optional, Tuple

import numpy as np
import scipy.linalg
import torch
import torch.nn.functional as F
from torchvision.models import inception as tv_inception

from hogan.utils.checks import check_tensor
from hogan.utils.io import atomic_write_bytes
from hogan.utils.weights import resolve_weights

__all__ = [
    "FID_WEIGHTS_FILE", "FID_FEATURE_DIM", "FID_INPUT_SIZE", "FID_EXTRACTOR_ID",
    "FIDInceptionV3",
    "fid_inception_from_state_dict", "load_fid_inception",
    "frechet_distance", "FeatureStats",
    "protocol_hash", "stats_cache_path", "save_stats", "load_stats", "cached_reference_stats",
]

FID_WEIGHTS_FILE = "pt_inception-2015-12-05-6726825d.pth"
FID_FEATURE_DIM = 2048
FID_INPUT_SIZE = 299
FID_NUM_CLASSES = 1008
# Part of every cache key: statistics from another network or preprocessing must never be reused.
FID_EXTRACTOR_ID = f"pytorch-fid-inception-v3/pool3/{FID_INPUT_SIZE}-bilinear/{FID_WEIGHTS_FILE}"


class FIDInceptionV3(tv_inception.Inception3):
    """The FID InceptionV3 feature extractor; parameters are randomly initialised until loaded.

    torchvision's ``Inception3`` (1008 classes, no ``AuxLogits``) with the Inception blocks that
    pytorch-fid patches to follow the TensorFlow graph (:mod:`pytorch_fid.inception`):
    ``FIDInceptionA`` (``Mixed_5b..5d``), ``FIDInceptionC`` (``Mixed_6b..6e``), ``FIDInceptionE_1``
    (``Mixed_7b``) and ``FIDInceptionE_2`` (``Mixed_7c``). This is the network
    ``pytorch_fid.inception.fid_inception_v3()`` builds, without its download: its state-dict keys
    are exactly those of the pytorch-fid weight file. Use :func:`load_fid_inception` to get a usable
    network. ``forward`` maps ``(B, 3, H, W)`` float in ``[0, 1]`` (any size) to
    ``(B, feature_dim)`` float32 pool3 features, ``feature_dim = 2048``.
    """

    feature_dim = FID_FEATURE_DIM

    def __init__(self):
        # Imported here so that a run without the weight file never needs the package.
        from pytorch_fid import inception as pf

        super().__init__(num_classes=FID_NUM_CLASSES, aux_logits=False, transform_input=False,
                         init_weights=False)
        self.Mixed_5b = pf.FIDInceptionA(192, pool_features=32)
        self.Mixed_5c = pf.FIDInceptionA(256, pool_features=64)
        self.Mixed_5d = pf.FIDInceptionA(288, pool_features=64)
        self.Mixed_6b = pf.FIDInceptionC(768, channels_7x7=128)
        self.Mixed_6c = pf.FIDInceptionC(768, channels_7x7=160)
        self.Mixed_6d = pf.FIDInceptionC(768, channels_7x7=160)
        self.Mixed_6e = pf.FIDInceptionC(768, channels_7x7=192)
        self.Mixed_7b = pf.FIDInceptionE_1(1280)
        self.Mixed_7c = pf.FIDInceptionE_2(2048)

    def forward(self, images: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        check_tensor(images, "images", (None, 3, None, None), dtype="float")
        lo, hi = float(images.min()), float(images.max())
        if lo < 0.0 or hi > 1.0:
            raise ValueError(f"FID images must have values in [0, 1], got range [{lo:.6g}, {hi:.6g}]")
        x = images.to(self.fc.weight.dtype)
        x = F.interpolate(x, size=(FID_INPUT_SIZE, FID_INPUT_SIZE), mode="bilinear", align_corners=False)
        x = 2.0 * x - 1.0
        x = self.Conv2d_1a_3x3(x)
        x = self.Conv2d_2a_3x3(x)
        x = self.Conv2d_2b_3x3(x)
        x = self.maxpool1(x)
        x = self.Conv2d_3b_1x1(x)
        x = self.Conv2d_4a_3x3(x)
        x = self.maxpool2(x)
        for block in (self.Mixed_5b, self.Mixed_5c, self.Mixed_5d, self.Mixed_6a, self.Mixed_6b,
                      self.Mixed_6c, self.Mixed_6d, self.Mixed_6e, self.Mixed_7a, self.Mixed_7b,
                      self.Mixed_7c):
            x = block(x)
        return self.avgpool(x).flatten(1)


def fid_inception_from_state_dict(state_dict: Mapping[str, torch.Tensor],
                                  device: torch.device | str = "cpu") -> FIDInceptionV3:
    """Build :class:`FIDInceptionV3` and load ``state_dict`` strictly (every key, every shape).

    Returns the network in eval mode, without gradients, on ``device``.

    Raises:
        RuntimeError: keys missing, unexpected or of the wrong shape (from ``load_state_dict``).
    """
    model = FIDInceptionV3()
    model.load_state_dict(state_dict, strict=True)
    model.eval().requires_grad_(False)
    return model.to(device)


def load_fid_inception(device: torch.device | str = "cpu",
                       allow_download: Optional[bool] = None) -> FIDInceptionV3:
    """The pytorch-fid InceptionV3 with its real weights, from the torch hub cache.

    Args:
        device: where to put the network.
        allow_download: passed to :func:`~hogan.utils.weights.resolve_weights`.

    Raises:
        WeightsUnavailable: ``pt_inception-2015-12-05-6726825d.pth`` is not in the hub cache; the
            message names the file and the folder to place it in.
    """
    path = resolve_weights(FID_WEIGHTS_FILE, allow_download=allow_download)
    state = torch.load(path, map_location="cpu", weights_only=True)
    return fid_inception_from_state_dict(state, device)


def frechet_distance(mu1: np.ndarray, sigma1: np.ndarray, mu2: np.ndarray, sigma2: np.ndarray,
                     eps: float = 1e-6) -> float:
    """Fréchet distance between Gaussians N(mu1, sigma1) and N(mu2, sigma2), in float64.

    ``||mu1 - mu2||^2 + Tr(sigma1 + sigma2 - 2 (sigma1 sigma2)^(1/2))``, with the matrix square root
    from ``scipy.linalg.sqrtm``. When that root is not finite (near-singular product, typical with
    fewer samples than feature dimensions), it is recomputed as ``((sigma1 + eps I)(sigma2 + eps I))^(1/2)``.
    A complex root from round-off is accepted if the imaginary part of its diagonal is below 1e-3
    and then dropped; a larger imaginary part raises. The result is not clamped: round-off can make
    the distance of nearly identical distributions slightly negative.

    Args:
        mu1, mu2: ``(D,)`` means.
        sigma1, sigma2: ``(D, D)`` symmetric positive semi-definite covariances.
        eps: diagonal offset used only when the plain square root fails.

    Returns:
        The distance as a Python float.
    """
    mu1 = np.atleast_1d(np.asarray(mu1, dtype=np.float64))
    mu2 = np.atleast_1d(np.asarray(mu2, dtype=np.float64))
    sigma1 = np.atleast_2d(np.asarray(sigma1, dtype=np.float64))
    sigma2 = np.atleast_2d(np.asarray(sigma2, dtype=np.float64))
    d = mu1.shape[0]
    if mu1.shape != (d,) or mu2.shape != (d,):
        raise ValueError(f"mu1 and mu2 must both have shape (D,), got {mu1.shape} and {mu2.shape}")
    if sigma1.shape != (d, d) or sigma2.shape != (d, d):
        raise ValueError(f"sigma1 and sigma2 must have shape ({d}, {d}), got {sigma1.shape} and {sigma2.shape}")
    for name, s in (("sigma1", sigma1), ("sigma2", sigma2)):
        if not np.isfinite(s).all():
            raise ValueError(f"{name} contains NaN or inf")
        if not np.allclose(s, s.T, rtol=1e-6, atol=1e-10 * max(1.0, float(np.abs(s).max()))):
            raise ValueError(f"{name} must be symmetric")
    diff = mu1 - mu2
    covmean = scipy.linalg.sqrtm(sigma1 @ sigma2)
    if not np.isfinite(covmean).all():
        offset = np.eye(d) * eps
        covmean = scipy.linalg.sqrtm((sigma1 + offset) @ (sigma2 + offset))
    if np.iscomplexobj(covmean):
        max_imag = float(np.max(np.abs(np.diagonal(covmean).imag)))
        if max_imag > 1e-3:
            raise ValueError(f"matrix square root has a large imaginary component ({max_imag:.3g})")
        covmean = covmean.real
    return float(diff @ diff + np.trace(sigma1) + np.trace(sigma2) - 2.0 * np.trace(covmean))


class FeatureStats:
    """Running mean and covariance of feature vectors, accumulated in float64.

    Keeps ``n``, ``sum x`` and ``sum x x^T`` on the device of the first batch, so the cost is one
    ``(D, D)`` float64 matrix whatever the number of samples.

    Args:
        dim: feature dimension ``D``.
    """

    def __init__(self, dim: int = FID_FEATURE_DIM):
        self.dim = dim
        self.n = 0
        self._sum: Optional[torch.Tensor] = None
        self._outer: Optional[torch.Tensor] = None

    def update(self, features: torch.Tensor) -> None:
        """Add ``(N, D)`` float features."""
        check_tensor(features, "features", (None, self.dim), dtype="float")
        f = features.detach().double()
        if self._sum is None:
            self._sum = torch.zeros(self.dim, dtype=torch.float64, device=f.device)
            self._outer = torch.zeros(self.dim, self.dim, dtype=torch.float64, device=f.device)
        f = f.to(self._sum.device)
        self._sum += f.sum(dim=0)
        self._outer += f.T @ f
        self.n += f.shape[0]

    def mean(self) -> np.ndarray:
        """``(D,)`` float64 mean; needs at least one sample."""
        if self.n < 1:
            raise ValueError("no features accumulated")
        return (self._sum / self.n).cpu().numpy()

    def cov(self) -> np.ndarray:
        """``(D, D)`` float64 unbiased covariance (divides by ``n - 1``, like ``np.cov``); needs ``n >= 2``."""
        if self.n < 2:
            raise ValueError(f"covariance needs at least 2 samples, got {self.n}")
        mu = self._sum / self.n
        c = (self._outer - self.n * torch.outer(mu, mu)) / (self.n - 1)
        c = 0.5 * (c + c.T)  # exact symmetry; matmul round-off can break it slightly
        return c.cpu().numpy()


def _canonical_protocol(protocol: Mapping) -> str:
    if not isinstance(protocol, Mapping):
        raise TypeError(f"protocol must be a dict, got {type(protocol).__name__}")
    if not isinstance(protocol.get("name"), str) or not protocol["name"]:
        raise ValueError(f"protocol must have a non-empty string 'name', got keys {sorted(protocol)}")
    try:
        return json.dumps({"protocol": protocol, "extractor": FID_EXTRACTOR_ID}, sort_keys=True,
                          separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"protocol must contain only JSON values (str, number, bool, None, list, dict): {exc}") from exc


def protocol_hash(protocol: Mapping) -> str:
    """16 hex digits of SHA-256 over the canonical JSON of ``protocol`` and :data:`FID_EXTRACTOR_ID`.

    ``protocol`` is a JSON-serialisable dict with a string ``"name"``, and should hold every setting
    that changes the reference images (split, resolution, number of images, data seed, ...).
    Key order does not matter.
    """
    return hashlib.sha256(_canonical_protocol(protocol).encode("utf-8")).hexdigest()[:16]


def stats_cache_path(cache_dir: str, protocol: Mapping) -> str:
    """``<cache_dir>/fid_stats_<name>_<protocol_hash>.npz`` (name reduced to file-safe characters)."""
    digest = protocol_hash(protocol)  # validates the protocol first
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "-", protocol["name"])
    return os.path.join(cache_dir, f"fid_stats_{safe}_{digest}.npz")


def save_stats(path: str, mu: np.ndarray, sigma: np.ndarray, n: int, protocol: Mapping) -> None:
    """Write ``mu (D,)``, ``sigma (D, D)`` float64, the sample count and the protocol atomically."""
    buf = io.BytesIO()
    np.savez(buf, mu=np.asarray(mu, dtype=np.float64), sigma=np.asarray(sigma, dtype=np.float64),
             n=np.int64(n), key=np.array(_canonical_protocol(protocol)))
    atomic_write_bytes(path, buf.getvalue())


def load_stats(path: str, protocol: Mapping) -> Tuple[np.ndarray, np.ndarray, int]:
    """Read statistics written by :func:`save_stats`, checking they were made for ``protocol``.

    Returns:
        ``(mu (D,), sigma (D, D), n)``.

    Raises:
        ValueError: the file's stored protocol differs from ``protocol``.
    """
    with np.load(path, allow_pickle=False) as z:
        stored = str(z["key"])
        if stored != _canonical_protocol(protocol):
            raise ValueError(f"{path} holds statistics for another protocol: {stored}")
        return z["mu"].copy(), z["sigma"].copy(), int(z["n"])


def cached_reference_stats(
    cache_dir: str,
    protocol: Mapping,
    compute: Callable[[], FeatureStats],
) -> Tuple[np.ndarray, np.ndarray, int, bool]:
    """Reference statistics for ``protocol``: from the cache if present, else ``compute()`` and store.

    Args:
        cache_dir: folder of the cache files (created when needed).
        protocol: see :func:`protocol_hash`.
        compute: returns a :class:`FeatureStats` over the reference images; called only on a miss.

    Returns:
        ``(mu (D,), sigma (D, D), n, hit)`` with ``hit`` true when read from the cache.
    """
    path = stats_cache_path(cache_dir, protocol)
    if os.path.isfile(path):
        mu, sigma, n = load_stats(path, protocol)
        return mu, sigma, n, True
    stats = compute()
    mu, sigma = stats.mean(), stats.cov()
    save_stats(path, mu, sigma, stats.n, protocol)
    return mu, sigma, stats.n, False
