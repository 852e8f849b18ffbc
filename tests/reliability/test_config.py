"""Config values are typed, config files are checked, and every config mistake is one ConfigError."""
import os

import pytest
import yaml

from hogan.config import ExperimentConfig, apply_overrides, load_config, read_config_file
from hogan.utils.config import ConfigKeyError, ConfigTypeError, coerce_value, config_from_dict
from hogan.utils.errors import ConfigError, MissingFileError

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TINY = os.path.join(ROOT, "configs", "synthetic_tiny.yaml")


def test_float_from_yaml_exponent_text():
    # PyYAML (YAML 1.1) reads 1e-4 as the text "1e-4": it becomes the float.
    assert yaml.safe_load("1e-4") == "1e-4"
    cfg = load_config(TINY, ["optim.lr=1e-4"])
    assert cfg.optim.lr == 1e-4 and type(cfg.optim.lr) is float
    cfg = load_config(TINY, ["optim.lr=1e30", "loss.lambda_l1=2E+1", "optim.final_lr=0"])
    assert cfg.optim.lr == 1e30 and type(cfg.optim.lr) is float
    assert cfg.loss.lambda_l1 == 20.0 and type(cfg.loss.lambda_l1) is float
    assert cfg.optim.final_lr == 0.0 and type(cfg.optim.final_lr) is float   # an int for a float field
    assert coerce_value("-2.5E+3", float, "x") == -2500.0
    assert coerce_value(" 3 ", float, "x") == 3.0


@pytest.mark.parametrize("override, key, value, expected", [
    ("train.max_steps=2.5", "train.max_steps", "2.5", "an int or null"),
    ("train.max_steps=abc", "train.max_steps", "'abc'", "an int or null"),
    ("optim.lr=abc", "optim.lr", "'abc'", "a float"),
    ("optim.lr=nan", "optim.lr", "'nan'", "a float"),
    ("train.seed=true", "train.seed", "True", "an int"),               # a bool is not an int
    ("train.amp=1", "train.amp", "1", "a bool"),
    ("train.out_dir=5", "train.out_dir", "5", "a string"),
    ("data.objects=mug", "data.objects", "'mug'", "a list of strings"),
    ("data.args=3", "data.args", "3", "a mapping"),
    ("optim.betas=[0.5, x]", r"optim.betas\[1\]", "'x'", "a float"),
    ("model.generator.base_channels=8.0", "model.generator.base_channels", "8.0", "an int"),
    ("model.discriminator.n_down=abc", "model.discriminator.n_down", "'abc'", "an int"),
    ("loss.lambda_rec=high", "loss.lambda_rec", "'high'", "a float"),
])
def test_wrong_type_names_key_value_and_type(override, key, value, expected):
    with pytest.raises(ConfigError, match=rf"^{key} must be {expected}.*, got {value} \(") as info:
        load_config(TINY, [override])
    assert isinstance(info.value, ValueError)


def test_tuples_optional_and_nested_dataclasses():
    cfg = load_config(TINY, ["optim.betas=[0.1, 0.2]", "data.objects=[mug, ball]", "train.max_steps=null"])
    assert cfg.optim.betas == (0.1, 0.2) and cfg.data.objects == ("mug", "ball") and cfg.train.max_steps is None
    with pytest.raises(ConfigError, match=r"optim.betas must be a list of 2 floats, got 3"):
        load_config(TINY, ["optim.betas=[0.1, 0.2, 0.3]"])
    from hogan.models.config import (GENERATOR_PRESETS, GeneratorConfig, HandStreamConfig, SamplerConfig,
                                     UNetWidths)

    h = config_from_dict(HandStreamConfig, {"sampler": {"kind": "bilinear"}, "widths": {"base_channels": 4,
                                                                                        "max_channels": 8}})
    assert h.sampler == SamplerConfig(kind="bilinear") and h.widths == UNetWidths(base_channels=4, max_channels=8)
    assert config_from_dict(HandStreamConfig, {"sampler": SamplerConfig("none")}).sampler.kind == "none"
    with pytest.raises(ConfigError, match=r"hand.sampler must be a mapping of SamplerConfig fields, got 3"):
        config_from_dict(HandStreamConfig, {"sampler": 3}, "hand")
    g = GeneratorConfig.preset("cpu")
    assert all(getattr(g, k) == v and type(getattr(g, k)) is type(v) for k, v in GENERATOR_PRESETS["cpu"].items())
    assert type(GeneratorConfig.preset("cpu", single_stream_width_mult=2).single_stream_width_mult) is float


