"""PatchGAN discriminator: layout, output size, features, checks."""
import pytest
import torch

from hogan.models import DiscriminatorConfig, PatchDiscriminator, count_parameters, pose_condition_channels
from hogan.models.spade import InstanceNorm2d


def test_paper_layout_gives_14x14_at_256():
    # The paper preset's layer structure (widths reduced to keep the test fast): 256 -> 14x14.
    D = PatchDiscriminator(DiscriminatorConfig.preset("paper", base_channels=2, max_channels=16))
    logits = D(torch.zeros(1, 3, 256, 256), torch.zeros(1, 8, 256, 256))
    assert logits.shape == (1, 1, 14, 14)


def test_paper_parameter_count_matches_the_official_one():
    with torch.device("meta"):
        D = PatchDiscriminator(DiscriminatorConfig.preset("paper", cond_channels=16))
    # Official HO3D discriminator: 19 input channels, 6.98 M parameters.
    assert abs(count_parameters(D) - 6.98e6) / 6.98e6 < 0.005


def test_layers_and_features():
    cfg = DiscriminatorConfig(cond_channels=pose_condition_channels(), base_channels=4, max_channels=16, n_down=3,
                              n_extra=1)
    D = PatchDiscriminator(cfg)
    norms = [any(isinstance(m, InstanceNorm2d) for m in layer.modules()) for layer in D.layers]
    assert norms == [False, True, True, True]  # no norm on the first layer
    image, cond = torch.rand(2, 3, 64, 64) * 2 - 1, torch.rand(2, 8, 64, 64)
    logits, feats = D(image, cond, return_features=True)
    assert logits.shape == (2, 1, 6, 6)
    assert [tuple(f.shape) for f in feats] == [(2, 4, 32, 32), (2, 8, 16, 16), (2, 16, 8, 8), (2, 16, 7, 7)]
    torch.testing.assert_close(D(image, cond), logits)
    # The condition matters.
    assert not torch.allclose(D(image, torch.zeros_like(cond)), logits)


def test_checks():
    cfg = DiscriminatorConfig(base_channels=4, max_channels=16, n_down=3, n_extra=1)
    D = PatchDiscriminator(cfg)
    assert cfg.min_size == 24
    D(torch.zeros(1, 3, 24, 24), torch.zeros(1, 8, 24, 24))
    with pytest.raises(ValueError, match="smaller than its minimum 24x24"):
        D(torch.zeros(1, 3, 16, 16), torch.zeros(1, 8, 16, 16))
    with pytest.raises(ValueError, match="cond"):
        D(torch.zeros(1, 3, 32, 32), torch.zeros(1, 7, 32, 32))
    with pytest.raises(ValueError, match="unknown DiscriminatorConfig keys"):
        DiscriminatorConfig.from_dict({"ndf": 64})
