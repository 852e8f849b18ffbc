"""``python -m hogan.data.synthetic --out DIR --seed S [...]``: generate the synthetic dataset.

A mistake (an existing ``--out``, an invalid setting, an unknown object) is printed as one
``error: ...`` line with exit status 2 (``--debug`` or ``HOGAN_DEBUG=1`` for the traceback).
"""
import sys

from hogan.data.synthetic.dataset import main
from hogan.utils.cli import run_cli

if __name__ == "__main__":
    sys.exit(run_cli(main))
