"""Evaluate HOGAN (or a no-learning baseline) on test pairs: images and ``metrics.json``.

python test.py [--checkpoint assets/hogan_synthetic.pt] --out DIR [--config CFG] [--data synthetic|ho3d|dexycb]
               [--split SPLIT] [--seed S] [--num-pairs N] [--method hogan|coarse|classical|copy_source]
               [--device cpu] [key=value ...]

* Arguments are checked before any work, and a mistake prints one ``error: ...`` line (exit status 2;
  ``--debug`` or ``HOGAN_DEBUG=1`` for the traceback): ``--num-pairs`` and ``--batch-size`` must be
  positive, ``--out`` a writable folder (or one that can be created), the checkpoint must exist and,
  for ``--method hogan``, fit the evaluation config (with ``--config``: the same generator and
  ``data.image_size``, or the differences are named).
* The config is the checkpoint's (or ``--config``'s); ``--data`` switches the dataset (with its
  default arguments), then the ``key=value`` overrides are applied (so ``--data ho3d
  data.args.root=/data/ho3d`` works); options and overrides may come in any order.
* Without ``--split`` the dataset's evaluation split is used and printed: ``test`` (synthetic,
  DexYCB), ``train`` for HO-3D (no test split; its ``evaluation`` split has no hand poses).
* The default seed evaluates the dataset's fixed test-pair list; ``--seed S`` (synthetic) evaluates
  the test split generated with seed S (new, unseen sequences) with pairs drawn with that seed
  (with ``data.args.root`` the folder's set is evaluated and ``--seed`` only draws the pairs).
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
import sys


def main(argv=None) -> int:
    from hogan.apps.evaluation import run_test
    from hogan.config import ArgumentParser
    from hogan.inference import DEFAULT_CHECKPOINT, METHODS

    p = ArgumentParser(prog="test.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT, help="export.pt or checkpoint (default: %(default)s)")
    p.add_argument("--out", required=True, help="output folder (images/ and metrics.json)")
    p.add_argument("--config", default=None, help="experiment YAML replacing the checkpoint's config")
    p.add_argument("--data", default=None, choices=["synthetic", "ho3d", "dexycb"], help="dataset (default: the config's)")
    p.add_argument("--split", default=None,
                   help="dataset split (default: test; train for HO-3D, which has no test split; printed)")
    p.add_argument("--seed", type=int, default=None, help="data seed (default: the config's, with its fixed pair list)")
    p.add_argument("--num-pairs", type=int, default=None, help="evaluate the first N pairs (N >= 1)")
    p.add_argument("--method", default="hogan", choices=list(METHODS))
    p.add_argument("--device", default="cpu")
    p.add_argument("--batch-size", type=int, default=8, help="pairs per batch (>= 1; default: %(default)s)")
    p.add_argument("--no-images", action="store_true", help="write metrics only")
    p.add_argument("--no-keypoints", action="store_true",
                   help="skip the hand keypoint metric (MediaPipe landmarks on generated vs ground-truth images)")
    p.add_argument("--debug", action="store_true", help="show the traceback of an error (also HOGAN_DEBUG=1)")
    p.add_overrides("config overrides, e.g. data.args.root=/data/ho3d (any position)")
    args = p.parse_args(argv)
    run_test(args.checkpoint, args.out, config=args.config, data=args.data, split=args.split, seed=args.seed,
             num_pairs=args.num_pairs, method=args.method, device=args.device, batch_size=args.batch_size,
             write_images=not args.no_images, overrides=args.overrides, keypoints=not args.no_keypoints)
    return 0


if __name__ == "__main__":
    from hogan.utils.cli import run_cli

    sys.exit(run_cli(main))
