"""Does novel-condition data from HOGAN help a hand keypoint estimator? (HOGAN Table 6, small CPU scale)

A measurement, not a test. A small 2D hand keypoint estimator is trained on a few training
sequences of the synthetic set with

    (i)   nothing added (the original frames only),
    (ii)  + HOGAN images of novel conditions (``python -m hogan.apps.augment --method hogan``),
    (iii) + classical no-learning images of the *same* conditions (``--method classical``),
    (iv)  + ground-truth renders of the same conditions (``--method truth``, the oracle),

and evaluated on the held-out synthetic test split: mean 2D keypoint error (pixels of the
source images) and PCK@0.1 (a joint is correct within 0.1 x the longer side of the target
keypoints' bounding box, the convention of :mod:`hogan.metrics.keypoints`). Every arm trains the
same number of steps on the same batch size, drawing its batches uniformly from its pool (arm
(i) therefore repeats its originals more often); each arm runs with two training seeds. The
efficiency ``(ii - i) / (iv - i)`` says how much of the oracle's gain the HOGAN images give.

    python benchmarks/augment_hope.py [--source-set DIR] [--train-sequences 8] [--per-frame 4]
        [--size 64] [--steps 3000] [--batch 32] [--seeds 0 1] [--out outputs/augment_hope]

The augmented sets are written under ``--out`` (``aug_<method>``, reused when present with the
same settings) and must keep the same conditions for every method (checked). The estimator: a
4-stage CNN (0.17 M parameters) on ``--size`` px RGB, 21 heatmaps at 1/4 resolution turned
into coordinates by a soft-argmax, an L1 loss on the coordinates; AdamW, one-cycle learning rate,
and the same 2D augmentation in every arm (:func:`jitter`: in-plane rotation, zoom, shift, colour
gains; ``--no-aug2d`` turns it off -- the estimator then memorises its few sequences and scores
like the mean pose on the test split). Results go to ``<out>/results.json`` and the table to stdout.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Dict, List, Sequence, Tuple

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

ARMS = (("i", "originals only", None), ("ii", "+ HOGAN", "hogan"), ("iii", "+ classical", "classical"),
        ("iv", "+ truth (oracle)", "truth"))


# ---------------------------------------------------------------------------------------- data

def keypoints_px(sample) -> torch.Tensor:
    """``(21, 2)`` float32: the sample's ``hand_joints`` projected with ``K``, continuous pixels
    (the image spans ``[0, W]``; OpenCV projection + 0.5), native joint order."""
    p = sample["hand_joints"].double() @ sample["K"].double().T
    return (p[:, :2] / p[:, 2:3] + 0.5).float()


def load_images(ds, indices: Sequence[int], size: int) -> Tuple[torch.Tensor, torch.Tensor]:
    """``(images (N, 3, size, size) float32 in [-1, 1], keypoints (N, 21, 2) in size-px)`` of frames."""
    imgs, kps = [], []
    for i in indices:
        s = ds[i]
        img = s["image"][None]
        scale = size / img.shape[-1]
        if img.shape[-1] != size:
            img = F.interpolate(img, size=(size, size), mode="area")
        imgs.append(img[0])
        kps.append(keypoints_px(s) * scale)
    return torch.stack(imgs), torch.stack(kps)


# ------------------------------------------------------------------------------------- the model

def _block(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True),
                         nn.Conv2d(cout, cout, 3, 1, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class KeypointNet(nn.Module):
    """Image ``(B, 3, S, S)`` in [-1, 1] -> keypoints ``(B, 21, 2)`` in continuous input pixels.

    Encoder to ``S/8`` (16-32-64-64 channels at ``width=16``), one skip back up to ``S/4``, 21 heatmaps at
    ``S/4``, soft-argmax (the expectation of the softmax over heatmap cell centres).
    """

    def __init__(self, width: int = 16, joints: int = 21):
        super().__init__()
        w = width
        self.s1 = nn.Sequential(nn.Conv2d(3, w, 3, 2, 1, bias=False), nn.BatchNorm2d(w), nn.ReLU(inplace=True))  # S/2
        self.s2 = _block(w, 2 * w, 2)      # S/4
        self.s3 = _block(2 * w, 4 * w, 2)  # S/8
        self.s4 = _block(4 * w, 4 * w, 1)
        self.up = nn.Sequential(nn.Conv2d(4 * w + 2 * w, 2 * w, 3, 1, 1, bias=False), nn.BatchNorm2d(2 * w),
                                nn.ReLU(inplace=True))
        self.head = nn.Conv2d(2 * w, joints, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = x.shape[-1]
        a = self.s2(self.s1(x))
        b = self.s4(self.s3(a))
        h = self.head(self.up(torch.cat([F.interpolate(b, size=a.shape[-2:], mode="bilinear", align_corners=False), a], 1)))
        n, j, hh, ww = h.shape
        prob = h.flatten(2).softmax(-1).view(n, j, hh, ww)
        cx = (torch.arange(ww, dtype=x.dtype, device=x.device) + 0.5) * (s / ww)
        cy = (torch.arange(hh, dtype=x.dtype, device=x.device) + 0.5) * (s / hh)
        return torch.stack([(prob.sum(2) * cx).sum(-1), (prob.sum(3) * cy).sum(-1)], -1)


def jitter(images: torch.Tensor, kps: torch.Tensor, g: torch.Generator, max_rot_deg: float = 180.0,
           scale: Tuple[float, float] = (0.85, 1.15), shift: float = 0.08) -> Tuple[torch.Tensor, torch.Tensor]:
    """The estimator's own 2D augmentation (the same in every arm): a random in-plane rotation
    (uniform in ``+-max_rot_deg``) and zoom about the image centre plus a shift (fraction of the
    side), zeros outside; per-channel gains ``U(0.8, 1.2)`` and an offset ``U(-0.1, 0.1)``.

    ``images (B, 3, S, S)`` in [-1, 1], ``kps (B, 21, 2)`` continuous pixels; returns both transformed.
    """
    b, _, s, _ = images.shape
    ang = (torch.rand(b, generator=g) * 2 - 1) * np.deg2rad(max_rot_deg)
    z = scale[0] + torch.rand(b, generator=g) * (scale[1] - scale[0])
    t = (torch.rand(b, 2, generator=g) * 2 - 1) * 2 * shift  # normalised units (the side spans 2)
    c, sn = torch.cos(ang) / z, torch.sin(ang) / z
    M = torch.stack([torch.stack([c, -sn], -1), torch.stack([sn, c], -1)], 1)  # (B, 2, 2): output -> input
    grid = F.affine_grid(torch.cat([M, t[..., None]], -1), list(images.shape), align_corners=False)
    out = F.grid_sample(images, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    n_in = 2 * kps / s - 1
    n_out = torch.linalg.solve(M, (n_in - t[:, None]).transpose(1, 2)).transpose(1, 2)
    gain = 0.8 + 0.4 * torch.rand(b, 3, 1, 1, generator=g)
    off = (torch.rand(b, 1, 1, 1, generator=g) * 2 - 1) * 0.1
    return (out * gain + off).clamp(-1, 1), (n_out + 1) * s / 2


def train(images: torch.Tensor, kps: torch.Tensor, steps: int, batch: int, seed: int, lr: float = 2e-3,
          aug2d: bool = True) -> KeypointNet:
    """Train :class:`KeypointNet` ``steps`` steps on batches drawn uniformly (with replacement) from the
    pool, each batch through :func:`jitter` when ``aug2d``."""
    torch.manual_seed(seed)
    g = torch.Generator().manual_seed(seed)
    net = KeypointNet()
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.1)
    net.train()
    for _ in range(steps):
        idx = torch.randint(len(images), (batch,), generator=g)
        x, y = images[idx], kps[idx]
        if aug2d:
            x, y = jitter(x, y, g)
        loss = F.l1_loss(net(x), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    return net.eval()


@torch.no_grad()
def evaluate(net: KeypointNet, images: torch.Tensor, kps: torch.Tensor, px_scale: float) -> Dict[str, float]:
    """Mean 2D error (pixels of the source images: ``px_scale`` = source side / ``--size``) and PCK@0.1
    of the box size (longer side of the target keypoints' bounding box)."""
    pred = torch.cat([net(images[s:s + 64]) for s in range(0, len(images), 64)])
    err = (pred - kps).norm(dim=-1)  # (N, 21) in --size px
    box = (kps.max(1).values - kps.min(1).values).max(-1).values  # (N,)
    return {"err_px": float(err.mean() * px_scale), "pck01": float((err <= 0.1 * box[:, None]).float().mean())}


# ---------------------------------------------------------------------------------------- main

def _augmented(args, method: str, out_dir: str) -> str:
    """The augmented set of ``method`` under ``out_dir`` (made, or reused when its settings match)."""
    from hogan.apps.augment import augment
    from hogan.apps.novel_conditions import CheckSettings

    path = os.path.join(out_dir, f"aug_{method}")
    want = {"method": method, "seed": args.aug_seed, "per_frame": args.per_frame, "source": os.path.abspath(args.source_set),
            "sequences": None}
    if os.path.isfile(os.path.join(path, "summary.json")):
        with open(os.path.join(path, "summary.json")) as f:
            have = json.load(f)
        if all(have.get(k) == v for k, v in want.items() if v is not None) and len(have["sequences"]) == args.train_sequences:
            print(f"[hope] reusing {path} ({have['kept']} images, made in {have['seconds']:.0f} s)", flush=True)
            return path
        raise SystemExit(f"{path} exists with other settings; remove it or choose another --out")
    t = time.time()
    s = augment(args.source_set, path, args.per_frame, method=method, seed=args.aug_seed, split="train",
                max_sequences=args.train_sequences, checks=CheckSettings(), penetration_relative=not args.penetration_absolute,
                progress=False)
    print(f"[hope] augment --method {method}: {s['conditions']} conditions, kept {s['kept']}, dropped "
          f"{ {k: v for k, v in s['dropped'].items() if v} } in {time.time() - t:.0f} s", flush=True)
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--source-set", default=None, help="synthetic set folder (default: the default config's cache)")
    p.add_argument("--train-sequences", type=int, default=8)
    p.add_argument("--per-frame", type=int, default=4)
    p.add_argument("--aug-seed", type=int, default=0)
    p.add_argument("--penetration-absolute", action="store_true",
                   help="drop penetrations beyond 10 mm absolutely (default: beyond the source frame's own + 10 mm)")
    p.add_argument("--size", type=int, default=64, choices=[64, 128])
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--no-aug2d", action="store_true", help="train without the estimator's 2D augmentation")
    p.add_argument("--out", default="outputs/augment_hope")
    args = p.parse_args(argv)
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    t0 = time.time()
    from hogan.data.synthetic import SyntheticDataset

    if args.source_set is None:
        args.source_set = SyntheticDataset(split="train", generate=False).root
    os.makedirs(args.out, exist_ok=True)
    train_ds = SyntheticDataset(root=args.source_set, split="train")
    test_ds = SyntheticDataset(root=args.source_set, split="test")
    seqs = train_ds.info["splits"]["train"][:args.train_sequences]
    groups = train_ds.sequence_index()
    orig_idx = [i for s in seqs for i in groups[s]]
    px_scale = train_ds.image_size / args.size
    print(f"[hope] torch {torch.__version__}, {torch.get_num_threads()} thread(s); source {args.source_set} "
          f"({train_ds.image_size}px), train sequences {seqs} ({len(orig_idx)} frames), test {len(test_ds)} frames; "
          f"estimator at {args.size}px, {args.steps} steps x batch {args.batch}, seeds {args.seeds}", flush=True)

    pools: Dict[str, Tuple[torch.Tensor, torch.Tensor]] = {}
    orig = load_images(train_ds, orig_idx, args.size)
    test = load_images(test_ds, range(len(test_ds)), args.size)
    ids = {}
    for _, _, method in ARMS:
        if method is None:
            continue
        path = _augmented(args, method, args.out)
        with open(os.path.join(path, "conditions.json")) as f:
            ids[method] = [r["id"] for r in json.load(f)["conditions"] if r["status"] == "kept"]
        aug = SyntheticDataset(root=path, split="train")
        pools[method] = load_images(aug, range(len(aug)), args.size)
    methods = list(ids)
    same = all(ids[m] == ids[methods[0]] for m in methods)
    if not same:
        raise SystemExit(f"the augmented sets keep different conditions: {[(m, len(ids[m])) for m in methods]}")
    n_aug = len(ids[methods[0]])
    print(f"[hope] data ready in {time.time() - t0:.0f} s: {len(orig_idx)} originals + {n_aug} novel conditions "
          f"(identical ids across {methods})", flush=True)

    results: Dict[str, List[Dict[str, float]]] = {}
    for key, label, method in ARMS:
        if method is None:
            x, y = orig
        else:
            x = torch.cat([orig[0], pools[method][0]])
            y = torch.cat([orig[1], pools[method][1]])
        results[key] = []
        for seed in args.seeds:
            t = time.time()
            net = train(x, y, args.steps, args.batch, seed, aug2d=not args.no_aug2d)
            r = evaluate(net, *test, px_scale)
            r.update(seed=seed, seconds=round(time.time() - t, 1), train_images=len(x))
            results[key].append(r)
            print(f"[hope] arm ({key}) {label:18s} seed {seed}: err {r['err_px']:.2f} px, PCK@0.1 {r['pck01']:.3f} "
                  f"({len(x)} images, {r['seconds']:.0f} s)", flush=True)

    mean = {k: {m: float(np.mean([r[m] for r in v])) for m in ("err_px", "pck01")} for k, v in results.items()}
    eff = {}
    for m in ("err_px", "pck01"):
        gain_oracle = mean["iv"][m] - mean["i"][m]
        eff[m] = None if abs(gain_oracle) < 1e-9 else (mean["ii"][m] - mean["i"][m]) / gain_oracle
    lines = ["| arm | training images | 2D error (px) seed " + " / ".join(map(str, args.seeds)) + " | mean | "
             "PCK@0.1 seed " + " / ".join(map(str, args.seeds)) + " | mean |", "|---|---|---|---|---|---|"]
    for key, label, _ in ARMS:
        rs = results[key]
        lines.append(f"| ({key}) {label} | {rs[0]['train_images']} | " + " / ".join(f"{r['err_px']:.2f}" for r in rs)
                     + f" | {mean[key]['err_px']:.2f} | " + " / ".join(f"{r['pck01']:.3f}" for r in rs)
                     + f" | {mean[key]['pck01']:.3f} |")
    fmt = lambda v: "n/a" if v is None else f"{v:.2f}"  # noqa: E731
    lines.append(f"\nefficiency (ii - i) / (iv - i): 2D error {fmt(eff['err_px'])}, PCK@0.1 {fmt(eff['pck01'])}")
    print("\n".join(lines))
    total = time.time() - t0
    doc = {"settings": vars(args), "train_sequences": seqs, "originals": len(orig_idx), "novel": n_aug,
           "test_frames": len(test_ds), "results": results, "mean": mean, "efficiency": eff, "seconds": round(total, 1),
           "table": lines}
    with open(os.path.join(args.out, "results.json"), "w") as f:
        json.dump(doc, f, indent=1)
    print(f"[hope] total {total / 60:.1f} min; wrote {os.path.join(args.out, 'results.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
