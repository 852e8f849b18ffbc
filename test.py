"""Evaluate HOGAN (or a no-learning baseline) on test pairs: images and ``metrics.json``.

python test.py [--checkpoint assets/hogan_synthetic.pt] --out DIR [--config CFG] [--data synthetic|ho3d|dexycb]
               [--seed S] [--num-pairs N] [--method hogan|coarse|classical|copy_source] [--device cpu]

* The default seed evaluates the dataset's fixed test-pair list; ``--seed S`` (synthetic) evaluates
  the test split generated with seed S (new, unseen sequences) with pairs drawn with that seed.
* Images are compared in [0, 1] at the dataset resolution; ``*_fg`` metrics inside the target
  hand-object mask; LPIPS (AlexNet) and FID (pytorch-fid Inception) only with their real weights,
  otherwise null with the reason in ``unavailable``.
* ``regions`` in ``metrics.json`` says where the error sits (:mod:`hogan.metrics.regions`): pooled
  PSNR (dB, 100 = exact) and L1 on the target foreground visible in the source (``fg_visible``),
  the target hand / object not visible in the source (``hand_unseen`` / ``object_unseen``), the
  background hole the source foreground hid (``hole``) and the background both images show
  (``known_bg``), with each region's share of the pixels. ``period2_energy`` is the mean share of
  the generated images' spectral energy at period 2 (checkerboards; the same for the targets in
  ``period2_energy_target``), and ``period2_mse_error`` the part of the (mean-removed) squared error
  ``generated - target`` that lies at period 2 (an absolute figure, [0, 1] units squared, comparable
  between models: what the generator adds as checkerboards).
* Methods: ``hogan`` (the generator), and the no-learning baselines ``coarse`` (the coarse target
  over the source), ``classical`` (TELEA-completed hand texels and TELEA hole over the known
  source background) and ``copy_source``.
"""
import argparse
import io
import json
import os
import sys

import numpy as np
import torch


def _png(img01: torch.Tensor) -> bytes:
    from PIL import Image

    arr = (img01.clamp(0, 1).permute(1, 2, 0).cpu().numpy() * 255 + 0.5).astype(np.uint8)
    if arr.shape[2] == 1:
        arr = arr[:, :, 0]
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG")
    return buf.getvalue()


