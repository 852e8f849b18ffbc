"""Train HOGAN: ``python train.py --config configs/synthetic.yaml [key=value ...] [--resume [PATH]]``.

Multi-GPU / multi-node: ``torchrun --nproc_per_node N train.py --config ...`` (DDP; the batch size
is per process).
"""
import argparse
import logging
import sys

from hogan.training import NonFiniteLossError, Trainer, load_config


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default="configs/synthetic.yaml", help="experiment YAML (default: %(default)s)")
    p.add_argument("--resume", nargs="?", const="latest", default=None,
                   help="resume from a checkpoint file, or the run's latest one when given without a value")
    p.add_argument("--dry-run", action="store_true", help="print the resolved config and exit")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("overrides", nargs="*", help="config overrides such as train.max_steps=100")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    cfg = load_config(args.config, args.overrides)
    if args.dry_run:
        print(cfg.to_yaml())
        return 0
    trainer = Trainer(cfg, resume=args.resume, progress=not args.no_progress)
    try:
        trainer.fit()
    except NonFiniteLossError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if trainer.is_main:
        print(f"[hogan] done: {trainer.state.step} steps; checkpoints in {trainer.ckpt_dir}, "
              f"inference export {trainer.out_dir}/export.pt")
    return 0


if __name__ == "__main__":
    sys.exit(main())
