"""Parameter counts per preset and the time of one full training step.

A step is: generator forward (target and source reconstruction), generator losses (with the
discriminator), generator backward and Adam step, then discriminator forward on real and fake,
backward and Adam step. Inputs are synthetic (``make_dummy_inputs``); the perceptual backend is
``dfeat`` unless ``--perceptual`` says otherwise, so no weights are needed.

    python benchmarks/bench_models.py                       # counts + cpu preset, 128x128, batch 4
    python benchmarks/bench_models.py --preset paper --size 256 --device cuda --batch 4
    python benchmarks/bench_models.py --counts-only
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch

from hogan.losses import LossConfig, PerceptualLoss, compute_discriminator_loss, compute_generator_losses
from hogan.models import (
    GENERATOR_PRESETS,
    DiscriminatorConfig,
    GeneratorConfig,
    PatchDiscriminator,
    build_generator,
    count_parameters,
    make_dummy_inputs,
    pose_condition,
)


def print_counts() -> None:
    """Parameter counts of every preset, built on the meta device (no memory, no init cost)."""
    for name in GENERATOR_PRESETS:
        with torch.device("meta"):
            g = build_generator(GeneratorConfig.preset(name))
            single = build_generator(GeneratorConfig.preset(name, split_and_combine=False))
            d = PatchDiscriminator(DiscriminatorConfig.preset(name))
        parts = {
            "background": count_parameters(g.background),
            "object": count_parameters(g.object),
            "hand_target": count_parameters(g.hand.target_net),
            "hand_source": count_parameters(g.hand.source_net),
            "samplers": count_parameters(g.hand.samplers),
            "fusion": count_parameters(g.fusion),
        }
        print(f"[{name}] generator {count_parameters(g):,}  ("
              + ", ".join(f"{k} {v:,}" for k, v in parts.items()) + ")")
        print(f"[{name}] single-stream baseline {count_parameters(single):,}; discriminator {count_parameters(d):,}")


def time_step(preset: str, size: int, batch: int, device: str, steps: int, warmup: int, perceptual: str,
              threads: int) -> None:
    if threads:
        torch.set_num_threads(threads)
    torch.manual_seed(0)
    dev = torch.device(device)
    gcfg = GeneratorConfig.preset(preset)
    G = build_generator(gcfg).to(dev)
    D = PatchDiscriminator(DiscriminatorConfig.preset(preset)).to(dev)
    loss_cfg = LossConfig(perceptual=perceptual)
    perc = PerceptualLoss(perceptual).to(dev)
    opt_g = torch.optim.Adam(G.parameters(), lr=2e-4, betas=(0.5, 0.999))
    opt_d = torch.optim.Adam(D.parameters(), lr=2e-4, betas=(0.5, 0.999))
    inputs = make_dummy_inputs(batch, size, size, gcfg.hand_topo_channels, gcfg.obj_topo_channels,
                               generator=torch.Generator().manual_seed(0), device=dev)
    target = (torch.rand(batch, 3, size, size, generator=torch.Generator().manual_seed(1)) * 2 - 1).to(dev)
    cond = pose_condition(inputs.tgt)

    def sync():
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)

    times, g_times = [], []
    for it in range(warmup + steps):
        sync()
        t0 = time.perf_counter()
        out = G(inputs)
        losses = compute_generator_losses(out, inputs, target, D, perc, loss_cfg)
        opt_g.zero_grad(set_to_none=True)
        losses["total"].backward()
        opt_g.step()
        sync()
        t1 = time.perf_counter()
        d_losses = compute_discriminator_loss(D, target, out.image, cond, loss_cfg)
        opt_d.zero_grad(set_to_none=True)
        d_losses["total"].backward()
        opt_d.step()
        sync()
        t2 = time.perf_counter()
        if it >= warmup:
            times.append(t2 - t0)
            g_times.append(t1 - t0)
    print(f"[{preset}] {size}x{size} batch {batch} on {device} ({torch.get_num_threads()} threads), "
          f"perceptual={perc.backend}: full step median {statistics.median(times) * 1e3:.0f} ms "
          f"(min {min(times) * 1e3:.0f}, max {max(times) * 1e3:.0f}; G part median "
          f"{statistics.median(g_times) * 1e3:.0f} ms) over {steps} steps")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="cpu", choices=sorted(GENERATOR_PRESETS))
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--device", default="cpu")
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch default)")
    p.add_argument("--perceptual", default="dfeat", choices=("auto", "vgg19", "dfeat"))
    p.add_argument("--counts-only", action="store_true")
    args = p.parse_args()
    print_counts()
    if not args.counts_only:
        time_step(args.preset, args.size, args.batch, args.device, args.steps, args.warmup, args.perceptual,
                  args.threads)


if __name__ == "__main__":
    main()
