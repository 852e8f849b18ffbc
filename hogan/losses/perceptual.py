"""Perceptual loss on the generated target (paper Eq. 9), with a fallback that needs no weights.

Backends:

- ``vgg19``: frozen VGG-19 (torchvision's ImageNet weights, file ``vgg19-dcbb9e9d.pth`` from the
  torch hub cache through :func:`hogan.utils.weights.resolve_weights`). Features after relu1_1,
  relu2_1, relu3_1, relu4_1 and relu5_1, L1 distances weighted 1/32, 1/16, 1/8, 1/4, 1 and
  summed. Images are mapped from [-1, 1] to ImageNet normalisation first (the official code
  feeds [-1, 1] directly; we do not copy that).
- ``dfeat``: discriminator feature matching (pix2pixHD style): mean over the discriminator's
  hidden layers of the L1 distance between its activations on the real and the generated image.
- ``auto``: ``vgg19`` when the weights resolve, else ``dfeat`` with one warning naming the file
  and the folder to put it in.

Requesting ``vgg19`` when the file is absent raises :class:`~hogan.utils.weights.WeightsUnavailable`.
"""
from __future__ import annotations

import warnings
from typing import Dict, List, Optional, Sequence, Tuple

import torch
import torch.nn as nn

from hogan.utils.checks import check_tensor
from hogan.utils.weights import WeightsUnavailable, resolve_weights

__all__ = ["PERCEPTUAL_BACKENDS", "VGG19_FILE", "VGG19_LAYER_WEIGHTS", "PerceptualFallbackWarning",
           "vgg19_feature_layers", "vgg19_state_dict_shapes", "load_vgg19_features", "VGG19Features",
           "PerceptualLoss", "feature_matching_loss"]

PERCEPTUAL_BACKENDS = ("auto", "vgg19", "dfeat")
VGG19_FILE = "vgg19-dcbb9e9d.pth"
# torchvision's VGG-19 ("E") layout; ints are 3x3 conv widths, "M" a 2x2 max pool.
_VGG19_CFG = (64, 64, "M", 128, 128, "M", 256, 256, 256, 256, "M", 512, 512, 512, 512, "M",
              512, 512, 512, 512, "M")
# ``features`` index ranges ending at relu1_1, relu2_1, relu3_1, relu4_1, relu5_1.
_VGG19_SLICES = ((0, 2), (2, 7), (7, 12), (12, 21), (21, 30))
VGG19_LAYER_WEIGHTS = (1.0 / 32, 1.0 / 16, 1.0 / 8, 1.0 / 4, 1.0)
_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


class PerceptualFallbackWarning(UserWarning):
    """``auto`` perceptual loss fell back to discriminator feature matching (VGG-19 weights absent)."""


def vgg19_feature_layers(num_layers: Optional[int] = None) -> nn.Sequential:
    """torchvision's VGG-19 ``features`` (same indices, so its state-dict keys match), truncated."""
    layers: List[nn.Module] = []
    cin = 3
    for v in _VGG19_CFG:
        if v == "M":
            layers.append(nn.MaxPool2d(2, 2))
        else:
            layers += [nn.Conv2d(cin, v, 3, padding=1), nn.ReLU(inplace=False)]
            cin = v
    return nn.Sequential(*layers[:num_layers])


def vgg19_state_dict_shapes() -> Dict[str, Tuple[int, ...]]:
    """Key -> shape of torchvision's full ``vgg19()`` state dict (features and classifier)."""
    shapes: Dict[str, Tuple[int, ...]] = {}
    cin, idx = 3, 0
    for v in _VGG19_CFG:
        if v == "M":
            idx += 1
            continue
        shapes[f"features.{idx}.weight"] = (v, cin, 3, 3)
        shapes[f"features.{idx}.bias"] = (v,)
        cin, idx = v, idx + 2
    for i, (o, n) in zip((0, 3, 6), ((4096, 512 * 7 * 7), (4096, 4096), (1000, 4096))):
        shapes[f"classifier.{i}.weight"] = (o, n)
        shapes[f"classifier.{i}.bias"] = (o,)
    return shapes


def load_vgg19_features(path: str) -> nn.Sequential:
    """Load the first 30 ``features`` layers of a torchvision VGG-19 checkpoint, strictly.

    Every key the truncated network needs must be present with the right shape, and every key in
    the file must be a VGG-19 key (the classifier and conv5_2..5_4 are allowed and ignored), so
    a checkpoint of another network fails loudly instead of loading partially.
    """
    state = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(state, dict):
        raise ValueError(f"{path}: expected a state dict, got {type(state).__name__}")
    known = vgg19_state_dict_shapes()
    unknown = sorted(set(state) - set(known))
    if unknown:
        raise ValueError(f"{path} is not a torchvision VGG-19 state dict: unexpected keys {unknown[:5]}")
    net = vgg19_feature_layers(_VGG19_SLICES[-1][1])
    wanted = {k: state.get("features." + k) for k in net.state_dict()}
    missing = sorted("features." + k for k, v in wanted.items() if v is None)
    if missing:
        raise ValueError(f"{path} lacks VGG-19 keys {missing[:5]}")
    net.load_state_dict(wanted, strict=True)
    return net


