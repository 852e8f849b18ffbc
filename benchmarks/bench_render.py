"""Benchmark the rasterizer and the surface-map build (a benchmark measures; it is not a test).

python benchmarks/bench_render.py [--batch 8] [--size 256] [--device cpu|cuda] [--repeats 10]

Scene: a hand-like mesh (``--hand mano1538``: a MANO-topology stand-in with 1,538 faces, or
``--hand procedural``: our hand, 1,918 faces) plus the procedural mug (2,944 faces; ``--obj-faces`` decimates), posed in front of the camera with per-sample jitter. Prints ms per
batch (median of ``--repeats``) and the peak memory of the process (CPU: max RSS growth; CUDA:
``max_memory_allocated``).
"""
import argparse
import resource
import statistics
import time

import torch


def make_hand(kind: str):
    """``procedural``: our hand (1,918 faces); ``mano1538``: a MANO-topology stand-in (778 v, 1,538 f,
    the synthetic MANO file of the tests, UVs from xatlas) to time MANO-sized meshes."""
    from hogan.hand import load_hand_model

    if kind == "procedural":
        return load_hand_model("procedural")
    import os
    import sys
    import tempfile

    sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests", "hand"))
    from mano_fixture import write_fake_mano_pkl

    folder = tempfile.mkdtemp()
    write_fake_mano_pkl(os.path.join(folder, "MANO_RIGHT.pkl"))
    return load_hand_model(os.path.join(folder, "MANO_RIGHT.pkl"))


def scene(batch: int, size: int, device: str, obj_faces: int, hand_kind: str = "procedural"):
    from hogan.objects.procedural import load_procedural_object
    from hogan.pipeline import GeometryPipeline

    hand = make_hand(hand_kind)
    obj = load_procedural_object("mug", max_faces=obj_faces)
    pipe = GeometryPipeline(hand, {obj.name: obj}, atlas_size=size, device=device)
    g = torch.Generator().manual_seed(0)
    f = 2.2 * size
    K = torch.tensor([[f, 0, (size - 1) / 2], [0, f, (size - 1) / 2], [0, 0, 1.0]])[None].repeat(batch, 1, 1)

    def side(seed):
        gg = torch.Generator().manual_seed(seed)
        pose = torch.zeros(batch, 48)
        pose[:, :3] = torch.randn(batch, 3, generator=gg) * 0.6
        pose[:, 3:] = torch.rand(batch, 45, generator=gg) * 0.4
        rot = torch.linalg.qr(torch.randn(batch, 3, 3, generator=gg)).Q
        rot = rot * torch.linalg.det(rot)[:, None, None]
        return {"hand_pose": pose, "hand_betas": torch.zeros(batch, 10), "hand_trans": torch.tensor([0.0, 0.0, 0.45]) +
                0.01 * torch.randn(batch, 3, generator=gg), "obj_rot": rot,
                "obj_trans": torch.tensor([0.0, 0.0, 0.45]) + 0.02 * torch.randn(batch, 3, generator=gg),
                "obj_name": [obj.name] * batch, "K": K, "image": torch.rand(batch, 3, size, size, generator=g) * 2 - 1}

    return pipe, {"src": side(1), "tgt": side(2)}, hand, obj


def timed(fn, repeats, device):
    fn()
    times = []
    for _ in range(repeats):
        if device == "cuda":
            torch.cuda.synchronize()
        t = time.perf_counter()
        fn()
        if device == "cuda":
            torch.cuda.synchronize()
        times.append((time.perf_counter() - t) * 1000)
    return statistics.median(times), min(times)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--device", default="cpu")
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--obj-faces", type=int, default=3000)
    p.add_argument("--hand", default="mano1538", choices=["mano1538", "procedural"])
    args = p.parse_args()
    from hogan.render import project, rasterize

    pipe, batch, hand, obj = scene(args.batch, args.size, args.device, args.obj_faces, args.hand)
    verts = pipe.pose(batch["src"])
    scr = project(verts, batch["src"]["K"].to(args.device))
    faces = pipe.atlas.faces
    nh, no = hand.faces.shape[0], obj.faces.shape[0]
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, device {args.device}")
    print(f"scene: batch {args.batch} at {args.size}x{args.size}, hand {nh} faces + object {no} faces")
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    if args.device == "cuda":
        torch.cuda.reset_peak_memory_stats()
    med, best = timed(lambda: rasterize(scr, faces, (args.size, args.size)), args.repeats, args.device)
    frag = rasterize(scr, faces, (args.size, args.size))
    print(f"rasterize:        {med:7.1f} ms/batch (best {best:.1f}); coverage {frag.mask.float().mean():.1%}")
    med2, best2 = timed(lambda: pipe.surface_maps(batch), args.repeats, args.device)
    print(f"full surface maps:{med2:7.1f} ms/batch (best {best2:.1f}) incl. posing and both rasterizations")
    if args.device == "cuda":
        print(f"peak CUDA memory: {torch.cuda.max_memory_allocated() / 2**20:.0f} MiB")
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(f"peak RSS: {rss1 / 1024:.0f} MiB (grew {(rss1 - rss0) / 1024:.0f} MiB during the timed runs)")


if __name__ == "__main__":
    main()
