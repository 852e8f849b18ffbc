"""Resolve pretrained weight files the way torch hub does, and say clearly when they are absent.

torch looks for ``$TORCH_HOME/hub/checkpoints/<file>`` (``~/.cache/torch/hub/checkpoints`` when
``TORCH_HOME`` is unset). A file there loads without network. When it is missing we try the
download only if asked (it fails fast offline, but can hang on some networks), and otherwise
raise :class:`WeightsUnavailable` naming the file and the folder to put it in.
"""
from __future__ import annotations

import os
from typing import Optional

import torch

__all__ = ["WeightsUnavailable", "hub_checkpoint_dir", "hub_checkpoint_path", "resolve_weights"]

# Known files: name -> download URL (used only when a download is allowed).
KNOWN_WEIGHTS = {
    "vgg19-dcbb9e9d.pth": "https://download.pytorch.org/models/vgg19-dcbb9e9d.pth",
    "alexnet-owt-7be5be79.pth": "https://download.pytorch.org/models/alexnet-owt-7be5be79.pth",
    "vgg16-397923af.pth": "https://download.pytorch.org/models/vgg16-397923af.pth",
    "pt_inception-2015-12-05-6726825d.pth":
        "https://github.com/mseitzer/pytorch-fid/releases/download/fid_weights/pt_inception-2015-12-05-6726825d.pth",
}


class WeightsUnavailable(RuntimeError):
    """A pretrained weight file is not in the torch hub cache and could not be downloaded."""

    def __init__(self, filename: str, folder: str, detail: str = ""):
        self.filename = filename
        self.folder = folder
        msg = f"pretrained weights '{filename}' not found in {folder}"
        if detail:
            msg += f" ({detail})"
        msg += "; place the file there (or set TORCH_HOME) to enable it"
        super().__init__(msg)


def hub_checkpoint_dir() -> str:
    """The folder torch hub reads checkpoints from: ``$TORCH_HOME/hub/checkpoints``."""
    return os.path.join(torch.hub.get_dir(), "checkpoints")


def hub_checkpoint_path(filename: str) -> str:
    """Full path where torch hub expects ``filename``."""
    return os.path.join(hub_checkpoint_dir(), filename)


def resolve_weights(filename: str, allow_download: Optional[bool] = None, url: Optional[str] = None) -> str:
    """Return the local path of a pretrained weight file, downloading it only if allowed.

    Args:
        filename: the checkpoint's file name, e.g. ``"vgg19-dcbb9e9d.pth"``.
        allow_download: try to download when missing. ``None`` reads the environment variable
            ``HOGAN_ALLOW_DOWNLOAD`` (``"1"`` allows; default: do not download).
        url: download URL; defaults to the known URL for ``filename``.

    Raises:
        WeightsUnavailable: the file is not cached and was not (or could not be) downloaded.
    """
    path = hub_checkpoint_path(filename)
    if os.path.isfile(path):
        return path
    if allow_download is None:
        allow_download = os.environ.get("HOGAN_ALLOW_DOWNLOAD", "0") == "1"
    if not allow_download:
        raise WeightsUnavailable(filename, hub_checkpoint_dir(), "downloads disabled; set HOGAN_ALLOW_DOWNLOAD=1 to try")
    url = url or KNOWN_WEIGHTS.get(filename)
    if url is None:
        raise WeightsUnavailable(filename, hub_checkpoint_dir(), "no download URL known")
    try:
        torch.hub.download_url_to_file(url, path, progress=True)
    except Exception as exc:  # network errors come in many types; report the cause
        raise WeightsUnavailable(filename, hub_checkpoint_dir(), f"download failed: {exc}") from exc
    return path
