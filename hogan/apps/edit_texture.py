"""Object texture editing: write text or paste a logo into the object's texture, then regenerate.

    python -m hogan.apps.edit_texture --text "HOGAN 2022"
    python -m hogan.apps.edit_texture --image logo.png --pos 0.4 0.6 --scale 0.3

The edit is made in the object's UV texture space, so it moves with the object: the tool renders a
synthetic source image and several target poses, and generates each target with the original and
with the edited texture. ``--pos`` is the centre of the edit in texture coordinates ``(u, v)``
(OBJ convention, v up; default: the centre of the texture region most visible in the targets),
``--scale`` its width as a fraction of the texture width. Writes ``edited_texture.png`` and
``comparison.png`` (rows: targets; columns: source | before | after | ground truth with the edited
texture rendered by the rasterizer). The arguments are checked before the model is loaded; a
mistake prints one ``error: ...`` line and exits with status 2 (``--debug`` or ``HOGAN_DEBUG=1``:
the traceback).
"""
from __future__ import annotations

import argparse
import os
import sys
from typing import Optional, Sequence, Tuple

import cv2
import numpy as np
import torch

from hogan.apps.common import hstack, load_inference, synthetic_config_of, vstack, write_png

__all__ = ["edit_texture_image", "visible_texture_centre", "run"]


def edit_texture_image(texture: torch.Tensor, text: Optional[str] = None, logo: Optional[np.ndarray] = None,
                       pos: Tuple[float, float] = (0.5, 0.5), scale: float = 0.4,
                       color: Tuple[float, float, float] = (0.9, 0.05, 0.05)) -> torch.Tensor:
    """Draw ``text`` (or paste ``logo``) into a texture.

    Args:
        texture: ``(3, Ht, Wt)`` float in [0, 1] (row 0 = top = ``v = 1``).
        text: the string to write (OpenCV Hershey font, bold).
        logo: ``(h, w, 3)`` or ``(h, w, 4)`` uint8 RGB(A) image to paste instead.
        pos: centre ``(u, v)`` in [0, 1] texture coordinates (v up).
        scale: width of the edit as a fraction of the texture width.
        color: text colour, RGB in [0, 1].

    Returns:
        The edited texture ``(3, Ht, Wt)`` in [0, 1] (a new tensor).
    """
    if (text is None) == (logo is None):
        raise ValueError("give exactly one of text or logo")
    if not (0 <= pos[0] <= 1 and 0 <= pos[1] <= 1):
        raise ValueError(f"pos must be (u, v) in [0, 1], got {pos}")
    if not 0 < scale <= 1:
        raise ValueError(f"scale must be in (0, 1], got {scale}")
    img = (texture.detach().cpu().permute(1, 2, 0).numpy().copy() * 255).astype(np.uint8)
    ht, wt = img.shape[:2]
    cx, cy = pos[0] * wt, (1 - pos[1]) * ht
    width = scale * wt
    if text is not None:
        font = cv2.FONT_HERSHEY_DUPLEX
        (tw, th), base = cv2.getTextSize(text, font, 1.0, 2)
        fs = width / max(tw, 1)
        thick = max(1, int(round(2 * fs)))
        (tw, th), base = cv2.getTextSize(text, font, fs, thick)
        org = (int(round(cx - tw / 2)), int(round(cy + th / 2)))
        col = tuple(int(c * 255) for c in color)
        cv2.putText(img, text, org, font, fs, col, thick, cv2.LINE_AA)
    else:
        lg = np.asarray(logo)
        if lg.ndim != 3 or lg.shape[2] not in (3, 4):
            raise ValueError(f"logo must be (h, w, 3|4) uint8, got {lg.shape}")
        h = max(1, int(round(width * lg.shape[0] / lg.shape[1])))
        w = max(1, int(round(width)))
        lg = cv2.resize(lg, (w, h), interpolation=cv2.INTER_AREA)
        x0, y0 = int(round(cx - w / 2)), int(round(cy - h / 2))
        xa, ya, xb, yb = max(0, x0), max(0, y0), min(wt, x0 + w), min(ht, y0 + h)
        if xa >= xb or ya >= yb:
            raise ValueError("the logo falls outside the texture; change pos/scale")
        patch = lg[ya - y0:yb - y0, xa - x0:xb - x0]
        alpha = patch[..., 3:4] / 255.0 if patch.shape[2] == 4 else np.ones(patch.shape[:2] + (1,))
        img[ya:yb, xa:xb] = (alpha * patch[..., :3] + (1 - alpha) * img[ya:yb, xa:xb]).astype(np.uint8)
    return torch.from_numpy(img).permute(2, 0, 1).float() / 255.0


