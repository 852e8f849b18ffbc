"""The experiment config: one YAML file of typed sections, resolved at load time, with CLI overrides.

``python train.py --config configs/synthetic.yaml train.max_steps=200 model.generator.sampler=bilinear``

Sections: ``data`` (:class:`DataConfig`), ``model`` (:class:`ModelConfig`: the typed
:class:`~hogan.models.config.GeneratorConfig` and :class:`~hogan.models.config.DiscriminatorConfig`),
``loss`` (:class:`~hogan.losses.objective.LossConfig`), ``optim`` (:class:`OptimConfig`) and ``train``
(:class:`TrainConfig`). Loading *resolves* everything once: a ``preset`` key is expanded into every
field of the preset, the dataset's keyword arguments (``data.args``) are completed with the
dataset's defaults, so :meth:`ExperimentConfig.to_dict` (written as a run's ``config.yaml`` and
into every checkpoint) holds every resolved field, once, and reloading it builds the same thing.
Unknown keys (in the file or in an override) are errors that list the valid keys, and every value
is checked against its field's type (:func:`hogan.utils.config.config_from_dict`: ``optim.lr=1e-4``
is the float 0.0001, ``train.max_steps=2.5`` an error naming the key, the value and the type). Every
mistake in a config (a file that is not YAML or not a mapping, an unknown key, a wrong type, a
value a section's checks refuse) is a :class:`~hogan.utils.errors.ConfigError`, a ``ValueError``
(those that were ``TypeError`` / ``KeyError`` before are also that).

Command lines mix options and overrides in any order: :class:`~hogan.utils.config.ArgumentParser`
(one line per usage mistake through :func:`hogan.utils.cli.run_cli`; every ``key=value`` token is an
override, any other leftover token an error), re-exported here with :func:`is_override` and
:func:`split_overrides`.

Layer: this module composes the data, models and losses configs and sits beside
:mod:`hogan.pipeline`; inference and training import it, it imports neither.
"""
from __future__ import annotations

import copy
import dataclasses
import os
from dataclasses import dataclass, field
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple

import yaml

from hogan.losses.objective import LossConfig
from hogan.models.config import DiscriminatorConfig, GeneratorConfig
from hogan.utils.config import (  # noqa: F401  (the command-line helpers are re-exported)
    ArgumentParser, ConfigTypeError, as_config_error, config_from_dict, config_section, is_override, split_overrides,
)
from hogan.utils.errors import ConfigError, MissingFileError

__all__ = ["DataConfig", "ModelConfig", "OptimConfig", "TrainConfig", "ExperimentConfig", "load_config",
           "read_config_file", "apply_overrides", "is_override", "split_overrides", "ArgumentParser"]


