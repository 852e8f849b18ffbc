"""Benchmark training steps (a benchmark measures; it is not a test).

python benchmarks/bench_train.py [--preset cpu|paper] [--size 128] [--batch 4] [--steps 5] [--device cpu]

Times full training steps (surface maps + G forward/backward with source reconstruction + D
step) on random synthetic-like pairs built from the procedural hand and objects, and prints
seconds per step, samples/s, parameter counts, peak memory and the share of the step spent
building the surface maps.
"""
import argparse
import resource
import statistics
import time

import torch


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="cpu", choices=["cpu", "paper"])
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--device", default="cpu")
    p.add_argument("--perceptual", default="dfeat")
    args = p.parse_args()
    import sys, os
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_render import scene
    from hogan.losses.objective import LossConfig, compute_discriminator_loss, compute_generator_losses
    from hogan.losses.perceptual import PerceptualLoss
    from hogan.models import DiscriminatorConfig, GeneratorConfig, PatchDiscriminator, build_generator, count_parameters, pose_condition

    dev = torch.device(args.device)
    pipe, batch, _, _ = scene(args.batch, args.size, args.device, 2000)
    G = build_generator(GeneratorConfig.preset(args.preset)).to(dev)
    D = PatchDiscriminator(DiscriminatorConfig.preset(args.preset)).to(dev)
    perc = PerceptualLoss(args.perceptual).to(dev)
    lc = LossConfig(perceptual=args.perceptual)
    og = torch.optim.Adam(G.parameters(), 2e-4, betas=(0.5, 0.999))
    od = torch.optim.Adam(D.parameters(), 2e-4, betas=(0.5, 0.999))
    target = batch["tgt"]["image"].to(dev)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, device {dev}; preset {args.preset} at "
          f"{args.size}x{args.size}, batch {args.batch}")
    print(f"parameters: generator {count_parameters(G) / 1e6:.2f} M, discriminator {count_parameters(D) / 1e6:.2f} M")
    times, maps_t = [], []
    for i in range(args.steps + 1):
        if dev.type == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        inputs, _ = pipe.generator_inputs(batch)
        if dev.type == "cuda":
            torch.cuda.synchronize()
        t1 = time.perf_counter()
        out = G(inputs)
        losses = compute_generator_losses(out, inputs, target, D, perc, lc)
        og.zero_grad()
        losses["total"].backward()
        og.step()
        dl = compute_discriminator_loss(D, target, out.image, pose_condition(inputs.tgt), lc)["total"]
        od.zero_grad()
        dl.backward()
        od.step()
        if dev.type == "cuda":
            torch.cuda.synchronize()
        t2 = time.perf_counter()
        if i > 0:  # the first step warms up
            times.append(t2 - t0)
            maps_t.append(t1 - t0)
    med = statistics.median(times)
    print(f"step: {med:.3f} s median (best {min(times):.3f}), {args.batch / med:.2f} samples/s; surface maps "
          f"{statistics.median(maps_t) * 1000:.0f} ms = {100 * statistics.median(maps_t) / med:.1f}% of the step")
    if dev.type == "cuda":
        print(f"peak CUDA memory {torch.cuda.max_memory_allocated() / 2**30:.2f} GiB")
    print(f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f} GiB")


if __name__ == "__main__":
    main()
