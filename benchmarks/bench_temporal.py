"""Frame-to-frame stability of the pose-transfer demo: the static background and the hole.

python benchmarks/bench_temporal.py [--checkpoint assets/hogan_synthetic.pt] [--frames 24] [--seeds 0 1 2]

For the demo's default trajectory (``python -m hogan.apps.pose_transfer``: one synthetic source,
``--frames`` target poses) it generates every frame with each method (``hogan``, ``classical``,
``coarse``) and measures, between consecutive frames t and t+1, the mean absolute change (images
in [0, 1], over pixels and channels) on

* ``static_bg``: pixels that are background in the source and in both targets -- the source shows
  them, so an ideal generator leaves them unchanged (0);
* ``hole``: pixels that are background in both targets but foreground in the source -- the hole
  that has to be inpainted; the true background does not move, so every change is flicker;
* ``hole_vs_truth``: for reference, the mean absolute error against the rendered ground truth there.

Prints a Markdown table (mean over seeds and frame pairs) and writes ``--out`` as JSON.
This is a benchmark: it measures, it asserts nothing.
"""
import argparse
import json
import os
import sys

import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(argv=None) -> int:
    sys.path.insert(0, ROOT)
    from hogan.apps.common import load_inference, synthetic_config_of
    from hogan.data import collate_pairs
    from hogan.data.synthetic import make_trajectory
    from hogan.inference import DEFAULT_CHECKPOINT
    from hogan.utils.io import atomic_write_bytes

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT)
    p.add_argument("--frames", type=int, default=24)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--methods", nargs="+", default=["hogan", "classical", "coarse"])
    p.add_argument("--out", default="results/temporal.json")
    args = p.parse_args(argv)
    model = load_inference(args.checkpoint)
    sums = {m: {"static_bg": [0.0, 0], "hole": [0.0, 0], "hole_vs_truth": [0.0, 0]} for m in args.methods}
    for seed in args.seeds:
        src, tgts = make_trajectory(synthetic_config_of(model.config), seed=seed, num_frames=args.frames)
        batch = collate_pairs([{"src": src, "tgt": t} for t in tgts])
        truth = (batch["tgt"]["image"].float() + 1) / 2
        for method in args.methods:
            with torch.inference_mode():
                res = model.generate(batch, method=method)
            img = (res["image"].float().clamp(-1, 1) + 1) / 2
            maps = res["maps"]
            bg_t = 1 - maps.mask_fg_tgt
            fg_s = maps.mask_fg_src
            both_bg = bg_t[1:] * bg_t[:-1]
            change = (img[1:] - img[:-1]).abs()
            for name, region in (("static_bg", both_bg * (1 - fg_s[1:])), ("hole", both_bg * fg_s[1:])):
                sums[method][name][0] += float((change * region).sum())
                sums[method][name][1] += int(region.sum()) * 3
            hole = bg_t * fg_s
            sums[method]["hole_vs_truth"][0] += float(((img - truth).abs() * hole).sum())
            sums[method]["hole_vs_truth"][1] += int(hole.sum()) * 3
    result = {m: {k: (v[0] / v[1] if v[1] else None) for k, v in d.items()} for m, d in sums.items()}
    result["_protocol"] = {"checkpoint": os.path.abspath(args.checkpoint), "frames": args.frames, "seeds": args.seeds}
    print("| method | static background change / frame | hole change / frame | hole error vs truth |")
    print("|---|---|---|---|")
    for m in args.methods:
        r = result[m]
        print(f"| {m} | {r['static_bg']:.5f} | {r['hole']:.5f} | {r['hole_vs_truth']:.4f} |")
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    atomic_write_bytes(args.out, json.dumps(result, indent=1).encode())
    print(f"[hogan] wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