@dataclass(frozen=True)
class DataConfig:
    """Which dataset, at which size, and how the geometry is built.

    Attributes:
        name: registry name (``synthetic`` | ``ho3d`` | ``dexycb``).
        args: keyword arguments of the dataset class (e.g. ``seed`` or ``root``; the split is set
            by the caller). For ``synthetic`` these are :class:`hogan.data.synthetic.SyntheticConfig`
            fields plus ``root`` / ``cache_root``. Resolved on construction
            (:func:`hogan.data.factory.resolve_dataset_args`): every argument the dataset takes,
            with its default where not given, and ``image_size`` from this config.
        image_size: image side; must agree with the dataset.
        hand_model: ``procedural`` or a MANO path (file or folder) for real data.
        objects: object names for the surface atlas (empty: every object of the dataset).
        ycb_root: YCB models root for real data, used when the dataset knows no root of its own
            (HO-3D's ``ycb_root`` argument, DexYCB's ``<root>/models``); else ``$HOGAN_YCB_ROOT``.
        obj_max_faces: face budget of object meshes in the atlas.
        atlas_size: chart side of the unified surface space.
        bg_dilate: seam band (odd kernel, pixels) by which silhouettes are dilated when masking
            the known background; 1 = none (exact masks, the synthetic set).
        bg_known, hole_fill, hand_fill, inpaint_radius: how the geometry pipeline makes the known
            background mask, the hole's first guess and the hand's unseen texels (see
            :class:`hogan.pipeline.GeometryPipeline`, built from this config by
            :meth:`~hogan.pipeline.GeometryPipeline.from_config`); the defaults are the official forms.
        num_workers: DataLoader workers.
        repeats: pairs drawn per frame and epoch.
    """

    name: str = "synthetic"
    args: Dict[str, Any] = field(default_factory=dict)
    image_size: int = 128
    hand_model: str = "procedural"
    objects: Tuple[str, ...] = ()
    ycb_root: Optional[str] = None
    obj_max_faces: int = 2000
    atlas_size: int = 128
    bg_dilate: int = 9
    bg_known: str = "union"
    hole_fill: str = "push_pull"
    hand_fill: str = "constant"
    inpaint_radius: float = 5.0
    num_workers: int = 0
    repeats: int = 1

    def __post_init__(self):
        object.__setattr__(self, "objects", tuple(self.objects))
        if not isinstance(self.args, Mapping):
            raise TypeError(f"data.args must be a mapping of dataset keyword arguments, got {type(self.args).__name__}")
        if self.image_size < 16:
            raise ValueError(f"data.image_size must be >= 16, got {self.image_size}")
        if self.bg_dilate < 1 or self.bg_dilate % 2 == 0:
            raise ValueError(f"data.bg_dilate must be a positive odd number, got {self.bg_dilate}")
        if self.num_workers < 0 or self.repeats < 1:
            raise ValueError("data.num_workers must be >= 0 and data.repeats >= 1")
        from hogan.pipeline import BG_KNOWN, HAND_FILLS, HOLE_FILLS

        for name, allowed in (("bg_known", BG_KNOWN), ("hole_fill", HOLE_FILLS), ("hand_fill", HAND_FILLS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"data.{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if not (isinstance(self.inpaint_radius, (int, float)) and self.inpaint_radius > 0):
            raise ValueError(f"data.inpaint_radius must be a positive number, got {self.inpaint_radius!r}")
        from hogan.data.factory import resolve_dataset_args

        object.__setattr__(self, "args", resolve_dataset_args(self.name, self.args, self.image_size))


@dataclass(frozen=True)
class ModelConfig:
    """The generator and discriminator configs, typed and resolved.

    In a YAML file or a dict each is a mapping of fields, where a ``preset`` key (``paper`` |
    ``cpu``) selects the starting widths (:meth:`GeneratorConfig.from_dict`); once loaded they are
    the dataclasses themselves, and :meth:`ExperimentConfig.to_dict` writes every field.
    """

    generator: GeneratorConfig = field(default_factory=lambda: GeneratorConfig.preset("cpu"))
    discriminator: DiscriminatorConfig = field(default_factory=lambda: DiscriminatorConfig.preset("cpu"))

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "ModelConfig":
        """From ``{"generator": {...}, "discriminator": {...}}`` (either may be missing: the ``cpu`` preset)."""
        if not isinstance(values, Mapping):
            raise ConfigTypeError(f"model must be a mapping, got {type(values).__name__}")
        unknown = sorted(set(values) - {"generator", "discriminator"}, key=str)
        if unknown:
            raise ConfigError(f"unknown config keys {[f'model.{k}' for k in unknown]}; valid keys of model: "
                              f"['generator', 'discriminator']")
        out = {}
        for name, kind in (("generator", GeneratorConfig), ("discriminator", DiscriminatorConfig)):
            value = values.get(name)
            if value is None:
                value = {"preset": "cpu"}
            if isinstance(value, kind):
                out[name] = value
            elif isinstance(value, Mapping):
                try:
                    with config_section(f"model.{name}", kind):
                        out[name] = kind.from_dict(value)
                except (ValueError, TypeError, KeyError) as exc:
                    raise as_config_error(exc) from exc
            else:
                raise ConfigTypeError(f"model.{name} must be a mapping of {kind.__name__} fields, "
                                      f"got {type(value).__name__}")
        return cls(**out)


@dataclass(frozen=True)
class OptimConfig:
    """Adam for G and D and the learning-rate schedule (paper: 2e-4, 30 epochs, 15 constant then
    linear decay to 2e-6, batch 8).

    Attributes:
        lr, betas: Adam settings of both networks.
        batch_size: per process.
        epochs: training length when ``train.max_steps`` is not set.
        decay_start: fraction of training after which the lr decays linearly to ``final_lr``
            (0.5 = epoch 15 of 30).
        final_lr: lr at the end of training.
    """

    lr: float = 2e-4
    betas: Tuple[float, float] = (0.5, 0.999)
    batch_size: int = 8
    epochs: int = 30
    decay_start: float = 0.5
    final_lr: float = 2e-6

    def __post_init__(self):
        object.__setattr__(self, "betas", tuple(float(b) for b in self.betas))
        if self.lr <= 0 or self.final_lr < 0 or self.batch_size < 1 or self.epochs < 1:
            raise ValueError("optim: lr > 0, final_lr >= 0, batch_size >= 1 and epochs >= 1 are required")
        if not 0.0 <= self.decay_start <= 1.0:
            raise ValueError(f"optim.decay_start must be in [0, 1], got {self.decay_start}")
        if len(self.betas) != 2:
            raise ValueError(f"optim.betas must have two values, got {self.betas}")


@dataclass(frozen=True)
class TrainConfig:
    """Run control.

    Attributes:
        out_dir: run folder (checkpoints, samples, stats.jsonl, config.yaml, export.pt).
        seed: seed of initialisation, data order and pairs.
        max_steps: stop after this many optimisation steps (overrides ``optim.epochs``).
        log_every: steps between console status lines / ``stats.jsonl`` records.
        sample_every: steps between PNG sample grids (0 = never).
        ckpt_every: steps between checkpoints (a final one is always written).
        keep_last: checkpoints kept on disk.
        device: ``auto`` (CUDA when available), ``cpu``, ``cuda``, ``cuda:1`` ...
        amp: mixed precision on CUDA (bfloat16 autocast); ignored on the CPU.
        tensorboard: also write TensorBoard scalars (needs the ``tensorboard`` package).
        deterministic: ``torch.use_deterministic_algorithms`` (warn-only) and no cuDNN benchmark.
        export_half: store the exported inference generator in float16.
    """

    out_dir: str = "runs/synthetic"
    seed: int = 0
    max_steps: Optional[int] = None
    log_every: int = 10
    sample_every: int = 200
    ckpt_every: int = 500
    keep_last: int = 3
    device: str = "auto"
    amp: bool = True
    tensorboard: bool = False
    deterministic: bool = True
    export_half: bool = True

    def __post_init__(self):
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"train.max_steps must be >= 1, got {self.max_steps}")
        if self.log_every < 1 or self.ckpt_every < 1 or self.keep_last < 1 or self.sample_every < 0:
            raise ValueError("train.log_every, ckpt_every, keep_last must be >= 1 and sample_every >= 0")


@dataclass(frozen=True)
class ExperimentConfig:
    """The whole experiment: ``data``, ``model``, ``loss``, ``optim``, ``train`` (all typed, resolved)."""

    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "ExperimentConfig":
        """From nested mappings (a YAML file's content, a checkpoint's ``config``); missing sections
        and keys take their defaults, presets are expanded, unknown keys are errors.

        Raises:
            ConfigError: an unknown section or key (the valid ones are listed), a value of the wrong
                type (key, value and expected type named), or a value a section's checks refuse (their
                message). A section that is not a mapping, and errors that were ``TypeError`` /
                ``KeyError`` (an unknown dataset argument / name), are also ``TypeError`` / ``KeyError``.
        """
        if values is None:
            values = {}
        if not isinstance(values, Mapping):
            raise ConfigTypeError(f"an experiment config must be a mapping of sections, got {type(values).__name__}")
        values = dict(values)
        valid = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(values) - set(valid), key=str)
        if unknown:
            raise ConfigError(f"unknown config sections {unknown}; valid sections: {valid}")
        builders = {
            "data": lambda v: config_from_dict(DataConfig, v, "data"),
            "model": ModelConfig.from_dict,
            "loss": _loss_from_dict,
            "optim": lambda v: config_from_dict(OptimConfig, v, "optim"),
            "train": lambda v: config_from_dict(TrainConfig, v, "train"),
        }
        sections = {}
        for name, build in builders.items():
            value = values.get(name)
            try:
                sections[name] = build({} if value is None else value)
            except (ValueError, TypeError, KeyError) as exc:
                raise as_config_error(exc) from exc
        return cls(**sections)

    def to_dict(self) -> Dict[str, Any]:
        """Every resolved field as plain YAML / JSON types (tuples become lists)."""
        def plain(x):
            if dataclasses.is_dataclass(x):
                return {f.name: plain(getattr(x, f.name)) for f in dataclasses.fields(x)}
            if isinstance(x, (tuple, list)):
                return [plain(v) for v in x]
            if isinstance(x, dict):
                return {k: plain(v) for k, v in x.items()}
            return x
        return plain(self)

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)


