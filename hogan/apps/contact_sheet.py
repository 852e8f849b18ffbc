"""Contact sheet of dataset pairs: source | target | hand mask | object mask | coarse target.

    python -m hogan.data.contact_sheet [--out assets/contact_sheet.png] [--rows 6] [--seed 0]
                                       [--data synthetic] [--split train] [data.args overrides...]

Each row is one source/target pair of a sequence; the masks and the coarse target come from the
unified surface space built from the annotations (:mod:`hogan.render.surface`), so the sheet also
shows that the geometry lines up with the images.
"""
from __future__ import annotations

import argparse
import io
import sys

import numpy as np
import torch


def make_sheet(cfg, split: str = "train", rows: int = 6, seed: int = 0) -> bytes:
    """PNG bytes of the contact sheet for the dataset of an experiment config."""
    from PIL import Image

    from hogan.data import collate_pairs, make_test_pairs
    from hogan.pipeline import GeometryPipeline
    from hogan.training.trainer import build_assets, build_pair_dataset

    base, _ = build_pair_dataset(cfg, split=split)
    hand, objects = build_assets(cfg, base)
    pipe = GeometryPipeline(hand, objects, atlas_size=cfg.data.atlas_size)
    pairs = make_test_pairs(base, rows, seed=seed)
    batch = collate_pairs([{"src": base[i], "tgt": base[j]} for i, j in pairs])
    maps = pipe.surface_maps(batch)
    cols = [batch["src"]["image"], batch["tgt"]["image"], maps.mask_hand_tgt * 2 - 1, maps.mask_obj_tgt * 2 - 1,
            maps.coarse_tgt]
    grid = torch.cat([torch.cat([c[r].expand(3, -1, -1) for c in cols], 2) for r in range(len(pairs))], 1)
    arr = ((grid.clamp(-1, 1).permute(1, 2, 0).numpy() + 1) * 127.5 + 0.5).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG")
    return buf.getvalue()


def main(argv=None) -> int:
    from hogan.training.config import load_config
    from hogan.utils.io import atomic_write_bytes

    p = argparse.ArgumentParser(prog="python -m hogan.data.contact_sheet", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="assets/contact_sheet.png")
    p.add_argument("--config", default="configs/synthetic.yaml", help="experiment config naming the dataset")
    p.add_argument("--split", default="train")
    p.add_argument("--rows", type=int, default=6)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("overrides", nargs="*", help="config overrides, e.g. data.args.seed=3")
    args = p.parse_args(argv)
    cfg = load_config(args.config, args.overrides)
    atomic_write_bytes(args.out, make_sheet(cfg, args.split, args.rows, args.seed))
    print(f"[hogan] wrote the contact sheet {args.out} (columns: source | target | hand mask | object mask | coarse target)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
