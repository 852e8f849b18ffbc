"""What a run writes while it trains: ``stats.jsonl``, the console line, TensorBoard, sample grids.

- ``stats.jsonl``: one JSON record per ``train.log_every`` steps: ``step``, ``epoch`` and the
  window means of every ``loss/*`` term, ``lr``, ``time/step_s``, ``time/maps_s``,
  ``time/maps_share`` (share of the step spent building surface maps) and ``samples_per_s``.
- the console: the same record as one line (through tqdm, so the progress bar stays intact).
- TensorBoard (``train.tensorboard``): the same scalars under ``<run>/tb``.
- ``samples/step_XXXXXXX.png``: source | coarse target | generated | ground truth | M_h | M_f.

Only rank 0 writes (the caller passes ``enabled``).
"""
from __future__ import annotations

import json
import os
from typing import Dict, List, Optional

import torch

from hogan.utils.image import encode_png
from hogan.utils.io import atomic_write_bytes

__all__ = ["RunLogger", "sample_grid_png", "console_line"]


def sample_grid_png(src, coarse, fake, real, m_h=None, m_f=None, max_rows: int = 4) -> bytes:
    """PNG bytes of a grid, one row per sample: source | coarse target | generated | ground truth |
    M_h | M_f. Images ``(B, 3, H, W)`` in [-1, 1], masks ``(B, 1, H, W)`` in [0, 1] (optional)."""
    rows: List[torch.Tensor] = []
    for b in range(min(max_rows, src.shape[0])):
        row = [(src[b] + 1) / 2, (coarse[b] + 1) / 2, (fake[b] + 1) / 2, (real[b] + 1) / 2]
        for m in (m_h, m_f):
            if m is not None:
                row.append(m[b].expand(3, -1, -1))
        rows.append(torch.cat([t.detach().float().cpu() for t in row], dim=2))
    return encode_png(torch.cat(rows, dim=1), value_range=(0, 1))


def console_line(record: Dict[str, float], total_steps: int) -> str:
    """The console status line of a ``stats.jsonl`` record."""
    r = record
    return (f"step {r['step']}/{total_steps} ep {r['epoch']} | G {r['loss/total']:.3f} "
            f"(adv {r['loss/adv']:.3f} rec {r['loss/rec']:.3f} perc {r['loss/perc']:.3f} "
            f"mask {r['loss/mask']:.3f} l1 {r['loss/l1']:.3f} hole {r['loss/hole']:.3f}) D {r['loss/d']:.3f} | "
            f"lr {r['lr']:.2e} | {r['time/step_s']:.2f} s/step, maps {100 * r['time/maps_share']:.1f}%")


class RunLogger:
    """Writes a run's logs under ``out_dir``.

    Args:
        out_dir: the run folder (``stats.jsonl``, ``samples/``, ``tb/``).
        enabled: False on every rank but 0 (then nothing is written).
        tensorboard: also write TensorBoard scalars (needs the ``tensorboard`` package).
    """

    def __init__(self, out_dir: str, enabled: bool = True, tensorboard: bool = False):
        self.out_dir, self.enabled = out_dir, enabled
        self.stats_path = os.path.join(out_dir, "stats.jsonl")
        self.writer = None
        if not enabled:
            return
        os.makedirs(os.path.join(out_dir, "samples"), exist_ok=True)
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError as exc:
                raise ImportError("train.tensorboard=true needs the tensorboard package: pip install tensorboard") from exc
            self.writer = SummaryWriter(os.path.join(out_dir, "tb"))

    def log(self, record: Dict[str, float], total_steps: int, write=print) -> None:
        """Append ``record`` to ``stats.jsonl``, show its console line with ``write`` and send its
        scalars to TensorBoard."""
        if not self.enabled:
            return
        with open(self.stats_path, "a") as fh:
            fh.write(json.dumps(record) + "\n")
        write(console_line(record, total_steps))
        if self.writer is not None:
            for k, v in record.items():
                if isinstance(v, (int, float)) and k not in ("step", "epoch"):
                    self.writer.add_scalar(k, v, record["step"])

    def samples(self, step: int, inputs, output, target) -> Optional[str]:
        """Write the sample grid of a batch (``GeneratorInputs``, ``GeneratorOutput``, the real
        target ``(B, 3, H, W)`` in [-1, 1]) as ``samples/step_XXXXXXX.png``; returns its path."""
        if not self.enabled:
            return None
        png = sample_grid_png(inputs.src_image, inputs.tgt.coarse, output.image.float(), target, output.M_h, output.M_f)
        path = os.path.join(self.out_dir, "samples", f"step_{step:07d}.png")
        atomic_write_bytes(path, png)
        return path

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None
