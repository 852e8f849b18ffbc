"""LSGAN (paper Eq. 8) values on constructed logits and its minimisers."""
import pytest
import torch

from hogan.losses import d_loss_lsgan, g_loss_lsgan, lsgan_fake_term, lsgan_real_term


def test_values_on_constructed_logits():
    ones, minus = torch.ones(2, 1, 3, 3), -torch.ones(2, 1, 3, 3)
    assert d_loss_lsgan(ones, minus).item() == 0
    assert d_loss_lsgan(torch.zeros(4), torch.zeros(4)).item() == 2  # (1-0)^2 + (1+0)^2
    # real 0.5 -> 0.25; fake 0.5 -> 2.25
    assert d_loss_lsgan(torch.full((5,), 0.5), torch.full((5,), 0.5)).item() == pytest.approx(2.5)
    assert d_loss_lsgan(minus, ones).item() == 8
    assert g_loss_lsgan(ones).item() == 0
    assert g_loss_lsgan(minus).item() == 4
    # Means over every logit: real [1, -1] -> (0 + 4) / 2.
    assert lsgan_real_term(torch.tensor([1.0, -1.0])).item() == 2
    assert lsgan_fake_term(torch.tensor([-1.0, 1.0])).item() == 2


def test_minimisers_are_plus_and_minus_one():
    real = torch.zeros(6, requires_grad=True)
    fake = torch.zeros(6, requires_grad=True)
    opt = torch.optim.SGD([real, fake], lr=1.5)
    for _ in range(100):
        opt.zero_grad()
        d_loss_lsgan(real, fake).backward()
        opt.step()
    torch.testing.assert_close(real.detach(), torch.ones(6))
    torch.testing.assert_close(fake.detach(), -torch.ones(6))
    g_fake = torch.zeros(6, requires_grad=True)
    opt = torch.optim.SGD([g_fake], lr=0.5)
    for _ in range(100):
        opt.zero_grad()
        g_loss_lsgan(g_fake).backward()
        opt.step()
    torch.testing.assert_close(g_fake.detach(), torch.ones(6))


def test_half_precision_logits_give_float32_losses():
    logits = torch.full((3,), 300.0, dtype=torch.float16)  # 301^2 overflows float16
    assert g_loss_lsgan(logits).dtype == torch.float32
    assert torch.isfinite(d_loss_lsgan(logits, logits))
    with pytest.raises(TypeError):
        g_loss_lsgan(torch.ones(3, dtype=torch.int64))
