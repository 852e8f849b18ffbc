"""Assemble a picture grid of test pairs from a ``test.py`` image folder.

python benchmarks/example_grid.py --images results/hogan/images --out assets/results_examples.png --rows 6 \
    [--extra results/classical/images]

Columns: source | coarse target (unified surface space) | [the ``generated`` image of each
``--extra`` folder, e.g. the ``classical`` baseline from ``test.py --method classical``, same pairs] |
generated | ground truth; one row per pair, ``--rows`` pairs spread evenly over the folder's pairs
(sorted by file stem). Written as PNG (temp file, then ``os.replace``).
"""
import argparse
import glob
import os
import sys

import numpy as np
from PIL import Image

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(argv=None) -> int:
    sys.path.insert(0, ROOT)
    from hogan.utils.image import write_png

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--images", required=True, help="test.py's DIR/images folder")
    p.add_argument("--out", required=True, help="output PNG")
    p.add_argument("--rows", type=int, default=6)
    p.add_argument("--extra", action="append", default=[],
                   help="another test.py images folder of the same pairs; its generated images become a column")
    p.add_argument("--scale", type=int, default=2, help="integer upscaling (nearest) of every tile")
    p.add_argument("--gap", type=int, default=4, help="white pixels between tiles")
    args = p.parse_args(argv)
    stems = sorted(f[: -len("_generated.png")] for f in glob.glob(os.path.join(args.images, "*_generated.png")))
    if not stems:
        raise SystemExit(f"no '*_generated.png' in {args.images}: run test.py without --no-images first")
    if args.rows < 1:
        raise SystemExit("--rows must be >= 1")
    picks = [stems[i] for i in np.linspace(0, len(stems) - 1, min(args.rows, len(stems))).round().astype(int)]
    rows = []
    for stem in picks:
        tiles = []
        name = os.path.basename(stem)
        paths = [f"{stem}_source.png", f"{stem}_coarse.png"]
        paths += [os.path.join(extra, f"{name}_generated.png") for extra in args.extra]
        paths += [f"{stem}_generated.png", f"{stem}_target.png"]
        for path in paths:
            if not os.path.exists(path):
                raise SystemExit(f"missing {path}")
            img = np.asarray(Image.open(path).convert("RGB"))
            tiles.append(img.repeat(args.scale, 0).repeat(args.scale, 1))
        h = tiles[0].shape[0]
        gap = np.full((h, args.gap, 3), 255, np.uint8)
        rows.append(np.concatenate([x for t in tiles for x in (t, gap)][:-1], 1))
    w = rows[0].shape[1]
    hgap = np.full((args.gap, w, 3), 255, np.uint8)
    grid = np.concatenate([x for r in rows for x in (r, hgap)][:-1], 0)
    write_png(args.out, grid, optimize=True)
    cols = ["source", "coarse"] + [f"generated ({e})" for e in args.extra] + ["generated", "target"]
    print(f"[hogan] wrote {args.out} ({len(picks)} pairs, columns: {' | '.join(cols)})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
