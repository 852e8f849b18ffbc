"""The training loop: G and D steps over resumable, seeded epochs.

One iteration = build the surface maps of a batch of pairs (no gradients) -> generator forward
(target and source reconstruction) -> generator objective (Eq. 10 plus the mask terms,
:func:`hogan.losses.objective.compute_generator_losses`) and Adam step -> discriminator objective
(Eq. 8, :func:`~hogan.losses.objective.compute_discriminator_loss`) on the real and the detached
generated target and Adam step.

What the loop does not do itself: data and assets come from :mod:`hogan.data.factory` and
:meth:`hogan.pipeline.GeometryPipeline.from_config`, the file formats from
:mod:`hogan.training.checkpoint`, the logs from :mod:`hogan.training.logging`, the processes from
:mod:`hogan.training.distributed`.

Reproducibility: the data order comes from :class:`EpochSampler` (a permutation seeded by
``(seed, epoch)``), pairs from :class:`hogan.data.pairs.PairDataset` (seeded by ``(seed, epoch,
index)``), the learning rate is a function of the step; a checkpoint stores models, optimisers,
step, epoch, position in the epoch, RNG states and the resolved config, so a resumed run
continues exactly as the uninterrupted one (same losses and weights on the same device).
"""
from __future__ import annotations

import logging
import math
import os
import random
import time
from dataclasses import dataclass
from typing import Dict, Iterator, List, Optional

import numpy as np
import torch
from torch.utils.data import DataLoader, Sampler

from hogan.config import ExperimentConfig
from hogan.training import checkpoint as ckpt_format
from hogan.training.distributed import barrier, setup_processes, wrap_ddp
from hogan.training.logging import RunLogger
from hogan.utils.errors import ConfigError, HoganError
from hogan.utils.io import atomic_write_bytes

__all__ = ["EpochSampler", "Trainer", "TrainState", "lr_at", "NonFiniteLossError"]

log = logging.getLogger("hogan.train")


class NonFiniteLossError(HoganError, RuntimeError):
    """A loss or the weights became NaN or infinite; training stops, no checkpoint or export with
    non-finite weights is written, and ``latest.json`` names the newest checkpoint that trained on."""


