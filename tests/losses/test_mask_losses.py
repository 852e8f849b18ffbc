"""Mask supervision: BCE against torch's, foreground restriction of M_h, TV on known maps."""
import torch
import torch.nn.functional as F

from hogan.losses import binary_cross_entropy, mask_bce_loss, tv_loss


def test_bce_matches_torch_and_weighting():
    g = torch.Generator().manual_seed(0)
    p = torch.rand(2, 1, 5, 5, generator=g, dtype=torch.float64) * 0.98 + 0.01
    t = (torch.rand(2, 1, 5, 5, generator=g) > 0.5).double()
    torch.testing.assert_close(binary_cross_entropy(p, t), F.binary_cross_entropy(p, t))
    w = (torch.rand(2, 1, 5, 5, generator=g) > 0.3).double()
    per_pixel = F.binary_cross_entropy(p, t, reduction="none")
    torch.testing.assert_close(binary_cross_entropy(p, t, weight=w), per_pixel[w > 0].mean())
    assert binary_cross_entropy(t, t).item() < 1e-5  # perfect prediction (clamped)
    assert binary_cross_entropy(p, t, weight=torch.zeros_like(w)).item() == 0


def test_mask_bce_restricts_the_hand_mask_to_the_foreground():
    fg = torch.zeros(1, 1, 6, 6)
    fg[..., 1:5, 1:5] = 1
    hand = torch.zeros(1, 1, 6, 6)
    hand[..., 1:5, 1:3] = 1
    m_f = torch.full((1, 1, 6, 6), 0.3)
    m_h = torch.full((1, 1, 6, 6), 0.6)
    base = mask_bce_loss(m_h, m_f, hand, fg)
    changed = torch.where(fg > 0, m_h, torch.full_like(m_h, 0.01))
    torch.testing.assert_close(mask_bce_loss(changed, m_f, hand, fg), base)
    # By hand: inside fg, half hand (-log 0.6) and half not (-log 0.4); M_f over all 36 px.
    expected_h = 0.5 * (-torch.log(torch.tensor(0.6)) - torch.log(torch.tensor(0.4)))
    expected_f = (16 * -torch.log(torch.tensor(0.3)) + 20 * -torch.log(torch.tensor(0.7))) / 36
    torch.testing.assert_close(base, expected_h + expected_f)


def test_tv_on_known_maps():
    assert tv_loss(torch.full((2, 1, 5, 7), 0.4)).item() == 0
    step = torch.zeros(1, 1, 4, 6)
    step[..., 3:] = 1  # one vertical edge: |dx| = 1 on 4 of 4 * 5 horizontal differences
    torch.testing.assert_close(tv_loss(step), torch.tensor(4 / 20))
    torch.testing.assert_close(tv_loss(step.transpose(2, 3)), torch.tensor(4 / 20))
