"""The entry points: options and overrides in any order, and a mistake is one ``error:`` line, exit 2,
found before any work (no dataset generated, nothing written)."""
import os
import subprocess
import sys

import pytest
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TINY = os.path.join(ROOT, "configs", "synthetic_tiny.yaml")


def _run(args, cache, timeout=180):
    """Run ``python <args>`` in the repository with its own dataset cache; ``(rc, stdout, stderr lines)``."""
    env = dict(os.environ, HOGAN_CACHE=str(cache), OMP_NUM_THREADS="1")
    env.pop("HOGAN_DEBUG", None)
    res = subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
    return res.returncode, res.stdout, [line for line in res.stderr.splitlines() if line.strip()]


def _one_error_line(rc, err, *words):
    assert rc == 2, err
    assert len(err) == 1 and err[0].startswith("error: "), err
    for w in words:
        assert w in err[0], (w, err)


# ----------------------------------------------------------------------------------------------
# train.py


def test_train_options_and_overrides_mix_in_any_order(tmp_path):
    out = str(tmp_path / "run")
    rc, stdout, err = _run(["train.py", "--config", TINY, "data.num_workers=0", "--no-progress", f"train.out_dir={out}",
                            "--dry-run", "optim.lr=1e-4"], tmp_path / "cache")
    assert rc == 0, err
    cfg = yaml.safe_load(stdout)
    assert cfg["train"]["out_dir"] == out and cfg["data"]["num_workers"] == 0 and cfg["optim"]["lr"] == 1e-4
    assert not os.path.exists(out)


def test_train_unknown_argument_and_bad_value_are_one_line(tmp_path):
    rc, _, err = _run(["train.py", "--config", TINY, "--dry-run", "max_steps"], tmp_path)
    _one_error_line(rc, err, "'max_steps'", "key.subkey=value")
    rc, _, err = _run(["train.py", "--config", TINY, "--dry-rnu"], tmp_path)
    _one_error_line(rc, err, "unrecognized arguments: --dry-rnu")
    rc, _, err = _run(["train.py", "--config", TINY, "--dry-run", "train.max_steps=2.5"], tmp_path)
    _one_error_line(rc, err, "train.max_steps must be an int or null, got 2.5 (float)")
    rc, _, err = _run(["train.py", "--config", TINY, "--dry-run", "train.max_steps=2.5", "--debug"], tmp_path)
    assert rc == 1 and "Traceback (most recent call last)" in "\n".join(err) and "ConfigError" in err[-1]


class _FakeTrainer:
    """Stands in for the Trainer: records what train.py gives it."""

    made = []
    error = None

    def __init__(self, cfg, resume=None, progress=True):
        self.cfg, self.resume, self.progress = cfg, resume, progress
        self.is_main, self.ckpt_dir, self.out_dir = True, "ck", "out"
        self.state = type("S", (), {"step": 0})()
        _FakeTrainer.made.append(self)

    def fit(self):
        if _FakeTrainer.error is not None:
            raise _FakeTrainer.error


@pytest.fixture
def train_main(monkeypatch):
    sys.path.insert(0, ROOT)
    import hogan.training.loop as loop
    import train as train_script

    monkeypatch.setattr(loop, "Trainer", _FakeTrainer)
    _FakeTrainer.made, _FakeTrainer.error = [], None
    yield train_script.main
    sys.path.remove(ROOT)


def test_resume_never_swallows_an_override(train_main, tmp_path):
    assert train_main(["--config", TINY, "--resume", "train.seed=3", "--no-progress"]) == 0
    tr = _FakeTrainer.made[-1]
    assert tr.resume == "latest" and tr.cfg.train.seed == 3 and not tr.progress
    assert train_main(["--config", TINY, "train.seed=1", "--resume=train.seed=4"]) == 0
    assert _FakeTrainer.made[-1].resume == "latest" and _FakeTrainer.made[-1].cfg.train.seed == 4  # in order
    assert train_main(["--config", TINY, "--resume"]) == 0 and _FakeTrainer.made[-1].resume == "latest"
    # An existing file is a checkpoint path, even with "=" in its name; so is any other value.
    ck = tmp_path / "lr=1.pt"
    ck.write_bytes(b"")
    assert train_main(["--config", TINY, "--resume", str(ck), "train.seed=5"]) == 0
    assert _FakeTrainer.made[-1].resume == str(ck) and _FakeTrainer.made[-1].cfg.train.seed == 5
    assert train_main(["--config", TINY, "--resume", "runs/x/step_0000001.pt"]) == 0
    assert _FakeTrainer.made[-1].resume == "runs/x/step_0000001.pt"