class EpochSampler(Sampler):
    """Deterministic, resumable, rank-aware sampler.

    Epoch ``e`` uses ``torch.randperm(n)`` drawn from a generator seeded with ``seed * 1000003 +
    e``; the permutation is padded (by wrapping) to a multiple of ``world`` and rank ``r`` takes
    every ``world``-th index from position ``r``. ``start`` skips the first ``start`` indices of
    this rank's share (resume inside an epoch).
    """

    def __init__(self, n: int, seed: int = 0, rank: int = 0, world: int = 1, shuffle: bool = True):
        if n < 1:
            raise ValueError("EpochSampler needs a non-empty dataset")
        self.n, self.seed, self.rank, self.world, self.shuffle = n, seed, rank, world, shuffle
        self.epoch = 0
        self.start = 0

    def set_epoch(self, epoch: int, start: int = 0) -> None:
        self.epoch, self.start = int(epoch), int(start)

    def _share(self) -> List[int]:
        if self.shuffle:
            g = torch.Generator().manual_seed(self.seed * 1000003 + self.epoch)
            order = torch.randperm(self.n, generator=g).tolist()
        else:
            order = list(range(self.n))
        total = int(math.ceil(self.n / self.world)) * self.world
        order = (order * (total // self.n + 1))[:total]
        return order[self.rank::self.world]

    def __iter__(self) -> Iterator[int]:
        return iter(self._share()[self.start:])

    def __len__(self) -> int:
        return int(math.ceil(self.n / self.world)) - self.start


def lr_at(step: int, total: int, lr: float, final_lr: float, decay_start: float) -> float:
    """Constant ``lr`` for the first ``decay_start`` fraction of ``total`` steps, then linear to ``final_lr``."""
    start = decay_start * total
    if step < start or total <= start:
        return lr
    frac = min(1.0, (step - start) / max(1e-9, total - start))
    return lr + (final_lr - lr) * frac


def _seed_all(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % (2 ** 32))
    torch.manual_seed(seed)


@dataclass
class TrainState:
    step: int = 0
    epoch: int = 0
    pos: int = 0  # samples of this rank consumed in the current epoch


class Trainer:
    """Builds everything from an :class:`~hogan.config.ExperimentConfig` and runs training.

    Args:
        cfg: the resolved experiment.
        resume: a checkpoint path, ``"latest"`` (the run folder's newest checkpoint) or None.
        progress: show a tqdm bar (rank 0 only).
    """

    def __init__(self, cfg: ExperimentConfig, resume: Optional[str] = None, progress: bool = True):
        from hogan.data.factory import build_pair_dataset
        from hogan.losses.perceptual import PerceptualLoss
        from hogan.models import PatchDiscriminator, build_generator, count_parameters
        from hogan.pipeline import GeometryPipeline

        self.cfg = cfg
        self.proc = setup_processes(cfg.train.device)
        self.world, self.rank, self.device = self.proc.world, self.proc.rank, self.proc.device
        self.is_main = self.proc.is_main
        self.progress = progress and self.is_main
        self.out_dir = cfg.train.out_dir
        self.ckpt_dir = os.path.join(self.out_dir, "checkpoints")
        if cfg.train.deterministic:
            torch.use_deterministic_algorithms(True, warn_only=True)
            torch.backends.cudnn.benchmark = False
        _seed_all(cfg.train.seed)

        # Data and geometry (rank 0 generates the synthetic set if needed; the others then read it).
        if self.is_main:
            self.base, self.pairs = build_pair_dataset(cfg.data, "train", seed=cfg.train.seed)
        barrier(self.proc)
        if not self.is_main:
            self.base, self.pairs = build_pair_dataset(cfg.data, "train", seed=cfg.train.seed)
        self.pipeline = GeometryPipeline.from_config(cfg.data, base=self.base, device=self.device)
        self.sampler = EpochSampler(len(self.pairs), seed=cfg.train.seed, rank=self.rank, world=self.world)
        self.batch_size = cfg.optim.batch_size
        self.steps_per_epoch = len(self.sampler) // self.batch_size
        if self.steps_per_epoch < 1:
            raise ValueError(f"{len(self.pairs)} pairs / {self.world} processes is less than one batch of {self.batch_size}")
        self.total_steps = cfg.train.max_steps or cfg.optim.epochs * self.steps_per_epoch

        # Networks (same seed on every rank, so DDP starts from identical weights).
        torch.manual_seed(cfg.train.seed)
        self.G = build_generator(cfg.model.generator).to(self.device)
        self.D = PatchDiscriminator(cfg.model.discriminator).to(self.device)
        self.perceptual = PerceptualLoss(cfg.loss.perceptual).to(self.device)
        self.opt_g = torch.optim.Adam(self.G.parameters(), lr=cfg.optim.lr, betas=cfg.optim.betas)
        self.opt_d = torch.optim.Adam(self.D.parameters(), lr=cfg.optim.lr, betas=cfg.optim.betas)
        self.G_train, self.D_train = wrap_ddp(self.G, self.proc), wrap_ddp(self.D, self.proc)
        self.amp = cfg.train.amp and self.device.type == "cuda"
        self.state = TrainState()
        self.param_counts = {"generator": count_parameters(self.G), "discriminator": count_parameters(self.D)}
        self._last = None
        self._unconfirmed: Optional[str] = None  # a checkpoint this process wrote that no finite step followed yet

        # The run folder: validate first (a resume, or a folder without another run), write after.
        if self.is_main:
            removed = ckpt_format.remove_stale_temp_files(self.out_dir, self.ckpt_dir, os.path.join(self.out_dir, "samples"))
            for path in removed:
                log.warning("removed %s, left by an interrupted write", path)
        if resume is not None:
            path, ck = ckpt_format.resolve_resume(self.ckpt_dir, resume)
            self._restore(ckpt_format.check_resumable(ck, path, cfg, self.world, self.G.state_dict().keys()), path)
        else:
            held = ckpt_format.existing_run(self.out_dir)
            if held is not None:
                raise ConfigError(f"train.out_dir={self.out_dir} already holds a run ({held}); continue it with "
                                  f"--resume, or give a new train.out_dir")
        if self.is_main:
            os.makedirs(self.ckpt_dir, exist_ok=True)
            atomic_write_bytes(os.path.join(self.out_dir, "config.yaml"), cfg.to_yaml().encode())
        self.logger = RunLogger(self.out_dir, enabled=self.is_main, tensorboard=cfg.train.tensorboard)

    # -- checkpoints (formats: hogan.training.checkpoint) ---------------------------------------
    def _check_finite_weights(self, what: str) -> None:
        bad = ckpt_format.non_finite_entries(self.G.state_dict()) + ckpt_format.non_finite_entries(self.D.state_dict())
        if bad:
            raise NonFiniteLossError(self._stop_message(f"non-finite weights ({', '.join(bad[:3])}) at step "
                                                        f"{self.state.step}; the {what} was not written"))

    def save_checkpoint(self) -> Optional[str]:
        """Write ``checkpoints/step_XXXXXXX.pt`` and ``latest.json`` (rank 0); prune old ones.

        Raises:
            NonFiniteLossError: the weights hold NaN / infinity (nothing is written).
        """
        self._check_finite_weights("checkpoint")
        if not self.is_main:
            return None
        payload = ckpt_format.checkpoint_payload(
            self.cfg, step=self.state.step, epoch=self.state.epoch, pos=self.state.pos, world_size=self.world,
            generator=self.G, discriminator=self.D, opt_g=self.opt_g, opt_d=self.opt_d, param_counts=self.param_counts)
        path = ckpt_format.save_checkpoint(self.ckpt_dir, payload, self.cfg.train.keep_last)
        self._unconfirmed = path
        return path

    def load_checkpoint(self, path: str) -> None:
        """Restore models, optimisers, position and RNG states from a checkpoint of this run's config."""
        ck = ckpt_format.check_resumable(ckpt_format.read_payload(path, map_location=self.device), path, self.cfg,
                                         self.world, self.G.state_dict().keys())
        self._restore(ck, path)

    def _restore(self, ck, path: str) -> None:
        self.G.load_state_dict(ck["generator"])
        self.D.load_state_dict(ck["discriminator"])
        self.opt_g.load_state_dict(ck["opt_g"])
        self.opt_d.load_state_dict(ck["opt_d"])
        self.state = TrainState(step=ck["step"], epoch=ck["epoch"], pos=ck["pos"])
        ckpt_format.set_rng_state(ck["rng"])
        if self.is_main:
            log.info("resumed from %s at step %d", path, self.state.step)

    def _set_aside_unconfirmed(self) -> Optional[str]:
        """After a non-finite step: the checkpoint written just before it (its weights led there) is
        renamed ``<name>.nonfinite`` and ``latest.json`` names the newest remaining checkpoint."""
        bad, self._unconfirmed = self._unconfirmed, None
        if not self.is_main or bad is None or not os.path.isfile(bad):
            return None
        os.replace(bad, bad + ".nonfinite")
        remaining = ckpt_format.checkpoint_files(self.ckpt_dir)
        ckpt_format.point_latest_at(self.ckpt_dir, remaining[-1][1] if remaining else None)
        return bad + ".nonfinite"

    def _stop_message(self, what: str) -> str:
        remaining = ckpt_format.checkpoint_files(self.ckpt_dir) if os.path.isdir(self.ckpt_dir) else []
        kept = (f"the newest checkpoint that trained on, {remaining[-1][1]}, is kept (latest.json names it)"
                if remaining else f"no checkpoint of this run in {self.ckpt_dir} is usable")
        return f"{what}. Training stopped; {kept}. Try a lower optim.lr or train.amp=false."

    def export(self, path: Optional[str] = None) -> Optional[str]:
        """Write the light inference file ``export.pt`` (see :mod:`hogan.training.checkpoint`).

        Raises:
            NonFiniteLossError: the generator's weights hold NaN / infinity (nothing is written).
        """
        self._check_finite_weights("export")
        if not self.is_main:
            return None
        from hogan.utils.io import atomic_torch_save

        path = path or os.path.join(self.out_dir, "export.pt")
        payload = ckpt_format.export_payload(self.cfg.to_dict(), self.G.state_dict(), self.state.step,
                                             self.pipeline.object_names, half=self.cfg.train.export_half)
        bad = ckpt_format.non_finite_entries(payload["generator"])
        if bad:  # finite float32 weights beyond float16's range (65504) become infinite in a half export
            raise NonFiniteLossError(self._stop_message(
                f"the exported generator weights overflow float16 ({', '.join(bad[:3])}) at step {self.state.step}; "
                f"{path} was not written (train.export_half=false keeps float32)"))
        atomic_torch_save(payload, path)
        return path

    # -- one step -------------------------------------------------------------------------------
    def _lr(self) -> float:
        o = self.cfg.optim
        return lr_at(self.state.step, self.total_steps, o.lr, o.final_lr, o.decay_start)

    def train_step(self, batch) -> Dict[str, float]:
        """One G step and one D step on a collated pair batch; returns the step's scalars."""
        from hogan.losses import objective
        from hogan.models import pose_condition

        lr = self._lr()
        for opt in (self.opt_g, self.opt_d):
            for group in opt.param_groups:
                group["lr"] = lr
        t0 = time.perf_counter()
        inputs, maps = self.pipeline.generator_inputs(batch, aux_hole=self.cfg.loss.lambda_hole > 0)
        target = batch["tgt"]["image"].to(self.device).float()
        t_maps = time.perf_counter() - t0
        self.G_train.train()
        self.D_train.train()
        with torch.autocast(device_type=self.device.type, dtype=torch.bfloat16, enabled=self.amp):
            out = self.G_train(inputs)
            g_losses = objective.compute_generator_losses(out, inputs, target, self.D, self.perceptual, self.cfg.loss)
        if not torch.isfinite(g_losses["total"]):
            raise NonFiniteLossError(self._nan_message("generator", g_losses))

        self.opt_g.zero_grad(set_to_none=True)
        g_losses["total"].backward()
        self.opt_g.step()
        with torch.autocast(device_type=self.device.type, dtype=torch.bfloat16, enabled=self.amp):
            d_losses = objective.compute_discriminator_loss(self.D_train, target, out.image, pose_condition(inputs.tgt),
                                                            self.cfg.loss)
        if not torch.isfinite(d_losses["total"]):
            raise NonFiniteLossError(self._nan_message("discriminator", d_losses))
        self.opt_d.zero_grad(set_to_none=True)
        d_losses["total"].backward()
        self.opt_d.step()
        self._unconfirmed = None  # a finite step followed the last checkpoint
        stats = {f"loss/{k}": float(v.detach()) for k, v in g_losses.items()}
        stats["loss/d"] = float(d_losses["total"].detach())
        stats["lr"] = lr
        stats["time/maps_s"] = t_maps
        self._last = (batch, inputs, out, target)
        return stats

    def _nan_message(self, which: str, losses: Dict[str, torch.Tensor]) -> str:
        vals = {k: round(float(v.detach()), 6) for k, v in losses.items()}
        moved = self._set_aside_unconfirmed()
        note = f"; {moved[:-len('.nonfinite')]}, written just before, was renamed {os.path.basename(moved)}" if moved else ""
        return self._stop_message(f"non-finite {which} loss at step {self.state.step + 1}: {vals}{note}")

    def write_samples(self) -> Optional[str]:
        """The sample grid of the last training batch (rank 0)."""
        if self._last is None:
            return None
        _, inputs, out, target = self._last
        return self.logger.samples(self.state.step, inputs, out, target)

    # -- the loop -------------------------------------------------------------------------------
    def fit(self, stop_after: Optional[int] = None) -> Dict[str, float]:
        """Train until ``total_steps`` (or until ``stop_after`` more steps, leaving a checkpoint to
        resume from, as an interruption would); returns the last logged stats."""
        from tqdm import tqdm

        from hogan.data import collate_pairs

        cfg = self.cfg
        if self.is_main:
            log.info("parameters: generator %.2f M, discriminator %.2f M", self.param_counts["generator"] / 1e6,
                     self.param_counts["discriminator"] / 1e6)
            print(f"[hogan] generator {self.param_counts['generator'] / 1e6:.2f} M parameters, discriminator "
                  f"{self.param_counts['discriminator'] / 1e6:.2f} M; {len(self.pairs)} training pairs, "
                  f"{self.steps_per_epoch} steps/epoch, {self.total_steps} steps on {self.device} "
                  f"(world size {self.world})", flush=True)
        bar = tqdm(total=self.total_steps, initial=self.state.step, desc="train", unit="step", disable=not self.progress)
        last: Dict[str, float] = {}
        acc: Dict[str, float] = {}
        n_acc = 0
        t_window = time.perf_counter()
        end = self.total_steps if stop_after is None else min(self.total_steps, self.state.step + stop_after)
        while self.state.step < end:
            self.pairs.set_epoch(self.state.epoch)
            self.sampler.set_epoch(self.state.epoch, start=self.state.pos)
            loader = DataLoader(self.pairs, batch_size=self.batch_size, sampler=self.sampler, drop_last=True,
                                collate_fn=collate_pairs, num_workers=cfg.data.num_workers, persistent_workers=False)
            for batch in loader:
                t_step = time.perf_counter()
                stats = self.train_step(batch)
                stats["time/step_s"] = time.perf_counter() - t_step
                self.state.step += 1
                self.state.pos += self.batch_size
                for k, v in stats.items():
                    acc[k] = acc.get(k, 0.0) + v
                n_acc += 1
                bar.update(1)
                step = self.state.step
                if step % cfg.train.log_every == 0 or step == self.total_steps:
                    last = {k: v / n_acc for k, v in acc.items()}
                    elapsed = time.perf_counter() - t_window
                    last["samples_per_s"] = n_acc * self.batch_size * self.world / max(elapsed, 1e-9)
                    last["time/maps_share"] = last["time/maps_s"] / max(last["time/step_s"], 1e-9)
                    self.logger.log({"step": step, "epoch": self.state.epoch, **last}, self.total_steps, bar.write)
                    acc, n_acc = {}, 0
                    t_window = time.perf_counter()
                if cfg.train.sample_every and step % cfg.train.sample_every == 0:
                    self.write_samples()
                if step % cfg.train.ckpt_every == 0 and step < end:
                    self.save_checkpoint()
                if step >= end:
                    break
            else:  # the epoch ran out (not stopped by total_steps)
                self.state.epoch += 1
                self.state.pos = 0
        bar.close()
        self.save_checkpoint()
        self.write_samples()
        if self.state.step >= self.total_steps:
            self.export()
        self.logger.close()
        return last
