"""Benchmark the rasterizer and the surface-map build (a benchmark measures; it is not a test).

python benchmarks/bench_render.py [--batch 8] [--size 256] [--device cpu|cuda] [--repeats 10]
                                  [--threads N] [--no-scan]

Scene: a hand-like mesh (``--hand mano1538``: a MANO-topology stand-in with 1,538 faces, or
``--hand procedural``: our hand, 1,918 faces) plus the procedural mug (2,944 faces;
``--obj-faces`` decimates), posed in front of the camera with per-sample jitter.

Prints, as ms per batch (median of ``--repeats``, the candidates timed in turn inside each
repeat so that they see the same machine load):

* ``rasterize`` of the source batch, next to a compiled per-face scan (C++ built with
  ``torch.utils.cpp_extension.load_inline``, one thread, the same edge functions, depth keys and
  tie rule; CPU only, ``--no-scan`` skips it) and their ratio; the scan's ``pix_to_face`` is
  compared with the rasterizer's (the same face everywhere is expected);
* the full surface maps (``GeometryPipeline.surface_maps``: posing, the rasterization of both
  poses (two calls on the CPU, one elsewhere), Eq. 1-6 and the flow) and a per-stage
  breakdown, each stage timed on its own through its public function;
* the peak memory of the process (CPU: max RSS growth; CUDA: ``max_memory_allocated``).

CPU timings move with the machine's load: compare numbers from one run (or one machine state).
On a shared, oversubscribed CPU, multi-threaded torch ops spend most of their time in OpenMP's
spin-waits for descheduled worker threads (many times the single-thread time); there, time with
``--threads 1`` or with ``OMP_WAIT_POLICY=PASSIVE`` in the environment.
"""
import argparse
import os
import resource
import statistics
import time

import torch

_SCAN_SRC = r"""
#include <torch/extension.h>
#include <algorithm>
#include <cfloat>
#include <cmath>

// Per-face scan: for each (sample, face) every pixel centre of its clipped box is tested with the
// rasterizer's edge functions (canonical edge order, orientation-normalised); the largest
// "nearness" 1/z wins, ties go to the smaller face index. Returns (pix_to_face, nearness).
std::vector<torch::Tensor> scan(torch::Tensor verts, torch::Tensor faces, int64_t H, int64_t W) {
  auto v = verts.contiguous();
  auto fc = faces.contiguous();
  const int64_t B = v.size(0), V = v.size(1), F = fc.size(0);
  auto p2f = torch::full({B, H, W}, -1, torch::kLong);
  auto nearbuf = torch::full({B, H, W}, -1.0f, torch::kFloat);
  const float* vp = v.data_ptr<float>();
  const int64_t* fp = fc.data_ptr<int64_t>();
  int64_t* pp = p2f.data_ptr<int64_t>();
  float* np = nearbuf.data_ptr<float>();
  const int EA[3] = {1, 2, 0}, EB[3] = {2, 0, 1};
  const float big = float(std::max(H, W) + 2);
  for (int64_t b = 0; b < B; ++b) {
    for (int64_t f = 0; f < F; ++f) {
      float x[3], y[3], z[3];
      bool ok = true;
      for (int k = 0; k < 3; ++k) {
        const float* q = vp + (b * V + fp[3 * f + k]) * 3;
        x[k] = q[0]; y[k] = q[1]; z[k] = q[2];
        ok = ok && std::isfinite(x[k]) && std::isfinite(y[k]) && std::isfinite(z[k]) && z[k] > 0.f;
      }
      if (!ok) continue;
      const float xmn = std::min(std::max(std::min(x[0], std::min(x[1], x[2])), -2.f), big);
      const float xmx = std::min(std::max(std::max(x[0], std::max(x[1], x[2])), -2.f), big);
      const float ymn = std::min(std::max(std::min(y[0], std::min(y[1], y[2])), -2.f), big);
      const float ymx = std::min(std::max(std::max(y[0], std::max(y[1], y[2])), -2.f), big);
      const int64_t j0 = std::max<int64_t>(0, (int64_t)std::ceil(xmn - 0.5f));
      const int64_t j1 = std::min<int64_t>(W - 1, (int64_t)std::floor(xmx - 0.5f));
      const int64_t i0 = std::max<int64_t>(0, (int64_t)std::ceil(ymn - 0.5f));
      const int64_t i1 = std::min<int64_t>(H - 1, (int64_t)std::floor(ymx - 0.5f));
      if (j1 < j0 || i1 < i0) continue;
      const float area2 = (x[1] - x[0]) * (y[2] - y[0]) - (y[1] - y[0]) * (x[2] - x[0]);
      if (area2 == 0.f) continue;
      float A[3], Bc[3], C[3];
      const float so = area2 < 0.f ? -1.f : 1.f;
      for (int k = 0; k < 3; ++k) {
        int ka = EA[k], kb = EB[k];
        const bool sw = fp[3 * f + ka] > fp[3 * f + kb];
        if (sw) std::swap(ka, kb);
        const float ax = x[ka], ay = y[ka], bx = x[kb], by = y[kb];
        const float o = (sw ? -1.f : 1.f) * so;
        A[k] = -(by - ay) * o;
        Bc[k] = (bx - ax) * o;
        C[k] = ((by - ay) * ax - (bx - ax) * ay) * o;
      }
      const float den = std::max(std::fabs(area2), FLT_MIN);
      float q[3];
      for (int k = 0; k < 3; ++k) q[k] = (1.0f / z[k]) / den;
      const float nA = (A[0] * q[0] + A[1] * q[1]) + A[2] * q[2];
      const float nB = (Bc[0] * q[0] + Bc[1] * q[1]) + Bc[2] * q[2];
      const float nC = (C[0] * q[0] + C[1] * q[1]) + C[2] * q[2];
      for (int64_t i = i0; i <= i1; ++i) {
        const float py = float(i) + 0.5f;
        const float b0 = Bc[0] * py, b1 = Bc[1] * py, b2 = Bc[2] * py, nb = nB * py;
        int64_t* prow = pp + (b * H + i) * W;
        float* nrow = np + (b * H + i) * W;
        for (int64_t j = j0; j <= j1; ++j) {
          const float px = float(j) + 0.5f;
          const float e0 = (A[0] * px + b0) + C[0], e1 = (A[1] * px + b1) + C[1], e2 = (A[2] * px + b2) + C[2];
          if (e0 >= 0.f && e1 >= 0.f && e2 >= 0.f) {
            const float nr = std::fabs((nA * px + nb) + nC);
            if (nr > nrow[j] || (nr == nrow[j] && f < prow[j])) { nrow[j] = nr; prow[j] = f; }
          }
        }
      }
    }
  }
  return {p2f, nearbuf};
}
"""


