"""Train HOGAN: ``python train.py --config configs/synthetic.yaml [key=value ...] [--resume [PATH]]``.

Options and ``key=value`` config overrides may come in any order
(``--config C data.num_workers=0 --no-progress train.out_dir=X``). ``--resume`` alone resumes from
the run's latest checkpoint; a ``key=value`` token after it is an override, not a checkpoint path
(unless it names an existing file). A mistake (a bad option, config key or value, a missing file,
a non-finite loss) prints one ``error: ...`` line and exits with status 2; ``--debug`` (or
``HOGAN_DEBUG=1``) shows the traceback instead.

Multi-GPU / multi-node: ``torchrun --nproc_per_node N train.py --config ...`` (DDP; the batch size
is per process).
"""
import argparse
import logging
import os
import sys


def _resume_takes_no_override(argv):
    """``argv`` with a ``--resume`` whose value is a ``key=value`` override that is not an existing file
    turned into ``--resume=latest`` followed by that override, in its place."""
    from hogan.config import is_override

    out = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if tok == "--resume" and i + 1 < len(argv) and is_override(argv[i + 1]) and not os.path.isfile(argv[i + 1]):
            out += ["--resume=latest", argv[i + 1]]
            i += 2
            continue
        if tok.startswith("--resume=") and is_override(tok[len("--resume="):]) and \
                not os.path.isfile(tok[len("--resume="):]):
            out += ["--resume=latest", tok[len("--resume="):]]
        else:
            out.append(tok)
        i += 1
    return out


def main(argv=None) -> int:
    from hogan.config import ArgumentParser
    from hogan.training import NonFiniteLossError, Trainer, load_config
    from hogan.utils.cli import error_line

    p = ArgumentParser(prog="train.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default="configs/synthetic.yaml", help="experiment YAML (default: %(default)s)")
    p.add_argument("--resume", nargs="?", const="latest", default=None, metavar="PATH",
                   help="resume from a checkpoint file, or the run's latest one when given without a value "
                        "(a following key=value is an override)")
    p.add_argument("--dry-run", action="store_true", help="print the resolved config and exit")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--debug", action="store_true", help="show the traceback of an error (also HOGAN_DEBUG=1)")
    p.add_overrides("config overrides such as train.max_steps=100, anywhere among the options")
    args = p.parse_args(_resume_takes_no_override(list(sys.argv[1:] if argv is None else argv)))
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    cfg = load_config(args.config, args.overrides)
    if args.dry_run:
        print(cfg.to_yaml())
        return 0
    trainer = Trainer(cfg, resume=args.resume, progress=not args.no_progress)
    try:
        trainer.fit()
    except NonFiniteLossError as exc:
        print(error_line(exc), file=sys.stderr)
        return 2
    if trainer.is_main:
        print(f"[hogan] done: {trainer.state.step} steps; checkpoints in {trainer.ckpt_dir}, "
              f"inference export {trainer.out_dir}/export.pt")
    return 0


if __name__ == "__main__":
    from hogan.utils.cli import run_cli

    sys.exit(run_cli(main))