class VGG19Features(nn.Module):
    """Frozen VGG-19 feature extractor.

    Forward: ``(B, 3, H, W)`` images in [-1, 1] -> list of 5 feature maps (relu1_1 .. relu5_1).
    ``train()`` does not unfreeze it (no parameter requires grad; the layers have no train mode).
    """

    def __init__(self, weights_path: str):
        super().__init__()
        net = load_vgg19_features(weights_path)
        self.slices = nn.ModuleList(net[a:b] for a, b in _VGG19_SLICES)
        self.register_buffer("mean", torch.tensor(_IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.requires_grad_(False)
        self.eval()

    def forward(self, x: torch.Tensor) -> List[torch.Tensor]:
        check_tensor(x, "image", (None, 3, None, None), "float")
        x = ((x + 1) * 0.5 - self.mean.to(x.dtype)) / self.std.to(x.dtype)
        out = []
        for s in self.slices:
            x = s(x)
            out.append(x)
        return out


def feature_matching_loss(fake_features: Sequence[torch.Tensor],
                          real_features: Sequence[torch.Tensor],
                          weights: Optional[Sequence[float]] = None) -> torch.Tensor:
    """``sum_i w_i * mean|f_i(fake) - f_i(real)|`` with real features detached; default ``w_i = 1/L``."""
    if len(fake_features) != len(real_features) or not fake_features:
        raise ValueError(f"need equally many (>0) fake and real feature maps, got {len(fake_features)} "
                         f"and {len(real_features)}")
    if weights is None:
        weights = [1.0 / len(fake_features)] * len(fake_features)
    if len(weights) != len(fake_features):
        raise ValueError(f"{len(weights)} weights for {len(fake_features)} feature maps")
    total = 0.0
    for w, f, r in zip(weights, fake_features, real_features):
        if f.shape != r.shape:
            raise ValueError(f"feature shapes differ: {tuple(f.shape)} vs {tuple(r.shape)}")
        total = total + w * (f.float() - r.detach().float()).abs().mean()
    return total


class PerceptualLoss(nn.Module):
    """Perceptual L1 between a generated and a real image; see the module docs for the backends.

    Args:
        backend: ``"auto"``, ``"vgg19"`` or ``"dfeat"``; ``self.backend`` is the resolved one.
        allow_download: passed to :func:`resolve_weights` (None: env ``HOGAN_ALLOW_DOWNLOAD``).

    Forward:
        fake, real: ``(B, 3, H, W)`` in [-1, 1] (gradients flow into ``fake`` only).
        fake_features, real_features: the discriminator's hidden activations on the two images;
        required by ``dfeat`` (``PatchDiscriminator(..., return_features=True)``), ignored by vgg19.
        Returns a scalar.

    Raises:
        WeightsUnavailable: ``backend="vgg19"`` and ``vgg19-dcbb9e9d.pth`` cannot be resolved.
    """

    def __init__(self, backend: str = "auto", allow_download: Optional[bool] = None):
        super().__init__()
        if backend not in PERCEPTUAL_BACKENDS:
            raise ValueError(f"perceptual backend must be one of {PERCEPTUAL_BACKENDS}, got {backend!r}")
        self.requested = backend
        self.vgg: Optional[VGG19Features] = None
        if backend == "dfeat":
            self.backend = "dfeat"
            return
        try:
            path = resolve_weights(VGG19_FILE, allow_download=allow_download)
        except WeightsUnavailable as exc:
            if backend == "vgg19":
                raise WeightsUnavailable(
                    exc.filename, exc.folder,
                    "perceptual backend 'vgg19' was requested; use 'auto' or 'dfeat' to train without it") from exc
            warnings.warn(
                f"perceptual loss 'auto': VGG-19 weights '{exc.filename}' not found in {exc.folder}; using "
                f"discriminator feature matching ('dfeat') instead. Put the file in that folder to use VGG-19.",
                PerceptualFallbackWarning, stacklevel=2)
            self.backend = "dfeat"
            return
        self.backend = "vgg19"
        self.vgg = VGG19Features(path)

    @property
    def needs_discriminator_features(self) -> bool:
        return self.backend == "dfeat"

    def forward(self, fake: torch.Tensor, real: torch.Tensor,
                fake_features: Optional[Sequence[torch.Tensor]] = None,
                real_features: Optional[Sequence[torch.Tensor]] = None) -> torch.Tensor:
        dims = check_tensor(fake, "fake", ("B", 3, "H", "W"), "float")
        check_tensor(real, "real", ("B", 3, "H", "W"), "float", dims)
        if self.backend == "dfeat":
            if fake_features is None or real_features is None:
                raise ValueError("perceptual backend 'dfeat' needs the discriminator features of the fake and "
                                 "real images (PatchDiscriminator(..., return_features=True))")
            return feature_matching_loss(fake_features, real_features)
        with torch.no_grad():
            real_feats = self.vgg(real)
        return feature_matching_loss(self.vgg(fake), real_feats, VGG19_LAYER_WEIGHTS)
