"""Resolved configs: dataset arguments completed from the dataset, presets expanded, round trips."""
import dataclasses
import os

import pytest
import yaml

from hogan.config import ExperimentConfig, load_config
from hogan.data.factory import resolve_dataset_args
from hogan.data.synthetic import SyntheticConfig
from hogan.models.config import GENERATOR_PRESETS, GeneratorConfig

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_synthetic_args_are_every_synthetic_config_field():
    got = resolve_dataset_args("synthetic", {"seed": 3, "frames_per_sequence": 5}, image_size=64)
    want = dataclasses.asdict(SyntheticConfig(seed=3, frames_per_sequence=5, image_size=64))
    want["objects"] = list(want["objects"])
    assert got == {"root": None, "cache_root": None, **want}
    # The same settings name the same cache folder as before resolution.
    assert SyntheticConfig(**{k: v for k, v in got.items() if k not in ("root", "cache_root")}).digest() == \
        SyntheticConfig(seed=3, frames_per_sequence=5, image_size=64).digest()
    assert resolve_dataset_args("synthetic", {"root": "/data/syn", "image_size": 64}, 64) == {"root": "/data/syn"}
    with pytest.raises(TypeError, match="only used when data.args.root is not set"):
        resolve_dataset_args("synthetic", {"root": "/data/syn", "seed": 1}, 64)
    with pytest.raises(TypeError, match=r"unknown synthetic dataset arguments \['sede'\].*'seed'"):
        resolve_dataset_args("synthetic", {"sede": 1}, 64)


def test_real_dataset_args_take_the_constructor_defaults():
    from hogan.data.ho3d import HO3DDataset
    import inspect

    got = resolve_dataset_args("ho3d", {"sequences": ["MC1"]}, image_size=256)
    params = inspect.signature(HO3DDataset).parameters
    want = {k: p.default for k, p in params.items() if k not in ("self", "split") and p.default is not p.empty}
    want.update(sequences=["MC1"], image_size=256)
    assert got == want
    with pytest.raises(TypeError, match=r"unknown data.args \['sequnces'\] for the ho3d dataset"):
        resolve_dataset_args("ho3d", {"sequnces": ["MC1"]}, 256)
    with pytest.raises(KeyError, match="registered datasets"):
        resolve_dataset_args("ho4d", {}, 256)


@pytest.mark.parametrize("name", ["synthetic", "synthetic_tiny", "ho3d", "dexycb"])
def test_config_files_resolve_once_and_round_trip(name):
    cfg = load_config(os.path.join(ROOT, "configs", f"{name}.yaml"))
    d = cfg.to_dict()
    text = yaml.safe_dump(d, sort_keys=False)
    assert "preset" not in text                                  # presets are expanded into their fields
    again = ExperimentConfig.from_dict(yaml.safe_load(text))
    assert again == cfg and again.to_dict() == d
    g = d["model"]["generator"]
    assert set(g) == {f.name for f in dataclasses.fields(GeneratorConfig)}
    raw = yaml.safe_load(open(os.path.join(ROOT, "configs", f"{name}.yaml")))["model"]["generator"]
    preset = dict(GENERATOR_PRESETS[raw["preset"]])
    preset.update({k: v for k, v in raw.items() if k != "preset"})
    assert all(g[k] == v for k, v in preset.items())             # the preset, then the file's own fields


def test_model_section_errors_name_the_key():
    with pytest.raises(ValueError, match=r"model.generatr"):
        ExperimentConfig.from_dict({"model": {"generatr": {}}})
    with pytest.raises(TypeError, match="model.generator must be a mapping"):
        ExperimentConfig.from_dict({"model": {"generator": 3}})
    assert ExperimentConfig.from_dict({}).model.generator == GeneratorConfig.preset("cpu")


def test_synthetic_data_args_root_reads_a_generated_folder(synthetic_cache):
    """``data.args.root`` names a generated synthetic set: the config resolves to just the root, the
    dataset is read from it (no generation), and test.py's config keeps it (the seed only draws pairs).
    Settings of a set to generate cannot be given with it (the folder has its own)."""
    from hogan.apps.evaluation import resolve_test_config
    from hogan.data.factory import build_frame_dataset
    from hogan.data.synthetic import SyntheticDataset

    tiny = os.path.join(ROOT, "configs", "synthetic_tiny.yaml")
    generated = build_frame_dataset(load_config(tiny).data, "test")
    assert isinstance(generated, SyntheticDataset)
    root_only = f"data.args={{root: {generated.root}}}"
    cfg = load_config(tiny, [root_only])
    assert cfg.data.args == {"root": generated.root}
    assert ExperimentConfig.from_dict({"data": {"args": {"root": generated.root}, "image_size": 64}}).data.args == \
        {"root": generated.root}
    again = ExperimentConfig.from_dict(yaml.safe_load(cfg.to_yaml()))
    assert again == cfg
    for split in ("train", "test"):
        a, b = build_frame_dataset(cfg.data, split), build_frame_dataset(load_config(tiny).data, split)
        assert a.root == generated.root and a.frame_ids() == b.frame_ids()
    cfg, seed = resolve_test_config(None, tiny, overrides=[root_only])
    assert cfg.data.args == {"root": generated.root} and seed is None
    cfg, seed = resolve_test_config(None, tiny, seed=5, overrides=[root_only])
    assert cfg.data.args == {"root": generated.root} and seed == 5
    with pytest.raises(ValueError, match="only used when data.args.root is not set"):
        load_config(tiny, [f"data.args.root={generated.root}"])     # the tiny config's own settings are set
    with pytest.raises(ValueError, match="data.image_size=128 but the synthetic dataset has 64"):
        build_frame_dataset(ExperimentConfig.from_dict({"data": {"args": {"root": generated.root}}}).data, "test")