def compiled_scan():
    """The C++ per-face scan (built on first use; ``-ffp-contract=off`` keeps the float expressions
    of the rasterizer, so its ``pix_to_face`` can be compared)."""
    from torch.utils.cpp_extension import load_inline

    mod = load_inline("hogan_bench_face_scan", cpp_sources=_SCAN_SRC, functions=["scan"],
                      extra_cflags=["-O3", "-march=native", "-ffp-contract=off"], verbose=False)
    return mod.scan


def make_hand(kind: str):
    """``procedural``: our hand (1,918 faces); ``mano1538``: a MANO-topology stand-in (778 v, 1,538 f,
    the synthetic MANO file of the tests, UVs from xatlas) to time MANO-sized meshes."""
    from hogan.hand import load_hand_model

    if kind == "procedural":
        return load_hand_model("procedural")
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


def timed_together(fns, repeats, device):
    """Median and best ms of each of ``fns`` (name -> callable), run in turn in every repeat."""
    for fn in fns.values():
        fn()
    times = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            if device == "cuda":
                torch.cuda.synchronize()
            t = time.perf_counter()
            fn()
            if device == "cuda":
                torch.cuda.synchronize()
            times[name].append((time.perf_counter() - t) * 1000)
    return {name: (statistics.median(v), min(v)) for name, v in times.items()}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--device", default="cpu")
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--obj-faces", type=int, default=3000)
    p.add_argument("--hand", default="mano1538", choices=["mano1538", "procedural"])
    p.add_argument("--threads", type=int, default=0, help="torch.set_num_threads (0: torch's default)")
    p.add_argument("--no-scan", action="store_true", help="skip the compiled C++ scan")
    args = p.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    from hogan.render import project, rasterize
    from hogan.render.surface import atlas_to_image, flow_maps, rasterize_posed, source_to_atlas, topology_maps

    dev, hw = args.device, (args.size, args.size)
    pipe, batch, hand, obj = scene(args.batch, args.size, dev, args.obj_faces, args.hand)
    src, tgt = batch["src"], batch["tgt"]
    verts = pipe.pose(src)
    K = src["K"].to(dev).float()
    scr = project(verts, K)
    faces = pipe.atlas.faces
    nh, no = hand.faces.shape[0], obj.faces.shape[0]
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, device {dev}")
    print(f"scene: batch {args.batch} at {args.size}x{args.size}, hand {nh} faces + object {no} faces")
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    if dev == "cuda":
        torch.cuda.reset_peak_memory_stats()

    # -- rasterize against the compiled scan ------------------------------------------------------
    frag = rasterize(scr, faces, hw)
    fns = {"rasterize": lambda: rasterize(scr, faces, hw)}
    scan = None
    if not args.no_scan:
        try:
            scan = compiled_scan()
        except Exception as exc:  # no compiler / ninja: report and go on
            print(f"compiled scan unavailable ({type(exc).__name__}: {str(exc).splitlines()[0][:120]})")
    if scan is not None:
        scr_cpu, faces_cpu = scr.detach().float().cpu(), faces.cpu()
        fns["scan"] = lambda: scan(scr_cpu, faces_cpu, args.size, args.size)
    t = timed_together(fns, args.repeats, dev)
    print(f"rasterize:          {t['rasterize'][0]:7.1f} ms/batch (best {t['rasterize'][1]:.1f}); "
          f"coverage {frag.mask.float().mean():.1%}")
    if scan is not None:
        same = torch.equal(scan(scr_cpu, faces_cpu, args.size, args.size)[0], frag.pix_to_face.cpu())
        print(f"compiled C++ scan:  {t['scan'][0]:7.1f} ms/batch (best {t['scan'][1]:.1f}, one thread); "
              f"rasterize / scan = {t['rasterize'][0] / t['scan'][0]:.1f}x; same pix_to_face: {same}")

    # -- full surface maps and its stages ---------------------------------------------------------
    with torch.no_grad():
        obj_idx = pipe.object_indices(src["obj_name"])
        sv, tv = pipe.pose(src), pipe.pose(tgt)
        Kt = tgt["K"].to(dev).float()
        image = src["image"].to(dev)
        both_v, both_K = torch.cat([sv, tv]), torch.cat([K, Kt])
        frag_s, frag_t = rasterize_posed(pipe.atlas, sv, K, hw), rasterize_posed(pipe.atlas, tv, Kt, hw)
        tex = source_to_atlas(pipe.atlas, sv, K, frag_s, image, obj_idx)
        code = pipe.atlas.face_code.to(dev)
        stages = {
            "full surface maps": lambda: pipe.surface_maps(batch),
            "posing (2 sides)": lambda: (pipe.pose(src), pipe.pose(tgt)),
            "rasterize both poses": ((lambda: (rasterize_posed(pipe.atlas, sv, K, hw),
                                               rasterize_posed(pipe.atlas, tv, Kt, hw))) if dev == "cpu"
                                     else (lambda: rasterize_posed(pipe.atlas, both_v, both_K, hw))),
            "source_to_atlas (Eq. 1-3)": lambda: source_to_atlas(pipe.atlas, sv, K, frag_s, image, obj_idx),
            "atlas_to_image x2 (Eq. 4-5)": lambda: (atlas_to_image(pipe.atlas, frag_t, tex.texture_u),
                                                    atlas_to_image(pipe.atlas, frag_s, tex.texture_u)),
            "topology_maps x2 (Eq. 6)": lambda: (topology_maps(frag_t.pix_to_face, code),
                                                 topology_maps(frag_s.pix_to_face, code)),
            "flow_maps": lambda: flow_maps(pipe.atlas, sv, K, frag_s, frag_t),
        }
        t = timed_together(stages, args.repeats, dev)
    full = t.pop("full surface maps")
    print(f"full surface maps:  {full[0]:7.1f} ms/batch (best {full[1]:.1f}) incl. posing and the rasterization")
    print("  stages, each timed on its own (their sum exceeds the total a little: each public")
    print("  function looks up the covered pixels again):")
    for name, (med, best) in t.items():
        print(f"    {name:30s} {med:7.1f} ms (best {best:.1f})")
    if dev == "cuda":
        print(f"peak CUDA memory: {torch.cuda.max_memory_allocated() / 2**20:.0f} MiB")
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(f"peak RSS: {rss1 / 1024:.0f} MiB (grew {(rss1 - rss0) / 1024:.0f} MiB during the timed runs)")


if __name__ == "__main__":
    main()
