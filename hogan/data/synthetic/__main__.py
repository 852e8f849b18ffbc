"""``python -m hogan.data.synthetic --out DIR --seed S [...]``: generate the synthetic dataset."""
import sys

from hogan.data.synthetic.dataset import main

if __name__ == "__main__":
    sys.exit(main())
