"""The training loop: data, geometry, G and D steps, logging, checkpoints, exact resume, DDP.

One iteration = build the surface maps of a batch of pairs (no gradients) -> generator forward
(target and source reconstruction) -> generator loss (Eq. 10 + mask terms) and Adam step ->
discriminator loss (Eq. 8) on the real and the detached generated target and Adam step.

Reproducibility: the data order comes from :class:`EpochSampler` (a permutation seeded by
``(seed, epoch)``), pairs from :class:`hogan.data.pairs.PairDataset` (seeded by ``(seed, epoch,
index)``), the learning rate is a function of the step; a checkpoint stores models, optimisers,
step, epoch, position in the epoch, RNG states and the resolved config, so a resumed run
continues exactly as the uninterrupted one (same losses and weights on the same device).
"""
from __future__ import annotations

import dataclasses
import io
import json
import logging
import math
import os
import random
import time
from dataclasses import dataclass
from typing import Any, Dict, Iterator, List, Optional, Tuple

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, Sampler

from hogan.training.config import ExperimentConfig
from hogan.utils.io import atomic_torch_save, atomic_write_bytes

__all__ = ["EpochSampler", "Trainer", "lr_at", "build_assets", "build_pair_dataset", "CHECKPOINT_FORMAT",
           "EXPORT_FORMAT", "NonFiniteLossError"]

CHECKPOINT_FORMAT = 1
EXPORT_FORMAT = 1
log = logging.getLogger("hogan.train")


class NonFiniteLossError(RuntimeError):
    """A loss became NaN or infinite; training stops and the last good checkpoint is kept."""


# ----------------------------------------------------------------------------------------------
# data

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


def build_pair_dataset(cfg: ExperimentConfig, split: str = "train", mode: str = "random"):
    """The frame dataset of ``cfg.data`` for ``split`` and the pair dataset over it."""
    from hogan.data import PairDataset, build_dataset

    args = dict(cfg.data.args)
    args.setdefault("image_size", cfg.data.image_size)
    base = build_dataset(cfg.data.name, split=split, **args)
    if getattr(base, "image_size", cfg.data.image_size) != cfg.data.image_size:
        raise ValueError(f"data.image_size={cfg.data.image_size} but the dataset has {base.image_size}")
    pairs = None
    if mode == "fixed":
        from hogan.data import load_pairs

        path = getattr(base, "test_pairs_path", None)
        if path is None or not os.path.isfile(path):
            raise FileNotFoundError(f"the {cfg.data.name} dataset has no fixed test pair list")
        pairs, _ = load_pairs(path)
    return base, PairDataset(base, mode=mode, pairs=pairs, seed=cfg.train.seed, repeats=cfg.data.repeats)


