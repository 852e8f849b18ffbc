"""Procedural appearance of the synthetic dataset: backgrounds, skin textures and per-sequence identities.

Images are float32 numpy arrays ``(H, W, 3)`` in ``[0, 1]`` (RGB, row 0 at the top); textures
live in the hand's UV chart of the rendering atlas (``(S, S, 3)``, ``S = cfg.texture_size``).
Every function draws from the numpy ``Generator`` it is given, in a fixed order, so a sequence
is determined by its generator's seed.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Tuple

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from hogan.data.synthetic.config import SyntheticConfig
from hogan.data.synthetic.grasp import GraspSolver

if TYPE_CHECKING:  # pragma: no cover
    from hogan.data.synthetic.render import SyntheticContext

__all__ = ["make_background", "SKIN_TONES", "make_skin_texture", "identity_skin", "sample_identity"]


def _smooth_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Smooth noise ``(size, size)`` float32, about ``[-1, 1]``: ``cells x cells`` uniform values,
    bicubically upsampled."""
    low = rng.uniform(-1, 1, size=(cells, cells)).astype(np.float32)
    return cv2.resize(low, (size, size), interpolation=cv2.INTER_CUBIC)


def make_background(rng: np.random.Generator, size: int) -> np.ndarray:
    """A procedural background ``(size, size, 3)`` float32 in [0, 1]: a wall, a table, clutter."""
    c1, c2 = rng.uniform(0.15, 0.85, 3), rng.uniform(0.15, 0.85, 3)
    t = np.linspace(0, 1, size, dtype=np.float32)
    img = (c1[None, None] * (1 - t[:, None, None]) + c2[None, None] * t[:, None, None]) * np.ones((size, size, 3), np.float32)
    horizon = int(size * rng.uniform(0.55, 0.8))
    table = rng.uniform(0.2, 0.8, 3).astype(np.float32)
    img[horizon:] = table * (0.85 + 0.15 * _smooth_noise(rng, size, 6)[horizon:, :, None])
    for _ in range(int(rng.integers(3, 7))):
        col = tuple(float(x) for x in rng.uniform(0, 1, 3))
        x, y = (int(v) for v in rng.integers(0, size, 2))
        r = int(rng.integers(size // 16, size // 5))
        if rng.uniform() < 0.5:
            cv2.circle(img, (x, y), r, col, -1, cv2.LINE_AA)
        else:
            cv2.rectangle(img, (x - r, y - r // 2), (x + r, y + r // 2), col, -1, cv2.LINE_AA)
    for _ in range(int(rng.integers(2, 5))):
        col = tuple(float(x) for x in rng.uniform(0, 1, 3))
        p1 = tuple(int(v) for v in rng.integers(0, size, 2))
        p2 = tuple(int(v) for v in rng.integers(0, size, 2))
        cv2.line(img, p1, p2, col, max(1, size // 96), cv2.LINE_AA)
    img = cv2.GaussianBlur(img, (0, 0), size / 256.0 + 0.3)
    img += 0.02 * rng.normal(size=img.shape).astype(np.float32)
    return np.clip(img, 0, 1)


SKIN_TONES = np.array([[0.96, 0.80, 0.69], [0.90, 0.72, 0.58], [0.80, 0.60, 0.45],
                       [0.68, 0.48, 0.34], [0.55, 0.37, 0.25], [0.40, 0.27, 0.18]], np.float32)


def make_skin_texture(rng: np.random.Generator, size: int, texel_pos: np.ndarray, texel_mask: np.ndarray,
                      tips: np.ndarray, dorsal: np.ndarray, wrist: np.ndarray, forearm_dir: np.ndarray) -> np.ndarray:
    """Skin texture ``(size, size, 3)`` in [0, 1] painted in the hand's UV chart.

    Args:
        texel_pos: ``(size, size, 3)`` rest-pose 3D position of each chart texel (metres).
        texel_mask: ``(size, size)`` bool, texels covered by the chart.
        tips: ``(5, 3)`` rest-pose fingertip positions; ``dorsal``: ``(3,)`` unit back-of-hand normal.
        wrist: ``(3,)`` wrist joint; ``forearm_dir``: ``(3,)`` unit vector from the wrist away from the fingers.
    """
    tone = SKIN_TONES[rng.integers(len(SKIN_TONES))] * rng.uniform(0.93, 1.05, 3).astype(np.float32)
    img = np.ones((size, size, 3), np.float32) * tone
    img *= (1 + 0.07 * _smooth_noise(rng, size, 10))[..., None]
    # Freckles: small darker spots.
    for _ in range(int(rng.integers(10, 40))):
        x, y = (int(v) for v in rng.integers(0, size, 2))
        cv2.circle(img, (x, y), max(1, size // 128), tuple(float(c) for c in tone * 0.75), -1, cv2.LINE_AA)
    # Nails: texels near a fingertip on the back of the finger, in a per-identity nail colour.
    nail = rng.uniform(0.3, 1.0, 3).astype(np.float32) if rng.uniform() < 0.6 else np.array([0.95, 0.78, 0.75], np.float32)
    d_tip = np.min(np.linalg.norm(texel_pos[:, :, None, :] - tips[None, None], axis=-1), axis=-1)
    side = ((texel_pos - tips.mean(0)) @ dorsal)
    nails = texel_mask & (d_tip < 0.009) & (side > np.percentile(side[texel_mask], 40))
    img[nails] = nail
    # A coloured wrist band (watch strap / sleeve cuff), an identity cue.
    along = (texel_pos - wrist) @ forearm_dir
    band = texel_mask & (along > -0.004) & (along < 0.012)
    img[band] = rng.uniform(0.05, 0.95, 3).astype(np.float32)
    img = cv2.GaussianBlur(img, (0, 0), 0.6)
    return np.clip(img, 0, 1)


def identity_skin(ctx: "SyntheticContext", cfg: SyntheticConfig, rng: np.random.Generator,
                  betas: torch.Tensor) -> np.ndarray:
    """The skin texture of a hand shape ``betas (10,)``: :func:`make_skin_texture` painted on the
    rest-pose hand (nails on the back of the hand, the band at the wrist).

    Returns ``(S, S, 3)`` float32 in ``[0, 1]`` with ``S = ctx.atlas.size``.
    """
    solver_rest = ctx.hand(global_orient=torch.zeros(1, 3), hand_pose=torch.zeros(1, 45), betas=betas.reshape(1, -1),
                           transl=torch.zeros(1, 3))
    verts = solver_rest.vertices[0].detach()
    joints = solver_rest.joints[0].detach()
    pos, mask = ctx.atlas.hand_chart_points(verts)
    tips = joints[16:21].numpy()
    fwd = F.normalize(joints[4] - joints[0], dim=0)
    # Back of the hand: opposite to the palm normal (the side the nails are on).
    grasp = GraspSolver(ctx.hand, betas, cfg.contact_tol)
    return make_skin_texture(rng, ctx.atlas.size, pos.numpy(), mask.numpy(), tips, (-grasp.palm_normal).numpy(),
                             joints[0].numpy(), (-fwd).numpy())


def sample_identity(ctx: "SyntheticContext", cfg: SyntheticConfig,
                    rng: np.random.Generator) -> Tuple[torch.Tensor, str, np.ndarray, np.ndarray]:
    """Shape, object, skin texture and background of one sequence (consumes ``rng`` in this order).

    Returns ``(betas (10,) float32 tensor, object name, skin (S, S, 3), background
    (image_size, image_size, 3))``, the images float32 in ``[0, 1]``.
    """
    betas = torch.zeros(10)
    betas[:4] = torch.as_tensor(rng.normal(0.0, 0.6, size=4).clip(-1.5, 1.5), dtype=torch.float32)
    obj_name = ctx.object_names[int(rng.integers(len(ctx.object_names)))]
    skin = identity_skin(ctx, cfg, rng, betas)
    background = make_background(rng, cfg.image_size)
    return betas, obj_name, skin, background
