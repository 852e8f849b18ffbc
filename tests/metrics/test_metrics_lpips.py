"""LPIPS plumbing with a random AlexNet backbone (its numbers mean nothing) and the weight checks."""
import os

import lpips
import pytest
import torch
from torchvision.models import alexnet

from hogan.metrics import lpips_metric
from hogan.metrics.lpips_metric import LPIPS_BACKBONE_FILES, _check_linear_layers, load_lpips, lpips_distance
from hogan.utils.weights import WeightsUnavailable

# lpips 0.1.4 passes torchvision's deprecated ``pretrained=``; the tests build random backbones with it
pytestmark = pytest.mark.filterwarnings("ignore:.*(pretrained|weight enum).*:UserWarning")


@pytest.fixture(scope="module")
def random_lpips():
    """Random backbone, the wheel's v0.1 linear layers (non-negative, so distances are >= 0)."""
    torch.manual_seed(0)
    return lpips.LPIPS(net="alex", pretrained=True, pnet_rand=True, verbose=False).eval()


def _images(seed, b=3, h=64, w=48):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, 3, h, w, generator=g) * 2 - 1


def test_identical_zero_different_positive(random_lpips):
    x, y = _images(0), _images(1)
    same = lpips_distance(random_lpips, x, x)
    assert same.shape == (3,) and same.dtype == torch.float64
    assert (same.abs() < 1e-12).all()
    d = lpips_distance(random_lpips, x, y)
    assert d.shape == (3,) and (d > 0).all()
    torch.testing.assert_close(lpips_distance(random_lpips, y, x), d, rtol=1e-5, atol=1e-7)
    # per image: the batch does not mix images
    torch.testing.assert_close(lpips_distance(random_lpips, x[1:2], y[1:2]), d[1:2], rtol=1e-5, atol=1e-7)
    # inputs reach the network unchanged (LPIPS itself maps [-1, 1] to its ImageNet scaling)
    direct = random_lpips(x, y, normalize=False).reshape(3).double()
    torch.testing.assert_close(d, direct)


def test_input_range_is_minus_one_to_one(random_lpips):
    x = _images(0)
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        lpips_distance(random_lpips, x * 1.5, x)
    with pytest.raises(ValueError, match="shape"):
        lpips_distance(random_lpips, x, x[:, :, :32])


def test_linear_layer_check(random_lpips):
    _check_linear_layers(random_lpips, "alex")
    unloaded = lpips.LPIPS(net="alex", pretrained=False, pnet_rand=True, verbose=False)
    with pytest.raises(RuntimeError, match="not loaded"):
        _check_linear_layers(unloaded, "alex")


def test_missing_backbone_is_unavailable_before_construction(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    monkeypatch.delenv("HOGAN_ALLOW_DOWNLOAD", raising=False)

    def no_construction(*args, **kwargs):
        raise AssertionError("lpips.LPIPS must not be built when the backbone weights are missing")

    monkeypatch.setattr(lpips, "LPIPS", no_construction)
    with pytest.raises(WeightsUnavailable) as info:
        load_lpips()
    msg = str(info.value)
    assert "alexnet-owt-7be5be79.pth" in msg
    assert os.path.join(str(tmp_path), "hub", "checkpoints") in msg


def test_load_path_with_cached_backbone(tmp_path, monkeypatch):
    # A stand-in AlexNet checkpoint made of zero-stride tensors (a few kB on disk), so the real
    # path runs: file check, torchvision's hub-cache load, the wheel's linear layers.
    reference = alexnet(weights=None).state_dict()
    fake = {k: torch.full((1,), 0.01 * (i + 1)).expand(v.shape) for i, (k, v) in enumerate(reference.items())}
    folder = tmp_path / "hub" / "checkpoints"
    folder.mkdir(parents=True)
    torch.save(fake, folder / LPIPS_BACKBONE_FILES["alex"])
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    monkeypatch.delenv("HOGAN_ALLOW_DOWNLOAD", raising=False)
    model = load_lpips("cpu")
    assert not model.training and not any(p.requires_grad for p in model.parameters())
    conv1 = model.net.slice1[0].weight
    assert torch.equal(conv1, fake["features.0.weight"].contiguous())
    _check_linear_layers(model, "alex")


def test_unknown_backbone():
    with pytest.raises(ValueError, match="alex"):
        lpips_metric.load_lpips(net="resnet")
