"""Perceptual loss backends: fallback and errors without weights, strict VGG-19 load, values."""
import warnings

import pytest
import torch
import torchvision

from hogan.losses import (
    VGG19_FILE,
    VGG19_LAYER_WEIGHTS,
    PerceptualFallbackWarning,
    PerceptualLoss,
    VGG19Features,
    load_vgg19_features,
    vgg19_state_dict_shapes,
)
from hogan.utils.weights import WeightsUnavailable

TAPS = (1, 6, 11, 20, 29)  # torchvision features indices of relu1_1 .. relu5_1


@pytest.fixture
def empty_home(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    monkeypatch.delenv("HOGAN_ALLOW_DOWNLOAD", raising=False)
    return tmp_path


@pytest.fixture(scope="module")
def vgg_file(tmp_path_factory):
    """A random VGG-19 ``features`` state dict (layers up to conv5_1) under the real file name."""
    home = tmp_path_factory.mktemp("torch_home")
    with torch.device("meta"):
        ref = torchvision.models.vgg19()
    g = torch.Generator().manual_seed(0)
    state = {}
    for key, value in ref.state_dict().items():
        if key.startswith("features.") and int(key.split(".")[1]) < 30:
            if key.endswith("weight"):
                fan_in = value.shape[1] * value.shape[2] * value.shape[3]
                state[key] = torch.randn(value.shape, generator=g) * (2.0 / fan_in) ** 0.5
            else:
                state[key] = torch.randn(value.shape, generator=g) * 0.01
    folder = home / "hub" / "checkpoints"
    folder.mkdir(parents=True)
    torch.save(state, folder / VGG19_FILE)
    return home, state


def _torchvision_taps(state, x):
    """relu1_1 .. relu5_1 of torchvision's VGG-19 on ImageNet-normalised ``x`` in [0, 1]."""
    with torch.device("meta"):
        features = torchvision.models.vgg19().features[:30]
    features = features.to_empty(device="cpu")
    features.load_state_dict({k[len("features."):]: v for k, v in state.items()}, strict=True)
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    h, out = (x - mean) / std, []
    for i, layer in enumerate(features):
        h = layer(h)
        if i in TAPS:
            out.append(h.clone())
    return out


def test_state_dict_layout_matches_torchvision():
    with torch.device("meta"):
        ref = torchvision.models.vgg19().state_dict()
    assert vgg19_state_dict_shapes() == {k: tuple(v.shape) for k, v in ref.items()}


def test_auto_falls_back_to_dfeat_with_one_warning(empty_home):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        loss = PerceptualLoss("auto")
    ours = [w for w in caught if issubclass(w.category, PerceptualFallbackWarning)]
    assert len(ours) == 1 and len(caught) == 1
    message = str(ours[0].message)
    assert VGG19_FILE in message and str(empty_home / "hub" / "checkpoints") in message
    assert loss.backend == "dfeat" and loss.needs_discriminator_features


def test_vgg19_requested_but_absent_raises(empty_home):
    with pytest.raises(WeightsUnavailable, match=VGG19_FILE) as info:
        PerceptualLoss("vgg19")
    assert str(empty_home / "hub" / "checkpoints") in str(info.value)
    assert "'vgg19' was requested" in str(info.value)


def test_vgg19_loads_strictly_and_matches_torchvision(vgg_file, monkeypatch):
    home, state = vgg_file
    monkeypatch.setenv("TORCH_HOME", str(home))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no fallback warning when the weights are there
        auto = PerceptualLoss("auto")
    assert auto.backend == "vgg19"
    loss = PerceptualLoss("vgg19")
    g = torch.Generator().manual_seed(1)
    fake = (torch.rand(2, 3, 32, 32, generator=g) * 2 - 1).requires_grad_()
    real = torch.rand(2, 3, 32, 32, generator=g) * 2 - 1
    ours = loss.vgg(fake.detach())
    ref = _torchvision_taps(state, (fake.detach() + 1) / 2)
    assert [tuple(t.shape) for t in ours] == [(2, 64, 32, 32), (2, 128, 16, 16), (2, 256, 8, 8), (2, 512, 4, 4),
                                               (2, 512, 2, 2)]
    for a, b in zip(ours, ref):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    ref_real = _torchvision_taps(state, (real + 1) / 2)
    expected = sum(w * (a - b).abs().mean() for w, a, b in zip(VGG19_LAYER_WEIGHTS, ref, ref_real))
    value = loss(fake, real)
    torch.testing.assert_close(value, expected, rtol=1e-4, atol=1e-6)
    value.backward()
    assert fake.grad is not None and fake.grad.abs().sum() > 0
    assert all(not p.requires_grad and p.grad is None for p in loss.parameters())
    loss.train()
    assert all(not p.requires_grad for p in loss.parameters())


def test_loader_rejects_foreign_or_incomplete_files(tmp_path):
    foreign = tmp_path / "foreign.pth"
    torch.save({"conv.weight": torch.zeros(1)}, foreign)
    with pytest.raises(ValueError, match="not a torchvision VGG-19 state dict"):
        load_vgg19_features(str(foreign))
    partial = tmp_path / "partial.pth"
    torch.save({"features.0.weight": torch.zeros(64, 3, 3, 3), "features.0.bias": torch.zeros(64)}, partial)
    with pytest.raises(ValueError, match="lacks VGG-19 keys"):
        VGG19Features(str(partial))


def test_dfeat_is_mean_l1_over_discriminator_features():
    loss = PerceptualLoss("dfeat")
    fake, real = torch.zeros(1, 3, 4, 4), torch.ones(1, 3, 4, 4)
    f_fake = [torch.zeros(1, 2, 4, 4), torch.zeros(1, 4, 2, 2)]
    f_real = [torch.full((1, 2, 4, 4), 2.0), torch.full((1, 4, 2, 2), -1.0)]
    assert loss(fake, real, f_fake, f_real).item() == pytest.approx((2.0 + 1.0) / 2)
    with pytest.raises(ValueError, match="needs the discriminator features"):
        loss(fake, real)
    with pytest.raises(ValueError, match="backend must be one of"):
        PerceptualLoss("lpips")
