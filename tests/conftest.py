"""Shared fixtures: an isolated dataset cache, so the suite never writes to ~/.cache/hogan."""
import os

import pytest
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY_CONFIG = os.path.join(ROOT, "configs", "synthetic_tiny.yaml")


@pytest.fixture(scope="session")
def synthetic_cache(tmp_path_factory):
    """``HOGAN_CACHE`` pointing at a session-wide temporary folder (generated datasets are shared)."""
    path = str(tmp_path_factory.mktemp("hogan_cache"))
    old = os.environ.get("HOGAN_CACHE")
    os.environ["HOGAN_CACHE"] = path
    yield path
    if old is None:
        os.environ.pop("HOGAN_CACHE", None)
    else:
        os.environ["HOGAN_CACHE"] = old


#: Devices every device-parametrised test runs on: the CPU, and CUDA when this machine has it.
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def snapshot_files(root):
    """``{relative path: bytes}`` of every file below ``root``: equal snapshots = nothing was changed."""
    out = {}
    for folder, _, names in os.walk(root):
        for name in names:
            path = os.path.join(folder, name)
            with open(path, "rb") as fh:
                out[os.path.relpath(path, root)] = fh.read()
    return out