def test_checks_of_the_sections_keep_their_messages_as_config_errors():
    with pytest.raises(ConfigError, match=r"data.bg_known must be one of \('union', 'source'\), got 'both'"):
        load_config(TINY, ["data.bg_known=both"])
    with pytest.raises(ConfigError, match=r"GeneratorConfig.sampler must be one of"):
        load_config(TINY, ["model.generator.sampler=nearest"])
    with pytest.raises(ConfigError, match="train.max_steps must be >= 1, got 0"):
        load_config(TINY, ["train.max_steps=0"])
    # What was a TypeError / KeyError is still that, and a ConfigError.
    with pytest.raises(ConfigTypeError, match=r"unknown synthetic dataset arguments \['sede'\]") as info:
        load_config(TINY, ["data.args.sede=1"])
    assert isinstance(info.value, TypeError) and isinstance(info.value, ValueError)
    with pytest.raises(ConfigKeyError, match="registered datasets") as info:
        load_config(TINY, ["data.name=ho4d"])
    assert isinstance(info.value, KeyError) and not str(info.value).startswith("'")
    with pytest.raises(ConfigTypeError, match="model.generator must be a mapping"):
        ExperimentConfig.from_dict({"model": {"generator": 3}})
    with pytest.raises(ConfigError, match=r"unknown config keys \['model.generator.widht'\]"):
        load_config(TINY, ["model.generator.widht=3"])
    with pytest.raises(ConfigTypeError, match="train must be a mapping, got list"):
        ExperimentConfig.from_dict({"train": [1]})


def test_top_level_list_yaml_names_the_file(tmp_path):
    path = tmp_path / "list.yaml"
    path.write_text("- data\n- train\n")
    with pytest.raises(ConfigError, match=rf"config file {path} must hold a mapping of config sections .* got a list"):
        load_config(str(path))
    path.write_text("just text\n")
    with pytest.raises(ConfigError, match=rf"{path} .*got a string"):
        load_config(str(path))
    path.write_text("")
    assert read_config_file(str(path)) == {}


def test_yaml_syntax_error_names_file_and_line(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("train:\n  max_steps: 3\n  seed: [1, 2\n")
    with pytest.raises(ConfigError, match=rf"config file {path}, line \d+, column \d+: invalid YAML"):
        load_config(str(path))
    path.write_text("train:\n  max_steps: 3\n\tseed: 1\n")        # a tab indent, line 3
    with pytest.raises(ConfigError, match=rf"config file {path}, line 3, column 1: invalid YAML"):
        load_config(str(path))


def test_missing_and_unreadable_config_files(tmp_path):
    with pytest.raises(MissingFileError, match="not found") as info:
        load_config(str(tmp_path / "nope.yaml"))
    assert isinstance(info.value, FileNotFoundError)
    with pytest.raises(ConfigError, match="is a folder"):
        load_config(str(tmp_path))
    binary = tmp_path / "b.yaml"
    binary.write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(ConfigError, match="not a text"):
        load_config(str(binary))


def test_malformed_overrides_are_config_errors():
    for item, match in (("train.seed", "key.subkey=value"), ("=3", "empty key"),
                        ("train.seed=[1,", "not valid YAML"), ("train.max_steps.x=1", "'max_steps' is not a section")):
        with pytest.raises(ConfigError, match=match):
            load_config(TINY, [item])
    assert apply_overrides({}, ["a.b=1e-4"]) == {"a": {"b": "1e-4"}}     # converted by the typed field only


def test_every_config_field_type_resolves():
    """Each field of every config dataclass is checked (an annotation that does not resolve would
    silently leave it unchecked)."""
    import dataclasses

    from hogan.config import DataConfig, ModelConfig, OptimConfig, TrainConfig
    from hogan.losses.objective import LossConfig
    from hogan.models import config as models_config
    from hogan.utils.config import _field_types
    import typing

    classes = [DataConfig, ModelConfig, OptimConfig, TrainConfig, LossConfig, ExperimentConfig]
    classes += [c for c in vars(models_config).values() if isinstance(c, type) and dataclasses.is_dataclass(c)]
    for cls in classes:
        hints = typing.get_type_hints(cls)                       # raises if one does not resolve
        assert _field_types(cls) == {f.name: hints[f.name] for f in dataclasses.fields(cls)}, cls
