"""Benchmark one HOGAN Studio update (a benchmark measures; it is not a test).

    python benchmarks/bench_studio.py [--threads 2 1] [--updates 200] [--checkpoint assets/hogan_synthetic.pt]

One update is what the page does on every slider move: controls -> target pose -> surface maps ->
generator inputs -> generator -> the displayed strip (:meth:`hogan.apps.studio_engine.StudioEngine.update`,
the source side cached). The updates walk through every kind of control (finger curl and spread,
wrist, object rotation and offset, camera orbit), each update a new setting, on the shipped
128x128 model's synthetic source ``--seed``. Prints the median (and 10th / 90th percentile) of
each stage -- posing, surface maps, inputs/fills, generator, compositing -- and of the whole
update, against the 60 ms budget, then the uncached path (``HOGANInference.generate`` of the same
pair: both surface-map sides, both fills, the whole generator) for comparison, and checks once
that both give the same image.

One table per ``--threads`` value (default 2, then 1: the two cores of the budget, and what the
studio uses on a two-core machine, where it leaves a core to the browser; see
:func:`hogan.apps.studio.default_threads`). Timings depend on the machine and on what else runs on
it: each table prints the load average, and warns when the machine is busier than its CPU count.
"""
import argparse
import os
import platform
import statistics
import sys
import time

import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BUDGET_MS = 60.0


def control_walk(n: int):
    """``n`` settings visiting every control kind, each different from the last."""
    from hogan.apps.studio_pose import Controls

    out = []
    for i in range(n):
        a = ((i * 7) % 21) / 10.0 - 1.0  # -1 .. 1 in steps of 0.1, scrambled
        kind = i % 6
        c = {"curl": (0.3 * a, 0.5 * a, 0.4 * a, 0.2 * a, 0.1 * a)} if kind == 0 else \
            {"spread": (a, -a, 0.5 * a, a, -a)} if kind == 1 else \
            {"wrist": (20 * a, -10 * a, 15 * a)} if kind == 2 else \
            {"obj_rot": (0.0, 40 * a, 0.0)} if kind == 3 else \
            {"obj_offset": (0.01 * a, 0.0, -0.01 * a)} if kind == 4 else \
            {"orbit": (30 * a, -15 * a)}
        out.append(Controls(**c))
    return out


def percentile(values, q):
    s = sorted(values)
    return s[min(len(s) - 1, max(0, int(round(q * (len(s) - 1)))))]


def bench(model, src, threads: int, updates: int, warmup: int, baseline: int) -> float:
    """Time ``updates`` studio updates (and ``baseline`` uncached ones) with ``threads`` torch
    threads; print the table; return the median update in ms."""
    from hogan.apps.studio_engine import STAGES, StudioEngine
    from hogan.data import collate_pairs

    torch.set_num_threads(threads)
    engine = StudioEngine(model)
    t0 = time.perf_counter()
    engine.set_source(src)
    set_source_ms = (time.perf_counter() - t0) * 1000
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    print(f"\n== {torch.get_num_threads()} thread(s); load average "
          f"{' '.join(f'{x:.2f}' for x in load) if load else '?'}")
    if load and load[0] > (os.cpu_count() or 1):
        print(f"warning: the machine is busy (load {load[0]:.2f} on {os.cpu_count()} CPUs): other processes take CPU "
              "time from these threads and inflate every number")
    print(f"set_source (once per source: rasterize, source->atlas, TELEA fills, background stream, hand source "
          f"encoder): {set_source_ms:.1f} ms")
    walk = control_walk(warmup + updates)
    for c in walk[:warmup]:
        engine.update(c)
    stages = {s: [] for s in STAGES}
    totals = []
    for c in walk[warmup:]:
        t = time.perf_counter()
        res = engine.update(c)
        totals.append((time.perf_counter() - t) * 1000)
        for s in STAGES:
            stages[s].append(res.timings[s])
    print(f"{updates} updates (ms)      median    p10    p90")
    for s in STAGES:
        v = stages[s]
        print(f"  {s.replace('_', ' '):<20} {statistics.median(v):7.2f} {percentile(v, 0.1):6.2f} {percentile(v, 0.9):6.2f}")
    med = statistics.median(totals)
    print(f"  {'total (wall)':<20} {med:7.2f} {percentile(totals, 0.1):6.2f} {percentile(totals, 0.9):6.2f}")
    print(f"budget {BUDGET_MS:.0f} ms: {'within' if med <= BUDGET_MS else 'OVER'} (median {med:.1f} ms)")
    # The same pair through the uncached path, and the check that both agree.
    res = engine.update(walk[-1])
    batch = collate_pairs([{"src": src, "tgt": res.target}])
    with torch.inference_mode():
        ref = model.generate(batch)["image"][0]
    print(f"studio image vs HOGANInference.generate of the same pair: max |difference| "
          f"{float((ref - res.image).abs().max()):.2e}")
    if baseline:
        times = []
        with torch.inference_mode():
            for _ in range(baseline):
                t = time.perf_counter()
                model.generate(batch)
                times.append((time.perf_counter() - t) * 1000)
        print(f"uncached generate() of one pair: median {statistics.median(times):.1f} ms "
              f"(p10 {percentile(times, 0.1):.1f}, p90 {percentile(times, 0.9):.1f}; {baseline} calls)")
    return med


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=os.path.join(ROOT, "assets", "hogan_synthetic.pt"))
    p.add_argument("--threads", type=int, nargs="+", default=[2, 1],
                   help="torch CPU threads, one run each (default: %(default)s)")
    p.add_argument("--updates", type=int, default=200, help="timed updates (default: %(default)s)")
    p.add_argument("--warmup", type=int, default=10)
    p.add_argument("--baseline", type=int, default=30, help="timed uncached generate() calls (0: skip)")
    p.add_argument("--seed", type=int, default=0, help="synthetic source")
    args = p.parse_args(argv)
    if min(args.threads) < 1 or args.updates < 1 or args.warmup < 0 or args.baseline < 0:
        p.error("--threads and --updates must be >= 1, --warmup and --baseline >= 0")

    from hogan.apps.common import load_inference
    from hogan.apps.studio_sources import synthetic_source

    model = load_inference(args.checkpoint)
    src = synthetic_source(model, args.seed)
    size = model.config.data.image_size
    print(f"HOGAN Studio update, {size}x{size}, {args.checkpoint}")
    print(f"torch {torch.__version__}, {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', '(unset)')}")
    for n in args.threads:
        bench(model, src, n, args.updates, args.warmup, args.baseline)
    return 0


if __name__ == "__main__":
    sys.exit(main())