def _loss_from_dict(values: Any) -> LossConfig:
    with config_section("loss", LossConfig):
        return LossConfig.from_dict(values)


def apply_overrides(values: Dict[str, Any], overrides: Sequence[str]) -> Dict[str, Any]:
    """Apply ``a.b.c=value`` overrides (values parsed as YAML) to a nested dict (copied).

    Any key is accepted here; the final :meth:`ExperimentConfig.from_dict` rejects invalid ones with
    the valid list and checks each value's type (so ``optim.lr=1e-4``, which YAML reads as the text
    ``"1e-4"``, becomes the float there).

    Raises:
        ConfigError: an override without ``=``, with an empty key, whose value is not YAML, or
            whose path runs through a value that is not a section.
    """
    out = copy.deepcopy(values)
    for item in overrides:
        if not isinstance(item, str) or "=" not in item:
            raise ConfigError(f"override {item!r} must look like key.subkey=value")
        key, text = item.split("=", 1)
        parts = [p for p in key.strip().split(".") if p]
        if not parts:
            raise ConfigError(f"override {item!r} has an empty key")
        node = out
        for p in parts[:-1]:
            nxt = node.get(p)
            if nxt is None:
                nxt = node[p] = {}
            if not isinstance(nxt, dict):
                raise ConfigError(f"override {item!r}: {p!r} is not a section")
            node = nxt
        try:
            node[parts[-1]] = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            raise ConfigError(f"override {item!r}: the value is not valid YAML ({problem}); quote it if it is text") \
                from None
    return out


