"""Hand keypoint metric (paper Table 2) of the shipped model and the baselines on the fixed test pairs.

    python benchmarks/bench_keypoints.py                      # 100 pairs, assets/hogan_synthetic.pt, CPU
    python benchmarks/bench_keypoints.py --num-pairs 200 --checkpoint runs/x/export.pt --json out.json

The pairs are the first ``--num-pairs`` of the test split's fixed pair list (what ``test.py`` evaluates
without ``--seed``). For every method the generated target image and the ground-truth target image
are cropped with the same crop, placed from the target pose, and scored by
:class:`hogan.metrics.keypoints.KeypointMetric` against the target pose's 21 keypoints (from the
pipeline's hand model). Prints mean error (pixels), PCK@0.1 (of the keypoint box) and presence rate
of the generated images, the same for the ground truth, and the paired differences
``generated - ground truth`` with 95 % bootstrap intervals (1000 resamples, seed 0), with and
without the thumb. A measurement, not a test.
"""
from __future__ import annotations

import argparse
import json
import time


def _ci(s, scale=1.0, digits=3):
    if s["mean"] is None:
        return "n/a"
    return f"{s['mean'] * scale:+.{digits}f} [{s['ci_low'] * scale:+.{digits}f}, {s['ci_high'] * scale:+.{digits}f}]"


def main(argv=None) -> int:
    from hogan.apps import load_inference
    from hogan.data.factory import build_frame_dataset
    from hogan.data.pairs import PairDataset, collate_pairs, ids_to_pairs, load_pairs
    from hogan.inference import DEFAULT_CHECKPOINT, METHODS
    from hogan.metrics.keypoints import HandLandmarker, KeypointMetric, has_hand_pose, pose_keypoints_px

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT)
    p.add_argument("--num-pairs", type=int, default=100)
    p.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    p.add_argument("--batch-size", type=int, default=10)
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=None, help="LiteRT interpreter threads")
    p.add_argument("--json", default=None, help="also write every method's compute() result here")
    args = p.parse_args(argv)

    model = load_inference(args.checkpoint, device=args.device)
    base = build_frame_dataset(model.config.data, split="test")
    ids, _ = load_pairs(base.test_pairs_path)
    pairs = ids_to_pairs(base, ids)[: args.num_pairs]
    dataset = PairDataset(base, mode="fixed", pairs=pairs)
    landmarker = HandLandmarker(num_threads=args.threads)
    metrics = {m: KeypointMetric(landmarker) for m in args.methods}
    t0 = time.time()
    n = len(dataset)
    for start in range(0, n, args.batch_size):
        batch = collate_pairs([dataset[i] for i in range(start, min(n, start + args.batch_size))])
        target01 = ((batch["tgt"]["image"].to(args.device).float() + 1) / 2).clamp(0, 1)
        keypoints = pose_keypoints_px(model.pipeline.hand_model, batch["tgt"])
        valid = has_hand_pose(batch["tgt"])
        for method in args.methods:
            image = model.generate(batch, method=method)["image"].float()
            metrics[method].update(((image + 1) / 2).clamp(0, 1), target01, keypoints, valid)
    results = {m: metrics[m].compute() for m in args.methods}
    print(f"{n} fixed test pairs of {base.name} ({base.image_size}px), checkpoint {args.checkpoint}, "
          f"{time.time() - t0:.0f} s")
    first = results[args.methods[0]]
    print(f"pairs scored {first['num_pairs']}, skipped {first['num_skipped']}; PCK@0.1 of the target keypoints' "
          f"box (longer side); difference = generated - ground truth per pair, mean [95% bootstrap CI]\n")
    head = (f"| {'method':12s} | {'err px':>6s} | {'PCK':>5s} | {'pres.':>5s} | {'d err px (CI)':^24s} | "
            f"{'d PCK (CI)':^24s} | {'PCK no thumb':>12s} | {'d PCK no thumb (CI)':^24s} | {'d presence (CI)':^24s} |")
    print(head)
    print("|" + "|".join("-" * (len(c)) for c in head.split("|")[1:-1]) + "|")

    def row(name, a, nt, kind):
        d, dn = a["difference"], nt["difference"]
        g = a[kind]
        diff = kind == "generated"
        print(f"| {name:12s} | {g['mean_error_px']['mean']:6.2f} | {g['pck']['mean']:5.3f} | "
              f"{g['presence']['mean']:5.2f} | {(_ci(d['mean_error_px'], digits=2) if diff else '-'):^24s} | "
              f"{(_ci(d['pck']) if diff else '-'):^24s} | {nt[kind]['pck']['mean']:12.3f} | "
              f"{(_ci(dn['pck']) if diff else '-'):^24s} | {(_ci(d['presence'], digits=2) if diff else '-'):^24s} |")

    row("ground truth", first["all"], first["no_thumb"], "ground_truth")
    for m in args.methods:
        row(m, results[m]["all"], results[m]["no_thumb"], "generated")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(results, f, indent=1)
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
