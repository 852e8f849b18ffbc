"""LPIPS (Zhang et al. 2018) through the ``lpips`` package, v0.1 linear layers, AlexNet backbone.

Images go in at the data set's resolution, in ``[-1, 1]``, exactly as ``lpips`` expects them: no
resize to 299 and no ImageNet normalisation beforehand. The official HOGAN evaluation code did
both, so the LPIPS values it reports are not comparable to these.

The backbone's ImageNet weights (torchvision's ``alexnet-owt-7be5be79.pth``) must already be in the
torch hub cache: :func:`load_lpips` checks for the file *before* constructing ``lpips.LPIPS``, which
would otherwise try to download it. ``lpips`` is imported only when a network is built.
"""
from __future__ import annotations

import os
import re
import warnings
from typing import Optional

import torch
from torch import nn

from hogan.metrics.image import check_images
from hogan.utils.weights import resolve_weights

__all__ = ["LPIPS_BACKBONE_FILES", "load_lpips", "lpips_distance"]

# Backbone name in ``lpips`` -> torchvision checkpoint it loads through torch hub.
LPIPS_BACKBONE_FILES = {
    "alex": "alexnet-owt-7be5be79.pth",
    "vgg": "vgg16-397923af.pth",
}


def _check_linear_layers(model: nn.Module, net: str) -> None:
    """Fail unless every linear-layer weight of ``model`` equals the one shipped in the wheel.

    ``lpips.LPIPS`` loads those weights with ``strict=False``, which would silently leave random
    layers behind if the key names ever drifted.
    """
    import lpips

    path = os.path.join(os.path.dirname(lpips.__file__), "weights", "v0.1", f"{net}.pth")
    shipped = torch.load(path, map_location="cpu", weights_only=True)
    # ``lins.<i>`` is a ModuleList view of the same ``lin<i>`` modules; the file names only the latter.
    own = {k: v for k, v in model.state_dict().items() if re.match(r"lin\d+\.", k)}
    if set(own) != set(shipped):
        raise RuntimeError(f"LPIPS linear layers do not match {path}: model has {sorted(own)}, "
                           f"file has {sorted(shipped)}")
    for k, v in shipped.items():
        if not torch.equal(own[k].cpu(), v):
            raise RuntimeError(f"LPIPS linear layer {k} was not loaded from {path}")


def load_lpips(device: torch.device | str = "cpu", net: str = "alex",
               allow_download: Optional[bool] = None) -> nn.Module:
    """``lpips.LPIPS`` with pretrained backbone and v0.1 linear layers, eval mode, no gradients.

    Args:
        device: where to put the network.
        net: backbone, ``"alex"`` (the standard choice) or ``"vgg"``.
        allow_download: passed to :func:`~hogan.utils.weights.resolve_weights`.

    Raises:
        WeightsUnavailable: the backbone checkpoint is not in the torch hub cache; the message
            names the file and the folder to place it in.
        RuntimeError: the linear layers did not load.
    """
    if net not in LPIPS_BACKBONE_FILES:
        raise ValueError(f"net must be one of {sorted(LPIPS_BACKBONE_FILES)}, got {net!r}")
    resolve_weights(LPIPS_BACKBONE_FILES[net], allow_download=allow_download)
    import lpips

    with warnings.catch_warnings():
        # lpips 0.1.4 still passes torchvision's deprecated ``pretrained=True``; the result is the same.
        warnings.filterwarnings("ignore", category=UserWarning, module=r"torchvision\..*")
        model = lpips.LPIPS(net=net, version="0.1", pretrained=True, pnet_rand=False, verbose=False)
    _check_linear_layers(model, net)
    return model.eval().requires_grad_(False).to(device)


def lpips_distance(model: nn.Module, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-image LPIPS distance, spatially averaged.

    Args:
        model: an ``lpips.LPIPS`` network (from :func:`load_lpips` for reported numbers).
        pred, target: ``(B, 3, H, W)`` float in ``[-1, 1]`` at the native resolution.

    Returns:
        ``(B,)`` float64, >= 0 for the real weights, 0 for identical images.
    """
    check_images(pred, target, value_range=(-1.0, 1.0))
    param = next(model.parameters())
    with torch.no_grad():
        d = model(pred.to(param), target.to(param), normalize=False)
    return d.reshape(pred.shape[0]).double()