_YAML_KINDS = {list: "a list", str: "a string", int: "a number", float: "a number", bool: "a boolean"}


def read_config_file(path: str) -> Dict[str, Any]:
    """The raw content of a YAML experiment file: a mapping of sections (``{}`` for an empty file).

    Raises:
        MissingFileError: ``path`` does not exist (a ``FileNotFoundError``).
        ConfigError: ``path`` is a folder or unreadable, is not valid YAML (the message names the
            file, line and column), or its top level is not a mapping of sections.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise MissingFileError(f"config file {path} not found (shipped configs are in configs/)")
    if os.path.isdir(path):
        raise ConfigError(f"config file {path} is a folder, not a YAML file")
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except UnicodeDecodeError:
        raise ConfigError(f"config file {path} is not a text (YAML) file") from None
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc.strerror or exc}") from None
    try:
        values = yaml.safe_load(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f", line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        what = " ".join(str(x) for x in (exc.context, exc.problem) if x)
        raise ConfigError(f"config file {path}{where}: invalid YAML: {what}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {path}: invalid YAML: {' '.join(str(exc).split())}") from None
    if values is None:
        return {}
    if not isinstance(values, dict):
        kind = _YAML_KINDS.get(type(values), type(values).__name__)
        sections = [f.name for f in dataclasses.fields(ExperimentConfig)]
        raise ConfigError(f"config file {path} must hold a mapping of config sections {sections} at its top "
                          f"level, got {kind}")
    return values


def load_config(path: Optional[str], overrides: Sequence[str] = ()) -> ExperimentConfig:
    """Read a YAML experiment file (or the defaults when ``path`` is None) and apply overrides.

    Raises:
        MissingFileError: the file does not exist.
        ConfigError: the file is not a YAML mapping (see :func:`read_config_file`), an override is
            malformed, or the resulting config is not valid (unknown key, wrong type, refused value).
    """
    values: Dict[str, Any] = {} if path is None else read_config_file(path)
    return ExperimentConfig.from_dict(apply_overrides(values, overrides))