def contrasting_colour(texture: torch.Tensor, pos: Tuple[float, float], radius: float = 0.1):
    """The one of red, blue, black and white farthest from the texture's mean colour around ``pos``."""
    _, ht, wt = texture.shape
    cx, cy = int(pos[0] * wt), int((1 - pos[1]) * ht)
    r = max(1, int(radius * wt))
    patch = texture[:, max(0, cy - r):cy + r + 1, max(0, cx - r):cx + r + 1].reshape(3, -1).mean(1)
    options = torch.tensor([[0.9, 0.05, 0.05], [0.05, 0.1, 0.9], [0.02, 0.02, 0.02], [0.98, 0.98, 0.98]])
    best = int((options - patch).norm(dim=1).argmax())
    return tuple(float(c) for c in options[best])


def visible_texture_centre(maps, atlas, cells: int = 8) -> Tuple[float, float]:
    """``(u, v)`` centre of the texture cell seen most often on target object pixels."""
    s, x0 = atlas.size, atlas.size + atlas.gap
    uv = maps.tgt_to_uv  # (B, H, W, 2) atlas pixel coordinates
    m = maps.mask_obj_tgt[:, 0] > 0
    pts = uv[m]
    if pts.numel() == 0:
        return 0.5, 0.5
    cu = ((pts[:, 0] - x0) / s).clamp(0, 1 - 1e-6)
    cv = (pts[:, 1] / s).clamp(0, 1 - 1e-6)  # chart y down == texture row fraction
    cell = (cv * cells).long() * cells + (cu * cells).long()
    best = int(torch.bincount(cell, minlength=cells * cells).argmax())
    row, col = divmod(best, cells)
    sel = cell == best
    return float(cu[sel].median()), float(1 - cv[sel].median())


def run(checkpoint: str, out: str, text: Optional[str] = "HOGAN 2022", logo_path: Optional[str] = None,
        pos: Optional[Sequence[float]] = None, scale: float = 0.4, seed: int = 0, num_targets: int = 3,
        device: str = "cpu", color=None, method: str = "hogan") -> dict:
    """Run the editor; returns the written paths and the change inside/outside the object.

    ``method="coarse"`` / ``"classical"`` use a no-learning baseline (see
    :data:`hogan.inference.METHODS`) instead of the generator.
    """
    from hogan.data import collate_pairs
    from hogan.data.synthetic import make_trajectory

    model = load_inference(checkpoint, device=device, method=method)
    cfg = synthetic_config_of(model.config)
    src, tgts = make_trajectory(cfg, seed=seed, num_frames=num_targets, keyframes=max(2, num_targets))
    batch = collate_pairs([{"src": src, "tgt": t} for t in tgts])
    before = model.generate(batch, method=method)
    mesh = model.pipeline.objects[src["obj_name"]]
    texture = mesh.texture.detach().cpu()
    if pos is None:
        pos = visible_texture_centre(before["maps"], model.pipeline.atlas)
    logo = None
    if logo_path is not None:
        logo = cv2.imread(logo_path, cv2.IMREAD_UNCHANGED)
        if logo is None:
            raise FileNotFoundError(f"cannot read the logo {logo_path}")
        logo = cv2.cvtColor(logo, cv2.COLOR_BGRA2RGBA if logo.shape[2] == 4 else cv2.COLOR_BGR2RGB)
        text = None
    if color is None:
        color = contrasting_colour(texture, tuple(pos))
    edited = edit_texture_image(texture, text=text, logo=logo, pos=tuple(pos), scale=scale, color=color)
    n = len(tgts)
    after = model.generate(batch, method=method, object_texture=edited[None].expand(n, -1, -1, -1).to(model.device))
    # Ground truth with the edited texture: the rasterizer's own rendering of the edited object is
    # the coarse target of the edited maps on object pixels, over the real target elsewhere.
    obj_m = after["maps"].mask_obj_tgt
    gt_edit = after["maps"].coarse_tgt * obj_m + batch["tgt"]["image"].to(model.device) * (1 - obj_m)
    os.makedirs(out, exist_ok=True)
    tex_path = os.path.join(out, "edited_texture.png")
    write_png(tex_path, edited * 2 - 1)
    rows = [hstack([src["image"], before["image"][i], after["image"][i], gt_edit[i]]) for i in range(n)]
    cmp_path = os.path.join(out, "comparison.png")
    write_png(cmp_path, vstack(rows))
    diff = (after["image"] - before["image"]).abs().mean(1, keepdim=True)
    inside = float(diff[obj_m > 0].mean()) if bool((obj_m > 0).any()) else 0.0
    bg = (1 - torch.maximum(obj_m, after["maps"].mask_hand_tgt)) > 0
    outside = float(diff[bg].mean())
    return {"texture": tex_path, "comparison": cmp_path, "pos": tuple(pos), "change_in_object": inside,
            "change_in_background": outside, "before": before, "after": after, "edited": edited}