def test_non_finite_loss_is_one_line(train_main, capsys):
    from hogan.training import NonFiniteLossError

    _FakeTrainer.error = NonFiniteLossError("loss g_total is nan at step 3;\nthe last good checkpoint is kept")
    assert train_main(["--config", TINY]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert err == ["error: loss g_total is nan at step 3; the last good checkpoint is kept"]


# ----------------------------------------------------------------------------------------------
# test.py: argument checks before any evaluation


@pytest.mark.parametrize("case", ["num_pairs", "out_is_file", "missing_checkpoint", "batch_size"])
def test_test_py_bad_argument_fails_before_any_work(tmp_path, case):
    cache = tmp_path / "cache"            # empty: any dataset generation would show up here
    out = tmp_path / "out"
    args = ["test.py", "--out", str(out), "--num-pairs", "2"]
    words = []
    if case == "num_pairs":
        args[-1] = "-1"
        words = ["--num-pairs must be a positive int, got -1"]
    elif case == "out_is_file":
        out.write_text("not a folder")
        words = [f"--out {out} is a file, not a folder"]
    elif case == "missing_checkpoint":
        args += ["--checkpoint", "missing.pt"]
        words = ["checkpoint missing.pt not found"]
    else:
        args += ["--batch-size", "0"]
        words = ["--batch-size must be a positive int, got 0"]
    rc, stdout, err = _run(args, cache)
    _one_error_line(rc, err, *words)
    assert stdout == ""                                   # no split chosen, nothing evaluated
    assert not os.path.exists(cache) or os.listdir(cache) == []
    assert case == "out_is_file" or not os.path.exists(out)
    rc, _, err = _run(args + ["--debug"], cache)
    assert rc == 1 and "Traceback (most recent call last)" in "\n".join(err)
    assert not os.path.exists(cache) or os.listdir(cache) == []


def test_test_py_checkpoint_must_fit_the_config(tmp_path):
    from hogan.apps.evaluation import run_test
    from hogan.inference import DEFAULT_CHECKPOINT
    from hogan.utils.errors import CheckpointError

    cache = tmp_path / "cache"
    # The shipped checkpoint is 128 px with the cpu preset; the tiny config is 64 px with other widths.
    rc, _, err = _run(["test.py", "--out", str(tmp_path / "o"), "--config", TINY], cache)
    _one_error_line(rc, err, f"checkpoint {DEFAULT_CHECKPOINT} does not fit --config {TINY}",
                    "data.image_size 128 in the checkpoint vs 64", "model.generator.max_channels 64 in the checkpoint vs 32",
                    "leave out --config")
    assert not os.path.exists(cache) or os.listdir(cache) == []
    with pytest.raises(CheckpointError, match="does not fit the overrides: model.generator.sampler 'attention' in the "
                                              "checkpoint vs 'bilinear'; leave out those overrides"):
        run_test(DEFAULT_CHECKPOINT, str(tmp_path / "o"), overrides=["model.generator.sampler=bilinear"])
    # The config the shipped checkpoint was trained with fits it.
    from hogan.apps.evaluation import check_checkpoint_fits, resolve_test_config
    from hogan.training.checkpoint import read_config

    cfg, _ = resolve_test_config(None, os.path.join(ROOT, "configs", "synthetic.yaml"))
    check_checkpoint_fits(DEFAULT_CHECKPOINT, read_config(DEFAULT_CHECKPOINT), cfg, "--config configs/synthetic.yaml")


def test_test_py_data_switch_keeps_the_overrides():
    from hogan.apps.evaluation import resolve_test_config
    from hogan.inference import DEFAULT_CHECKPOINT

    cfg, seed = resolve_test_config(None, TINY, data="ho3d", overrides=["data.args.root=/data/ho3d",
                                                                        "data.args.crop_scale=1.5"])
    assert cfg.data.name == "ho3d" and seed is None
    assert cfg.data.args["root"] == "/data/ho3d" and cfg.data.args["crop_scale"] == 1.5
    assert cfg.data.image_size == 64                       # the rest of the data section is kept
    cfg, _ = resolve_test_config(DEFAULT_CHECKPOINT, data="dexycb", overrides=["data.args.root=/data/dexycb"])
    assert cfg.data.name == "dexycb" and cfg.data.args["root"] == "/data/dexycb" and cfg.data.args["setup"] == "s0"
    # Same dataset: its arguments are kept, with the overrides.
    cfg, seed = resolve_test_config(None, TINY, data="synthetic", overrides=["data.args.num_test_pairs=5"])
    assert cfg.data.args["num_test_pairs"] == 5 and cfg.data.args["frames_per_sequence"] == 4 and seed == 0
    cfg, seed = resolve_test_config(None, TINY, seed=7)
    assert cfg.data.args["seed"] == 7 and seed == 7


def test_test_py_split_choice():
    from hogan.apps.evaluation import choose_split, dataset_splits
    from hogan.utils.errors import ConfigError

    assert dataset_splits("ho3d") == ("train", "evaluation") and dataset_splits("dexycb") == ("train", "val", "test")
    assert choose_split("synthetic")[0] == "test" and choose_split("dexycb")[0] == "test"
    split, why = choose_split("ho3d")
    assert split == "train" and "no test split" in why and "hand poses" in why
    assert choose_split("ho3d", "evaluation") == ("evaluation", "--split")
    with pytest.raises(ConfigError, match=r"--split 'test': the ho3d dataset has the splits \['train', 'evaluation'\]"):
        choose_split("ho3d", "test")


def test_test_py_wrong_split_fails_before_reading_data(tmp_path):
    rc, stdout, err = _run(["test.py", "--out", str(tmp_path / "o"), "--config", TINY, "--method", "copy_source",
                            "--data", "ho3d", "data.args.root=/nonexistent/ho3d", "--split", "test"], tmp_path / "c")
    _one_error_line(rc, err, "--split 'test': the ho3d dataset has the splits ['train', 'evaluation']")


def test_test_py_says_which_split_it_picked(synthetic_cache, tmp_path, capsys):
    sys.path.insert(0, ROOT)
    try:
        import test as test_script

        out = str(tmp_path / "eval")
        assert test_script.main(["--config", TINY, "--out", out, "--method", "copy_source", "data.num_workers=0",
                                 "--num-pairs", "2", "--no-images"]) == 0
    finally:
        sys.path.remove(ROOT)
    lines = capsys.readouterr().out.splitlines()
    assert "[hogan] evaluating the 'test' split of synthetic (its test split; --split to choose another)" in lines
    import json

    m = json.load(open(os.path.join(out, "metrics.json")))
    assert m["num_pairs"] == 2 and m["protocol_details"]["split"] == "test"


# ----------------------------------------------------------------------------------------------
# the other entry points


@pytest.mark.parametrize("module", ["hogan.apps.edit_texture", "hogan.apps.contact_sheet",
                                    "hogan.hand.make_procedural_hand", "hogan.objects.make_assets"])
def test_tools_report_a_usage_mistake_in_one_line(tmp_path, module):
    rc, _, err = _run(["-m", module, "--no-such-option"], tmp_path)
    _one_error_line(rc, err, "unrecognized arguments: --no-such-option", f"python -m {module} --help")


def test_tools_take_overrides_anywhere_and_check_their_arguments(tmp_path):
    rc, _, err = _run(["-m", "hogan.apps.contact_sheet", "data.image_size=abc", "--config", TINY, "--rows", "2",
                       "--out", str(tmp_path / "s.png")], tmp_path)
    _one_error_line(rc, err, "data.image_size must be an int, got 'abc' (str)")
    rc, _, err = _run(["-m", "hogan.apps.contact_sheet", "--config", TINY, "--rows", "0"], tmp_path)
    _one_error_line(rc, err, "--rows: must be >= 1, got 0")
    rc, _, err = _run(["-m", "hogan.apps.edit_texture", "--scale", "3"], tmp_path)
    _one_error_line(rc, err, "--scale: must be in (0, 1], got 3.0")