def build_assets(cfg: ExperimentConfig, base=None):
    """The hand model and the ``{name: ObjectMesh}`` objects the surface atlas needs."""
    from hogan.hand import load_hand_model

    data = cfg.data
    if data.name == "synthetic":
        from hogan.objects.procedural import load_procedural_object

        info = getattr(base, "info", None)
        names = list(data.objects) or (info["objects"] if info else [])
        if not names:
            from hogan.objects.procedural import list_procedural_objects

            names = list_procedural_objects()
        if info:
            max_faces = info["config"]["obj_max_faces"]
        else:
            from hogan.data.synthetic import SyntheticConfig

            max_faces = data.args.get("obj_max_faces", SyntheticConfig().obj_max_faces)
        objects = {n: load_procedural_object(n, max_faces=max_faces) for n in names}
        hand = load_hand_model(info["hand_model"] if info else data.hand_model)
    else:
        from hogan.objects.ycb import load_ycb_object

        names = list(data.objects)
        if not names and base is not None:
            names = sorted({base[i]["obj_name"] for i in range(0, len(base), max(1, len(base) // 200))})
        if not names:
            raise ValueError("data.objects is empty and no dataset was given to list the objects")
        ycb_root = os.path.expandvars(data.ycb_root) if data.ycb_root else None
        objects = {n: load_ycb_object(n, root=ycb_root, max_faces=data.obj_max_faces) for n in names}
        hand_path = os.path.expandvars(data.hand_model)
        if "$" in hand_path:
            raise ValueError(f"data.hand_model={data.hand_model!r}: set the environment variable it names "
                             f"(the MANO folder holding MANO_RIGHT.pkl) or give the path directly")
        hand = load_hand_model(hand_path, use_pca=False, flat_hand_mean=True)
    return hand, objects


# ----------------------------------------------------------------------------------------------
# helpers

def lr_at(step: int, total: int, lr: float, final_lr: float, decay_start: float) -> float:
    """Constant ``lr`` for the first ``decay_start`` fraction of ``total`` steps, then linear to ``final_lr``."""
    start = decay_start * total
    if step < start or total <= start:
        return lr
    frac = min(1.0, (step - start) / max(1e-9, total - start))
    return lr + (final_lr - lr) * frac


def _rng_state() -> Dict[str, Any]:
    state = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _generator_config_changes(stored: Dict[str, Any], current) -> Dict[str, Tuple[Any, Any]]:
    """Fields whose value in a checkpoint's resolved generator config differs from ``current``'s.

    A field missing from ``stored`` (written before the field existed) had the dataclass default
    then. Returns ``{name: (stored value, current value)}``."""
    if not stored:
        return {}
    defaults = {f.name: f.default for f in dataclasses.fields(type(current))}
    now = current.to_dict()
    return {k: (stored.get(k, defaults[k]), v) for k, v in now.items() if stored.get(k, defaults[k]) != v}


def _set_rng_state(state: Dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _seed_all(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % (2 ** 32))
    torch.manual_seed(seed)


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    if name == "auto":
        return torch.device(f"cuda:{local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError(f"train.device={name} but CUDA is not available; use device=cpu or auto")
    return dev


def _to_uint8_grid(rows: List[List[torch.Tensor]]) -> bytes:
    from PIL import Image

    tiles = []
    for row in rows:
        tiles.append(torch.cat([t.detach().float().cpu() for t in row], dim=2))
    grid = torch.cat(tiles, dim=1)  # (3, rows*H, cols*W) in [0, 1]
    arr = (grid.clamp(0, 1).permute(1, 2, 0).numpy() * 255 + 0.5).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG")
    return buf.getvalue()


def sample_grid_png(src, coarse, fake, real, m_h=None, m_f=None, max_rows: int = 4) -> bytes:
    """PNG bytes of a grid: one row per sample, columns source | coarse target | generated |
    ground truth | M_h | M_f (images given in [-1, 1], masks in [0, 1])."""
    rows = []
    for b in range(min(max_rows, src.shape[0])):
        row = [(src[b] + 1) / 2, (coarse[b] + 1) / 2, (fake[b] + 1) / 2, (real[b] + 1) / 2]
        for m in (m_h, m_f):
            if m is not None:
                row.append(m[b].expand(3, -1, -1))
        rows.append(row)
    return _to_uint8_grid(rows)


# ----------------------------------------------------------------------------------------------

@dataclass
class TrainState:
    step: int = 0
    epoch: int = 0
    pos: int = 0  # samples of this rank consumed in the current epoch


class Trainer:
    """Builds everything from an :class:`ExperimentConfig` and runs training.

    Args:
        cfg: the experiment.
        resume: a checkpoint path, ``"latest"`` (the run folder's newest checkpoint) or None.
        progress: show a tqdm bar (rank 0 only).
    """

    def __init__(self, cfg: ExperimentConfig, resume: Optional[str] = None, progress: bool = True):
        from hogan.losses.perceptual import PerceptualLoss
        from hogan.models import PatchDiscriminator, build_generator, count_parameters
        from hogan.pipeline import GeometryPipeline

        self.cfg = cfg
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        self.device = resolve_device(cfg.train.device, self.local_rank)
        if self.world > 1 and not dist.is_initialized():
            backend = "nccl" if self.device.type == "cuda" else "gloo"
            if self.device.type == "cuda":
                torch.cuda.set_device(self.device)
            dist.init_process_group(backend=backend)
        self.is_main = self.rank == 0
        self.progress = progress and self.is_main
        self.out_dir = cfg.train.out_dir
        self.ckpt_dir = os.path.join(self.out_dir, "checkpoints")
        if cfg.train.deterministic:
            torch.use_deterministic_algorithms(True, warn_only=True)
            torch.backends.cudnn.benchmark = False
        _seed_all(cfg.train.seed)

        # Data and geometry.
        if self.is_main or self.world == 1:
            self.base, self.pairs = build_pair_dataset(cfg, "train")
        if self.world > 1:
            dist.barrier()  # rank 0 generated the synthetic set (if needed); the others read it
            if not self.is_main:
                self.base, self.pairs = build_pair_dataset(cfg, "train")
        hand, objects = build_assets(cfg, self.base)
        self.pipeline = GeometryPipeline(hand, objects, device=self.device, **cfg.data.pipeline_kwargs())
        self.sampler = EpochSampler(len(self.pairs), seed=cfg.train.seed, rank=self.rank, world=self.world)
        self.batch_size = cfg.optim.batch_size
        self.steps_per_epoch = len(self.sampler) // self.batch_size
        if self.steps_per_epoch < 1:
            raise ValueError(f"{len(self.pairs)} pairs / {self.world} processes is less than one batch of {self.batch_size}")
        self.total_steps = cfg.train.max_steps or cfg.optim.epochs * self.steps_per_epoch

        # Networks (same seed on every rank, so DDP starts from identical weights).
        torch.manual_seed(cfg.train.seed)
        gcfg, dcfg = cfg.model.build_configs()
        self.gen_config, self.disc_config = gcfg, dcfg
        self.G = build_generator(gcfg).to(self.device)
        self.D = PatchDiscriminator(dcfg).to(self.device)
        self.loss_cfg = cfg.loss_config()
        self.perceptual = PerceptualLoss(self.loss_cfg.perceptual).to(self.device)
        self.opt_g = torch.optim.Adam(self.G.parameters(), lr=cfg.optim.lr, betas=cfg.optim.betas)
        self.opt_d = torch.optim.Adam(self.D.parameters(), lr=cfg.optim.lr, betas=cfg.optim.betas)
        self.G_train, self.D_train = self.G, self.D
        if self.world > 1:
            from torch.nn.parallel import DistributedDataParallel as DDP

            ids = [self.device.index] if self.device.type == "cuda" else None
            self.G_train = DDP(self.G, device_ids=ids)
            self.D_train = DDP(self.D, device_ids=ids)
        self.amp = cfg.train.amp and self.device.type == "cuda"
        self.state = TrainState()
        self.param_counts = {"generator": count_parameters(self.G), "discriminator": count_parameters(self.D)}
        self.writer = None
        if self.is_main:
            os.makedirs(self.ckpt_dir, exist_ok=True)
            os.makedirs(os.path.join(self.out_dir, "samples"), exist_ok=True)
            atomic_write_bytes(os.path.join(self.out_dir, "config.yaml"), cfg.to_yaml().encode())
            if cfg.train.tensorboard:
                try:
                    from torch.utils.tensorboard import SummaryWriter
                except ImportError as exc:
                    raise ImportError("train.tensorboard=true needs the tensorboard package: pip install tensorboard") from exc
                self.writer = SummaryWriter(os.path.join(self.out_dir, "tb"))
        if resume is not None:
            self.load_checkpoint(self._resolve_resume(resume))

    # -- checkpoints ------------------------------------------------------------------------
    def _resolve_resume(self, resume: str) -> str:
        if resume != "latest":
            if not os.path.isfile(resume):
                raise FileNotFoundError(f"--resume {resume}: no such checkpoint file")
            return resume
        latest = os.path.join(self.ckpt_dir, "latest.json")
        if not os.path.isfile(latest):
            raise FileNotFoundError(f"--resume latest: no checkpoint in {self.ckpt_dir} (no latest.json)")
        with open(latest) as fh:
            return os.path.join(self.ckpt_dir, json.load(fh)["file"])

    def checkpoint_dict(self) -> Dict[str, Any]:
        import hogan

        return {
            "format": "hogan-checkpoint", "format_version": CHECKPOINT_FORMAT, "hogan_version": hogan.__version__,
            "config": self.cfg.to_dict(), "step": self.state.step, "epoch": self.state.epoch, "pos": self.state.pos,
            "world_size": self.world, "generator_config": self.gen_config.to_dict(),
            "generator": self.G.state_dict(), "discriminator": self.D.state_dict(),
            "opt_g": self.opt_g.state_dict(), "opt_d": self.opt_d.state_dict(), "rng": _rng_state(),
            "param_counts": self.param_counts,
        }

    def save_checkpoint(self) -> Optional[str]:
        """Write ``checkpoints/step_XXXXXXX.pt`` and ``latest.json`` atomically (rank 0); prune old ones."""
        if not self.is_main:
            return None
        name = f"step_{self.state.step:07d}.pt"
        path = os.path.join(self.ckpt_dir, name)
        atomic_torch_save(self.checkpoint_dict(), path)
        atomic_write_bytes(os.path.join(self.ckpt_dir, "latest.json"), json.dumps({"file": name, "step": self.state.step}).encode())
        kept = sorted(f for f in os.listdir(self.ckpt_dir) if f.startswith("step_") and f.endswith(".pt"))
        for old in kept[:-self.cfg.train.keep_last]:
            os.unlink(os.path.join(self.ckpt_dir, old))
        return path

    def load_checkpoint(self, path: str) -> None:
        ck = torch.load(path, map_location=self.device, weights_only=False)
        if ck.get("format") != "hogan-checkpoint" or ck.get("format_version") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path} is not a hogan checkpoint of format {CHECKPOINT_FORMAT}")
        if ck["config"]["model"] != self.cfg.to_dict()["model"]:
            raise ValueError(f"{path} was trained with model config {ck['config']['model']}, not {self.cfg.to_dict()['model']}")
        if ck.get("world_size", 1) != self.world:
            raise ValueError(f"{path} was written by {ck.get('world_size')} processes; resume with the same number")
        changed = _generator_config_changes(ck.get("generator_config", {}), self.gen_config)
        if changed:
            fix = " ".join(f"model.generator.{k}={str(old).lower() if isinstance(old, bool) else old}"
                           for k, (old, _) in changed.items())
            raise ValueError(f"{path} was trained with a generator that this version builds differently from the "
                             f"same model config ({', '.join(f'{k}: {o!r} then, {n!r} now' for k, (o, n) in changed.items())}); "
                             f"to resume it, add the overrides: {fix}")
        have, want = set(ck["generator"]), set(self.G.state_dict())
        if have != want:
            raise ValueError(f"{path}: its generator weights do not fit the generator this version builds from the "
                             f"same model config (missing {sorted(want - have)[:5]}, unexpected "
                             f"{sorted(have - want)[:5]}); it was probably written by an older version — with "
                             f"model.generator.refine_coarse=false if it predates that option")
        self.G.load_state_dict(ck["generator"])
        self.D.load_state_dict(ck["discriminator"])
        self.opt_g.load_state_dict(ck["opt_g"])
        self.opt_d.load_state_dict(ck["opt_d"])
        self.state = TrainState(step=ck["step"], epoch=ck["epoch"], pos=ck["pos"])
        _set_rng_state(ck["rng"])
        if self.is_main:
            log.info("resumed from %s at step %d", path, self.state.step)

    def export(self, path: Optional[str] = None) -> Optional[str]:
        """Write the light inference file ``export.pt`` (generator weights, configs) for the tools."""
        if not self.is_main:
            return None
        import hogan

        path = path or os.path.join(self.out_dir, "export.pt")
        sd = self.G.state_dict()
        if self.cfg.train.export_half:
            sd = {k: (v.half() if v.is_floating_point() else v) for k, v in sd.items()}
        payload = {
            "format": "hogan-export", "format_version": EXPORT_FORMAT, "hogan_version": hogan.__version__,
            "generator_config": self.gen_config.to_dict(), "generator": {k: v.cpu() for k, v in sd.items()},
            "config": self.cfg.to_dict(), "step": self.state.step, "objects": self.pipeline.object_names,
        }
        atomic_torch_save(payload, path)
        return path

    # -- one step -------------------------------------------------------------------------------
    def _lr(self) -> float:
        o = self.cfg.optim
        return lr_at(self.state.step, self.total_steps, o.lr, o.final_lr, o.decay_start)

    def train_step(self, batch) -> Dict[str, float]:
        from hogan.losses.gan import d_loss_lsgan
        from hogan.losses.objective import compute_generator_losses
        from hogan.models import pose_condition

        lr = self._lr()
        for opt in (self.opt_g, self.opt_d):
            for group in opt.param_groups:
                group["lr"] = lr
        t0 = time.perf_counter()
        inputs, maps = self.pipeline.generator_inputs(batch, aux_hole=self.loss_cfg.lambda_hole > 0)
        target = batch["tgt"]["image"].to(self.device).float()
        t_maps = time.perf_counter() - t0
        self.G_train.train()
        self.D_train.train()
        with torch.autocast(device_type=self.device.type, dtype=torch.bfloat16, enabled=self.amp):
            out = self.G_train(inputs)
            g_losses = compute_generator_losses(out, inputs, target, self.D, self.perceptual, self.loss_cfg)
        if not torch.isfinite(g_losses["total"]):
            raise NonFiniteLossError(self._nan_message("generator", g_losses))
        self.opt_g.zero_grad(set_to_none=True)
        g_losses["total"].backward()
        self.opt_g.step()
        cond = pose_condition(inputs.tgt)
        with torch.autocast(device_type=self.device.type, dtype=torch.bfloat16, enabled=self.amp):
            # One forward on [real; fake] (InstanceNorm is per sample, so this equals two calls).
            logits = self.D_train(torch.cat([target, out.image.detach()]), torch.cat([cond, cond]))
            real_logits, fake_logits = logits.float().chunk(2)
            d_loss = self.loss_cfg.lambda_d * d_loss_lsgan(real_logits, fake_logits)
        if not torch.isfinite(d_loss):
            raise NonFiniteLossError(self._nan_message("discriminator", {"d": d_loss}))
        self.opt_d.zero_grad(set_to_none=True)
        d_loss.backward()
        self.opt_d.step()
        stats = {f"loss/{k}": float(v.detach()) for k, v in g_losses.items()}
        stats["loss/d"] = float(d_loss.detach())
        stats["lr"] = lr
        stats["time/maps_s"] = t_maps
        self._last = (batch, inputs, out, target)
        return stats

    def _nan_message(self, which: str, losses: Dict[str, torch.Tensor]) -> str:
        vals = {k: float(v.detach()) for k, v in losses.items()}
        return (f"non-finite {which} loss at step {self.state.step}: {vals}. Training stopped; the last good "
                f"checkpoint in {self.ckpt_dir} is kept. Try a lower optim.lr or train.amp=false.")

    def write_samples(self) -> Optional[str]:
        if not self.is_main or getattr(self, "_last", None) is None:
            return None
        batch, inputs, out, target = self._last
        png = sample_grid_png(inputs.src_image, inputs.tgt.coarse, out.image.float(), target, out.M_h, out.M_f)
        path = os.path.join(self.out_dir, "samples", f"step_{self.state.step:07d}.png")
        atomic_write_bytes(path, png)
        return path

    # -- the loop -------------------------------------------------------------------------------
    def fit(self, stop_after: Optional[int] = None) -> Dict[str, float]:
        """Train until ``total_steps`` (or until ``stop_after`` more steps, leaving a checkpoint to
        resume from, as an interruption would); returns the last logged stats."""
        from hogan.data import collate_pairs
        from tqdm import tqdm

        cfg = self.cfg
        if self.is_main:
            log.info("parameters: generator %.2f M, discriminator %.2f M", self.param_counts["generator"] / 1e6,
                     self.param_counts["discriminator"] / 1e6)
            print(f"[hogan] generator {self.param_counts['generator'] / 1e6:.2f} M parameters, discriminator "
                  f"{self.param_counts['discriminator'] / 1e6:.2f} M; {len(self.pairs)} training pairs, "
                  f"{self.steps_per_epoch} steps/epoch, {self.total_steps} steps on {self.device} "
                  f"(world size {self.world})", flush=True)
        stats_path = os.path.join(self.out_dir, "stats.jsonl")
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
                    record = {"step": step, "epoch": self.state.epoch, **last}
                    if self.is_main:
                        with open(stats_path, "a") as fh:
                            fh.write(json.dumps(record) + "\n")
                        line = (f"step {step}/{self.total_steps} ep {self.state.epoch} | G {last['loss/total']:.3f} "
                                f"(adv {last['loss/adv']:.3f} rec {last['loss/rec']:.3f} perc {last['loss/perc']:.3f} "
                                f"mask {last['loss/mask']:.3f} l1 {last['loss/l1']:.3f} hole {last['loss/hole']:.3f}) D {last['loss/d']:.3f} | lr {last['lr']:.2e} | "
                                f"{last['time/step_s']:.2f} s/step, maps {100 * last['time/maps_share']:.1f}%")
                        bar.write(line)
                        if self.writer is not None:
                            for k, v in record.items():
                                if isinstance(v, (int, float)) and k not in ("step", "epoch"):
                                    self.writer.add_scalar(k, v, step)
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
        if self.writer is not None:
            self.writer.close()
        return last
