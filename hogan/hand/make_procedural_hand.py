"""Write the procedural hand asset: ``python -m hogan.hand.make_procedural_hand [--out PATH]``.

The asset (``assets/hand/procedural_hand.npz`` by default) holds everything
:func:`hogan.hand.procedural_build.generate_procedural_hand` returns; the file is byte-identical
on every run with the same code, so it can be committed and checked. A mistake (a bad option, an
unwritable output) prints one ``error: ...`` line and exits with status 2 (``--debug`` or
``HOGAN_DEBUG=1``: the traceback).
"""
from __future__ import annotations

import sys
from typing import Optional, Sequence

from hogan.hand.procedural import DEFAULT_ASSET_PATH
from hogan.hand.procedural_build import generate_procedural_hand, save_procedural_hand
from hogan.utils.config import ArgumentParser


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Parse ``argv``, generate the hand with the default settings, write it; returns 0."""
    parser = ArgumentParser(prog="python -m hogan.hand.make_procedural_hand", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(DEFAULT_ASSET_PATH), help="output .npz (default: %(default)s)")
    parser.add_argument("--dry-run", action="store_true", help="generate and report, write nothing")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error (also HOGAN_DEBUG=1)")
    args = parser.parse_args(argv)
    data = generate_procedural_hand()
    summary = (f"{len(data['v_template'])} vertices, {len(data['faces'])} faces, {len(data['uvs'])} UVs in "
               f"{len(data['chart_names'])} charts, settings hash {str(data['settings_hash'])[:12]}")
    if args.dry_run:
        print(f"procedural hand: {summary} (dry run, nothing written)")
        return 0
    size = save_procedural_hand(data, args.out)
    print(f"wrote {args.out} ({size / 1024:.1f} KiB): {summary}")
    return 0


if __name__ == "__main__":
    from hogan.utils.cli import run_cli

    sys.exit(run_cli(main))