def main(argv=None) -> int:
    from hogan.data import collate_pairs, load_pairs, make_test_pairs
    from hogan.data.pairs import PairDataset, ids_to_pairs
    from hogan.apps import load_inference
    from hogan.config import ExperimentConfig, apply_overrides, load_config
    from hogan.data.factory import build_frame_dataset
    from hogan.inference import DEFAULT_CHECKPOINT, METHODS
    from hogan.metrics.regions import RegionMetrics, period2_energy, region_masks
    from hogan.metrics.suite import MetricSuite
    from hogan.training.checkpoint import read_payload
    from hogan.utils.io import atomic_write_bytes

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT, help="export.pt or checkpoint (default: %(default)s)")
    p.add_argument("--out", required=True, help="output folder (images/ and metrics.json)")
    p.add_argument("--config", default=None, help="experiment YAML replacing the checkpoint's config")
    p.add_argument("--data", default=None, choices=["synthetic", "ho3d", "dexycb"], help="dataset (default: the config's)")
    p.add_argument("--split", default="test", help="dataset split (default: %(default)s)")
    p.add_argument("--seed", type=int, default=None, help="data seed (default: the config's, with its fixed pair list)")
    p.add_argument("--num-pairs", type=int, default=None, help="evaluate the first N pairs")
    p.add_argument("--method", default="hogan", choices=list(METHODS))
    p.add_argument("--device", default="cpu")
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--no-images", action="store_true", help="write metrics only")
    p.add_argument("overrides", nargs="*", help="config overrides, e.g. data.args.root=/data/ho3d")
    args = p.parse_args(argv)

    need_g = args.method == "hogan"
    ckpt = args.checkpoint
    if not need_g and ckpt == DEFAULT_CHECKPOINT and not os.path.isfile(ckpt):
        ckpt = None
    if args.config is not None:
        cfg = load_config(args.config, args.overrides)
    else:
        stored = read_payload(ckpt)["config"] if ckpt else {}
        cfg = ExperimentConfig.from_dict(apply_overrides(stored, args.overrides))
    d = cfg.to_dict()
    if args.data is not None and args.data != cfg.data.name:
        d["data"]["name"] = args.data
        d["data"]["args"] = {}
    default_seed = cfg.data.args.get("seed", 0) if cfg.data.name == "synthetic" else None
    seed = default_seed if args.seed is None else args.seed
    if d["data"]["name"] == "synthetic" and seed is not None:
        d["data"]["args"]["seed"] = seed
    cfg = ExperimentConfig.from_dict(d)

    base = build_frame_dataset(cfg.data, split=args.split)
    path = getattr(base, "test_pairs_path", None)
    if args.seed is None and path and os.path.isfile(path):
        ids, _ = load_pairs(path)
        pairs = ids_to_pairs(base, ids)
        protocol_pairs = "fixed"
    else:
        n = args.num_pairs or 200
        pairs = make_test_pairs(base, n, seed=seed or 0)
        protocol_pairs = f"drawn-seed{seed}"
    if args.num_pairs is not None:
        pairs = pairs[: args.num_pairs]
    if not pairs:
        raise SystemExit("no test pairs")
    dataset = PairDataset(base, mode="fixed", pairs=pairs)
    model = load_inference(ckpt if need_g else None, device=args.device, config=cfg, method=args.method, base=base)

    size = cfg.data.image_size
    protocol = {"name": f"{cfg.data.name}-{args.split}-{size}px-{len(pairs)}pairs-{protocol_pairs}",
                "dataset": cfg.data.name, "split": args.split, "resolution": size, "num_images": len(pairs),
                "pairs": protocol_pairs, "seed": seed}
    suite = MetricSuite(device=args.device, protocol=protocol,
                        stats_cache_dir=os.path.join(args.out, "fid_stats"))
    img_dir = os.path.join(args.out, "images")
    if not args.no_images:
        os.makedirs(img_dir, exist_ok=True)
    from tqdm import tqdm

    regions = RegionMetrics()
    p2 = {"generated": 0.0, "target": 0.0, "error": 0.0}
    k = 0
    for start in tqdm(range(0, len(pairs), args.batch_size), desc=f"test ({args.method})", unit="batch"):
        items = [dataset[i] for i in range(start, min(len(pairs), start + args.batch_size))]
        batch = collate_pairs(items)
        res = model.generate(batch, method=args.method)
        target = batch["tgt"]["image"].to(model.device).float()
        fg = res["maps"].mask_fg_tgt
        suite.update(res["image"].float(), target, fg)
        maps = res["maps"]
        pred01, target01 = ((res["image"].float() + 1) / 2).clamp(0, 1), ((target + 1) / 2).clamp(0, 1)
        regions.update(pred01, target01, region_masks(maps.mask_hand_tgt, maps.mask_obj_tgt, maps.mask_fg_src,
                                                       maps.tgt_visible))
        p2["generated"] += float(period2_energy(pred01).sum())
        p2["target"] += float(period2_energy(target01).sum())
        err = pred01 - target01
        err_power = (err - err.mean((2, 3), keepdim=True)).square().mean((1, 2, 3)).double()
        p2["error"] += float((period2_energy(err) * err_power).sum())
        if not args.no_images:
            for b in range(target.shape[0]):
                stem = f"{k:04d}_{batch['src']['seq'][b]}_{batch['src']['frame'][b]}_{batch['tgt']['frame'][b]}"
                for name, t in (("source", batch["src"]["image"][b]), ("target", target[b]),
                                ("generated", res["image"][b]), ("coarse", res["maps"].coarse_tgt[b])):
                    atomic_write_bytes(os.path.join(img_dir, f"{stem}_{name}.png"), _png((t.float() + 1) / 2))
                atomic_write_bytes(os.path.join(img_dir, f"{stem}_mask.png"), _png(fg[b].float()))
                k += 1
        else:
            k += target.shape[0]
    metrics, unavailable = suite.compute()
    result = {"method": args.method, "protocol": protocol["name"], "protocol_details": protocol,
              "checkpoint": os.path.abspath(ckpt) if (ckpt and need_g) else None, "num_pairs": len(pairs),
              "metrics": metrics, "regions": regions.compute(),
              "period2_energy": p2["generated"] / len(pairs), "period2_energy_target": p2["target"] / len(pairs),
              "period2_mse_error": p2["error"] / len(pairs),
              "unavailable": unavailable, "versions": suite.versions,
              "data": cfg.to_dict()["data"]}
    atomic_write_bytes(os.path.join(args.out, "metrics.json"), json.dumps(result, indent=1, allow_nan=True).encode())
    shown = ", ".join(f"{k}={v:.4f}" if isinstance(v, float) else f"{k}={v}" for k, v in metrics.items())
    print(f"[hogan] {args.method} on {protocol['name']}: {shown}")
    print("[hogan] regions (pooled PSNR dB / L1 / share): " + "; ".join(
        f"{name} {'n/a' if r['psnr'] is None else format(r['psnr'], '.2f')} / "
        f"{'n/a' if r['l1'] is None else format(r['l1'], '.4f')} / {100 * r['fraction']:.1f}%"
        for name, r in result["regions"].items()))
    for name, why in unavailable.items():
        print(f"[hogan] {name} unavailable: {why}")
    if args.no_images:
        print(f"[hogan] wrote {args.out}/metrics.json ({k} pairs, no images: --no-images)")
    else:
        print(f"[hogan] wrote {args.out}/metrics.json and {k} pairs of images to {img_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
