"""Write the cached procedural object assets: ``python -m hogan.objects.make_assets [--out DIR]``.

For every registered procedural object (default resolution, 256 x 256 texture) this writes
``<out>/<name>.npz`` (``verts`` float32, ``faces`` int32, ``uvs`` float32, ``face_uvs`` int32 and
a JSON ``meta`` with the generator source hash and the texture's sha256) and ``<out>/<name>.png``
(the texture). Files are byte-for-byte deterministic (fixed zip timestamps) and written
atomically. ``--check`` only verifies that the assets exist and match the current code. A mistake
(a bad option or object name, an unwritable output) prints one ``error: ...`` line and exits with
status 2 (``--debug`` or ``HOGAN_DEBUG=1``: the traceback).
"""
from __future__ import annotations

import io
import os
import sys
import zipfile
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

from hogan.objects.procedural import (
    DEFAULT_ASSET_DIR, _read_cached, asset_paths, asset_payload, generate_procedural_object,
    list_procedural_objects,
)
from hogan.utils.config import ArgumentParser
from hogan.utils.image import encode_png
from hogan.utils.io import atomic_write_bytes


def npz_bytes(arrays: Dict[str, np.ndarray]) -> bytes:
    """A compressed ``.npz`` (readable by ``np.load``) with fixed timestamps, so equal arrays give equal bytes.

    Args:
        arrays: name -> numpy array of any non-object dtype and shape (a 0-d str array for JSON).

    Returns:
        The ``.npz`` file content; members are ``<name>.npy`` in sorted name order.
    """
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for key in sorted(arrays):
            member = io.BytesIO()
            np.lib.format.write_array(member, np.asarray(arrays[key]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, member.getvalue())
    return buf.getvalue()


def write_assets(out: Path, names: Optional[Sequence[str]] = None) -> List[Path]:
    """Generate and write the assets of ``names`` (default: all) into ``out``; returns the paths written."""
    written: List[Path] = []
    for name in names or list_procedural_objects():
        mesh = generate_procedural_object(name)
        arrays, tex = asset_payload(mesh)
        npz_path, png_path = asset_paths(name, out)
        atomic_write_bytes(str(png_path), encode_png(tex, optimize=True))
        atomic_write_bytes(str(npz_path), npz_bytes(arrays))
        for p in (npz_path, png_path):
            os.chmod(p, 0o644)  # the atomic writer's temp files are private (0600)
        written += [npz_path, png_path]
    return written


def stale_assets(out: Path, names: Optional[Sequence[str]] = None) -> List[str]:
    """Names whose cached asset in ``out`` is missing or was made by different generator code."""
    return [n for n in (names or list_procedural_objects()) if _read_cached(n, out) is None]


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Command line (``--out``, ``--names``, ``--check``); returns 0, or 1 when ``--check`` finds stale assets."""
    parser = ArgumentParser(prog="python -m hogan.objects.make_assets", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_ASSET_DIR, help="output folder (default: %(default)s)")
    parser.add_argument("--names", nargs="*", default=None, choices=list_procedural_objects(),
                        help="objects to write (default: all)")
    parser.add_argument("--check", action="store_true", help="only check that the assets are present and current")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error (also HOGAN_DEBUG=1)")
    args = parser.parse_args(argv)
    if args.check:
        stale = stale_assets(args.out, args.names)
        if stale:
            print(f"stale or missing assets in {args.out}: {', '.join(stale)}; run python -m hogan.objects.make_assets")
            return 1
        print(f"assets in {args.out} are current")
        return 0
    paths = write_assets(args.out, args.names)
    total = sum(p.stat().st_size for p in paths)
    for p in paths:
        print(f"{p}  {p.stat().st_size / 1024:.1f} KiB")
    print(f"{len(paths)} files, {total / 1024:.1f} KiB")
    return 0


if __name__ == "__main__":
    from hogan.utils.cli import run_cli

    sys.exit(run_cli(main))
