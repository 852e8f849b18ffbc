"""Evaluate trained variants and the baselines on the synthetic test pairs; print a Markdown table.

python benchmarks/results_table.py --hogan assets/hogan_synthetic.pt \
    --variant bilinear=runs/syn_bilinear/export.pt --variant none=runs/syn_none/export.pt \
    --variant single-stream=runs/syn_single/export.pt --seeds default 1 --out results

For every model (and the ``coarse`` / ``classical`` / ``copy_source`` baselines) and every seed it
runs :func:`hogan.apps.evaluation.run_test` (what ``test.py`` runs; ``default`` = the dataset's fixed
pair list; an integer = a new test split generated with that seed) and collects ``metrics.json``.
Writes ``<out>/table.md`` (the image metrics, then the pooled PSNR per region, see
:mod:`hogan.metrics.regions`) and ``<out>/table.json``.
``--reuse`` keeps an existing ``metrics.json`` of the same method, checkpoint file and pair count
instead of re-running it (to add rows to a table).
"""
import argparse
import json
import os
import sys

COLS = ("psnr", "ssim", "psnr_fg", "ssim_fg", "l1", "lpips", "fid")
REGION_COLS = ("fg_visible", "hand_unseen", "object_unseen", "hole", "known_bg")


def _matches(path: str, method: str, ckpt: str, num_pairs) -> bool:
    """An existing metrics.json from the same method / checkpoint / pair count."""
    if not os.path.isfile(path):
        return False
    m = json.load(open(path))
    same_ckpt = method != "hogan" or m.get("checkpoint") == os.path.abspath(ckpt)
    return m.get("method") == method and same_ckpt and (num_pairs is None or m.get("num_pairs") == num_pairs)


def main(argv=None) -> int:
    from hogan.apps.evaluation import run_test

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--hogan", required=True, help="the main HOGAN model (export.pt)")
    p.add_argument("--variant", action="append", default=[], help="NAME=PATH of an ablation model")
    p.add_argument("--seeds", nargs="+", default=["default"])
    p.add_argument("--num-pairs", type=int, default=None)
    p.add_argument("--out", default="results")
    p.add_argument("--reuse", action="store_true", help="keep matching metrics.json files already in --out")
    args = p.parse_args(argv)
    rows = [("HOGAN (attention)", "hogan", args.hogan), ("classical (no learning)", "classical", args.hogan),
            ("coarse (no learning)", "coarse", args.hogan), ("copy_source", "copy_source", args.hogan)]
    for item in args.variant:
        name, path = item.split("=", 1)
        rows.append((f"HOGAN, {name}", "hogan", path))
    table = []
    for seed in args.seeds:
        for label, method, ckpt in rows:
            slug = "".join(ch if ch.isalnum() else "_" for ch in label.lower()).strip("_")
            out = os.path.join(args.out, f"{slug}_seed-{seed}")
            path = os.path.join(out, "metrics.json")
            if not (args.reuse and _matches(path, method, ckpt, args.num_pairs)):
                run_test(ckpt, out, method=method, seed=None if seed == "default" else int(seed),
                         num_pairs=args.num_pairs or None, write_images=False)
            m = json.load(open(path))
            table.append({"model": label, "seed": seed, "protocol": m["protocol"], **m["metrics"],
                          "regions": m.get("regions", {}), "period2_energy": m.get("period2_energy"),
                          "period2_mse_error": m.get("period2_mse_error"),
                          "unavailable": m["unavailable"]})
    lines = ["| model | test pairs | " + " | ".join(COLS) + " |", "|---|---|" + "---|" * len(COLS)]
    for r in table:
        vals = []
        for c in COLS:
            v = r.get(c)
            vals.append("n/a" if v is None else (f"{v:.2f}" if c.startswith("psnr") or c == "fid" else f"{v:.4f}"))
        lines.append(f"| {r['model']} | {r['protocol']} | " + " | ".join(vals) + " |")
    lines += ["", "Pooled PSNR (dB) by region (100 = exact copy); period-2 share of the spectral energy of the "
              "generated image (x1e4) and period-2 part of the squared error (x1e6):", "",
              "| model | test pairs | " + " | ".join(REGION_COLS) + " | period-2 share | period-2 MSE |",
              "|---|---|" + "---|" * (len(REGION_COLS) + 2)]
    for r in table:
        vals = []
        for c in REGION_COLS:
            v = r["regions"].get(c, {}).get("psnr")
            vals.append("n/a" if v is None else f"{v:.2f}")
        for key, scale in (("period2_energy", 1e4), ("period2_mse_error", 1e6)):
            p2 = r.get(key)
            vals.append("n/a" if p2 is None else f"{scale * p2:.2f}")
        lines.append(f"| {r['model']} | {r['protocol']} | " + " | ".join(vals) + " |")
    os.makedirs(args.out, exist_ok=True)
    md = "\n".join(lines)
    with open(os.path.join(args.out, "table.md"), "w") as fh:
        fh.write(md + "\n")
    with open(os.path.join(args.out, "table.json"), "w") as fh:
        json.dump(table, fh, indent=1)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