def main(argv=None) -> int:
    from hogan.config import ArgumentParser
    from hogan.inference import DEFAULT_CHECKPOINT

    p = ArgumentParser(prog="python -m hogan.apps.edit_texture", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--text", default=None, help='text to write (default "HOGAN 2022")')
    g.add_argument("--image", default=None, help="a logo image (PNG, alpha respected) to paste")
    p.add_argument("--pos", nargs=2, type=float, default=None, metavar=("U", "V"), help="centre in texture uv")
    p.add_argument("--scale", type=float, default=0.4, help="width as a fraction of the texture width")
    p.add_argument("--color", nargs=3, type=float, default=None, metavar=("R", "G", "B"),
                   help="text colour in [0, 1] (default: red, blue, black or white, whichever contrasts most)")
    p.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT)
    p.add_argument("--out", default="outputs/edit_texture")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--targets", type=int, default=3, help="number of target poses")
    p.add_argument("--device", default="cpu")
    p.add_argument("--method", default="hogan", choices=["hogan", "coarse", "classical"],
                   help="generator or a no-learning baseline")
    p.add_argument("--debug", action="store_true", help="show the traceback of an error (also HOGAN_DEBUG=1)")
    args = p.parse_args(argv)
    if args.pos is not None and not all(0 <= x <= 1 for x in args.pos):
        p.error(f"argument --pos: u and v must be in [0, 1], got {args.pos}")
    if not 0 < args.scale <= 1:
        p.error(f"argument --scale: must be in (0, 1], got {args.scale}")
    if args.color is not None and not all(0 <= x <= 1 for x in args.color):
        p.error(f"argument --color: R, G and B must be in [0, 1], got {args.color}")
    if args.targets < 1:
        p.error(f"argument --targets: must be >= 1, got {args.targets}")
    if args.image is not None and not os.path.isfile(args.image):
        p.error(f"argument --image: {args.image} not found")
    if args.method == "hogan" and not os.path.isfile(args.checkpoint):
        p.error(f"argument --checkpoint: {args.checkpoint} not found (train one with `python train.py`, or use "
                f"--method coarse / classical)")
    text = args.text if args.text is not None or args.image is not None else "HOGAN 2022"
    res = run(args.checkpoint, args.out, text=text if args.image is None else None, logo_path=args.image, pos=args.pos,
              scale=args.scale, seed=args.seed, num_targets=args.targets, device=args.device, color=tuple(args.color) if args.color else None,
              method=args.method)
    print(f"[hogan] edit at uv {res['pos'][0]:.2f}, {res['pos'][1]:.2f}; mean change {res['change_in_object']:.3f} on the "
          f"object vs {res['change_in_background']:.4f} on the background")
    print(f"[hogan] wrote {res['texture']} and {res['comparison']}")
    return 0


if __name__ == "__main__":
    from hogan.utils.cli import run_cli

    sys.exit(run_cli(main))
