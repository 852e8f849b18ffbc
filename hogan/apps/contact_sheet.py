"""Contact sheet of dataset pairs: source | target | hand mask | object mask | coarse target.

    python -m hogan.apps.contact_sheet [--out assets/contact_sheet.png] [--rows 6] [--seed 0]
                                       [--data synthetic] [--split train] [data.args overrides...]

Options and ``key=value`` config overrides may come in any order; a mistake prints one
``error: ...`` line and exits with status 2 (``--debug`` or ``HOGAN_DEBUG=1``: the traceback).

Each row is one source/target pair of a sequence; the masks and the coarse target come from the
unified surface space built from the annotations (:mod:`hogan.render.surface`), so the sheet also
shows that the geometry lines up with the images.
"""
from __future__ import annotations

import argparse
import sys

import torch


def make_sheet(data, split: str = "train", rows: int = 6, seed: int = 0) -> bytes:
    """PNG bytes of the contact sheet of a data config's (:class:`hogan.config.DataConfig`) dataset:
    ``rows`` pairs drawn with ``seed``; the masks and the coarse target are the surface maps."""
    from hogan.data.factory import build_frame_dataset
    from hogan.data.pairs import collate_pairs, make_test_pairs
    from hogan.pipeline import GeometryPipeline
    from hogan.utils.image import encode_png

    base = build_frame_dataset(data, split)
    pipe = GeometryPipeline.from_config(data, base=base)
    pairs = make_test_pairs(base, rows, seed=seed)
    batch = collate_pairs([{"src": base[i], "tgt": base[j]} for i, j in pairs])
    maps = pipe.surface_maps(batch)
    cols = [batch["src"]["image"], batch["tgt"]["image"], maps.mask_hand_tgt * 2 - 1, maps.mask_obj_tgt * 2 - 1,
            maps.coarse_tgt]
    grid = torch.cat([torch.cat([c[r].expand(3, -1, -1) for c in cols], 2) for r in range(len(pairs))], 1)
    return encode_png(grid, value_range=(-1, 1))


def main(argv=None) -> int:
    from hogan.config import ArgumentParser, load_config
    from hogan.utils.io import atomic_write_bytes

    p = ArgumentParser(prog="python -m hogan.apps.contact_sheet", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="assets/contact_sheet.png")
    p.add_argument("--config", default="configs/synthetic.yaml", help="experiment config naming the dataset")
    p.add_argument("--split", default="train")
    p.add_argument("--rows", type=int, default=6, help="pairs shown (>= 1; default: %(default)s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--debug", action="store_true", help="show the traceback of an error (also HOGAN_DEBUG=1)")
    p.add_overrides("config overrides, e.g. data.args.seed=3 (any position)")
    args = p.parse_args(argv)
    if args.rows < 1:
        p.error(f"argument --rows: must be >= 1, got {args.rows}")
    cfg = load_config(args.config, args.overrides)
    atomic_write_bytes(args.out, make_sheet(cfg.data, args.split, args.rows, args.seed))
    print(f"[hogan] wrote the contact sheet {args.out} (columns: source | target | hand mask | object mask | coarse target)")
    return 0


if __name__ == "__main__":
    from hogan.utils.cli import run_cli

    sys.exit(run_cli(main))
