"""Training loop: schedule, sampler, config errors, exact resume, NaN stop, exports, 2-process DDP."""
import json
import os
import subprocess
import sys

import pytest
import torch
import yaml

from hogan.training import EpochSampler, NonFiniteLossError, Trainer, load_config, lr_at
from hogan.config import ExperimentConfig, apply_overrides
from hogan.training.checkpoint import checkpoint_files

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TINY = os.path.join(ROOT, "configs", "synthetic_tiny.yaml")


@pytest.fixture()
def cache(synthetic_cache):
    return synthetic_cache


def tiny(out_dir, *extra):
    return load_config(TINY, [f"train.out_dir={out_dir}", "data.num_workers=0", *extra])


def test_lr_schedule_constant_then_linear():
    assert lr_at(0, 100, 2e-4, 2e-6, 0.5) == 2e-4
    assert lr_at(49, 100, 2e-4, 2e-6, 0.5) == 2e-4
    assert lr_at(75, 100, 2e-4, 2e-6, 0.5) == pytest.approx((2e-4 + 2e-6) / 2)
    assert lr_at(100, 100, 2e-4, 2e-6, 0.5) == pytest.approx(2e-6)


def test_epoch_sampler_is_deterministic_resumable_and_splits_ranks():
    s = EpochSampler(10, seed=3)
    s.set_epoch(2)
    full = list(s)
    s.set_epoch(2, start=4)
    assert list(s) == full[4:]
    s.set_epoch(3)
    assert list(s) != full and sorted(s) == list(range(10))
    parts = []
    for r in range(3):
        t = EpochSampler(10, seed=3, rank=r, world=3)
        t.set_epoch(2)
        parts.append(list(t))
    assert all(len(p) == 4 for p in parts)
    assert set(sum(parts, [])) == set(range(10))


def test_config_rejects_unknown_keys_and_lists_valid_ones():
    with pytest.raises(ValueError, match="valid keys of train"):
        ExperimentConfig.from_dict({"train": {"max_stpes": 3}})
    with pytest.raises(ValueError, match="valid sections"):
        ExperimentConfig.from_dict({"trian": {}})
    with pytest.raises(ValueError, match=r"unknown config keys \['loss.lambda_foo'\]; valid keys of loss"):
        ExperimentConfig.from_dict({"loss": {"lambda_foo": 1}})
    with pytest.raises(ValueError, match="GeneratorConfig|unknown"):
        ExperimentConfig.from_dict({"model": {"generator": {"preset": "cpu", "widht": 3}}})
    d = apply_overrides({"train": {"seed": 1}}, ["train.seed=5", "optim.betas=[0.1, 0.2]", "model.generator.sampler=none"])
    assert d["train"]["seed"] == 5 and d["optim"]["betas"] == [0.1, 0.2] and d["model"]["generator"]["sampler"] == "none"
    with pytest.raises(ValueError, match="key.subkey=value"):
        apply_overrides({}, ["train.seed"])
    for name in ("synthetic", "synthetic_tiny", "ho3d", "dexycb"):
        load_config(os.path.join(ROOT, "configs", f"{name}.yaml"))


def test_data_config_geometry_options():
    from hogan.config import DataConfig

    d = DataConfig()
    assert (d.atlas_size, d.bg_dilate, d.bg_known, d.hole_fill, d.hand_fill, d.inpaint_radius) == \
        (128, 9, "union", "push_pull", "constant", 5.0)                    # the official forms
    syn = load_config(os.path.join(ROOT, "configs", "synthetic.yaml")).data
    assert (syn.bg_dilate, syn.bg_known, syn.hole_fill, syn.hand_fill) == (1, "source", "telea", "telea")
    for key, value in (("bg_known", "both"), ("hole_fill", "lama"), ("hand_fill", "grey"), ("inpaint_radius", 0)):
        with pytest.raises(ValueError, match=f"data.{key}"):
            DataConfig(**{key: value})


def test_resume_is_exact(cache, tmp_path):
    cfg_a = tiny(tmp_path / "a", "train.max_steps=4", "train.ckpt_every=100")
    a = Trainer(cfg_a, progress=False)
    a.fit()
    cfg_b = tiny(tmp_path / "b", "train.max_steps=4", "train.ckpt_every=100")
    b = Trainer(cfg_b, progress=False)
    b.fit(stop_after=2)  # as if interrupted after 2 steps
    assert b.state.step == 2
    assert not os.path.exists(tmp_path / "b" / "export.pt")
    c = Trainer(cfg_b, resume="latest", progress=False)
    assert c.state.step == 2
    c.fit()
    assert c.state.step == 4
    for (ka, va), (kc, vc) in zip(a.G.state_dict().items(), c.G.state_dict().items()):
        assert ka == kc and torch.equal(va, vc), ka
    for (ka, va), (kc, vc) in zip(a.D.state_dict().items(), c.D.state_dict().items()):
        assert torch.equal(va, vc), ka
    # A different seed gives a different run.
    d = Trainer(tiny(tmp_path / "d", "train.max_steps=2", "train.seed=7"), progress=False)
    d.fit()
    assert any(not torch.equal(x, y) for x, y in zip(a.G.state_dict().values(), d.G.state_dict().values()))


def _as_format_1(ck, generator_config=True):
    """A format-2 checkpoint payload rewritten as version 1 wrote it: the experiment config plus a
    second, resolved ``generator_config``."""
    old = dict(ck, format_version=1)
    old["config"] = {**ck["config"], "model": {k: dict(v) for k, v in ck["config"]["model"].items()}}
    if generator_config:
        old["generator_config"] = dict(ck["config"]["model"]["generator"])
    return old


def test_resume_refuses_a_generator_this_version_builds_differently(cache, tmp_path):
    """A format-1 checkpoint written before a generator field existed resolves that field to the
    dataclass default; when the preset now sets it otherwise, resuming names the override that
    restores it (and the conversion it went through)."""
    cfg = tiny(tmp_path / "r", "train.max_steps=2", "train.ckpt_every=1")
    Trainer(cfg, progress=False).fit(stop_after=1)
    ckdir = tmp_path / "r" / "checkpoints"
    path = ckdir / json.load(open(ckdir / "latest.json"))["file"]
    ck = torch.load(path, map_location="cpu", weights_only=False)
    assert ck["format_version"] == 2 and "generator_config" not in ck
    assert ck["config"]["model"]["generator"]["refine_coarse"] is True      # the cpu preset's value, resolved
    old = _as_format_1(ck)
    torch.save(old, path)
    resumed = Trainer(cfg, resume="latest", progress=False)                 # an unchanged format-1 file resumes
    assert resumed.state.step == 1
    del old["generator_config"]["refine_coarse"]                            # as written by an older version
    torch.save(old, path)
    with pytest.raises(ValueError, match="converted from format 1.*refine_coarse: False then, True now.*"
                                         "model.generator.refine_coarse=false"):
        Trainer(cfg, resume="latest", progress=False)
    # Older still: no resolved generator config at all, and weights of another layout.
    del old["generator_config"]
    del old["generator"]["fusion.prior_gain"]
    torch.save(old, path)
    with pytest.raises(ValueError, match="weights do not fit.*missing \\['fusion.prior_gain'\\]"):
        Trainer(cfg, resume="latest", progress=False)


def test_run_outputs_checkpoint_format_and_export(cache, tmp_path):
    out = tmp_path / "run"
    tr = Trainer(tiny(out, "train.max_steps=3", "train.sample_every=3", "train.log_every=1"), progress=False)
    tr.fit()
    lines = [json.loads(l) for l in open(out / "stats.jsonl")]
    assert [l["step"] for l in lines] == [1, 2, 3]
    assert all(0 <= l["time/maps_share"] <= 1 for l in lines)
    assert os.path.isfile(out / "samples" / "step_0000003.png")
    assert os.path.isfile(out / "config.yaml")
    latest = json.load(open(out / "checkpoints" / "latest.json"))
    ck = torch.load(out / "checkpoints" / latest["file"], map_location="cpu", weights_only=False)
    for key in ("format_version", "config", "step", "epoch", "pos", "generator", "discriminator", "opt_g", "opt_d", "rng"):
        assert key in ck
    assert ck["step"] == 3 and ck["config"]["train"]["max_steps"] == 3
    from hogan.training.checkpoint import convert_file, load_export, read_payload

    assert ck["format_version"] == 2 and yaml.safe_load(open(out / "config.yaml")) == ck["config"]
    assert ck["config"]["model"]["generator"]["base_channels"] == 8         # the preset, resolved
    gen, info = load_export(str(out / "export.pt"))
    assert info["config"] == ck["config"] and info["objects"] == tr.pipeline.object_names
    batch = tr._last[1]
    with torch.no_grad():
        want = tr.G.eval()(batch).image
        got = gen(batch).image
    assert (want - got).abs().max() < 5e-3  # the export is float16
    # A format-1 checkpoint loads with the generator config it recorded, not the one its experiment
    # config would resolve to now (here edited to another sampler); converting it keeps that.
    old = _as_format_1(ck)
    old["config"]["model"]["generator"]["sampler"] = "none"
    edited = tmp_path / "edited.pt"
    torch.save(old, edited)
    gen_ck, _ = load_export(str(edited))
    assert gen_ck.config.sampler == old["generator_config"]["sampler"] == "attention"
    with torch.no_grad():
        torch.testing.assert_close(gen_ck(batch).image, tr.G(batch).image)
    convert_file(str(edited), str(tmp_path / "converted.pt"))
    new = read_payload(str(tmp_path / "converted.pt"))
    assert new["format_version"] == 2 and new["config"]["model"]["generator"] == ck["config"]["model"]["generator"]
    with pytest.raises(ValueError, match="format version 7"):
        torch.save(dict(ck, format_version=7), tmp_path / "future.pt")
        load_export(str(tmp_path / "future.pt"))
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        Trainer(tiny(tmp_path / "empty"), resume="latest", progress=False)


def test_non_finite_loss_stops_and_sets_aside_the_checkpoint_that_led_to_it(cache, tmp_path, monkeypatch):
    out = tmp_path / "nan"
    tr = Trainer(tiny(out, "train.max_steps=6", "train.ckpt_every=1"), progress=False)
    tr.fit(stop_after=2)
    assert [os.path.basename(p) for _, p in checkpoint_files(str(out / "checkpoints"))] == \
        ["step_0000001.pt", "step_0000002.pt"]
    import hogan.losses.objective as objective

    real = objective.compute_generator_losses

    def poisoned(*args, **kwargs):
        losses = real(*args, **kwargs)
        losses["total"] = losses["total"] * float("nan")
        return losses

    monkeypatch.setattr(objective, "compute_generator_losses", poisoned)
    with pytest.raises(NonFiniteLossError, match="renamed step_0000002.pt.nonfinite.*step_0000001.pt, is kept"):
        tr.fit()
    # The step-2 weights produced the NaN: renamed (not lost); latest.json names step 1.
    names = sorted(os.listdir(out / "checkpoints"))
    assert names == ["latest.json", "step_0000001.pt", "step_0000002.pt.nonfinite"]
    assert json.load(open(out / "checkpoints" / "latest.json"))["file"] == "step_0000001.pt"


def test_ddp_two_processes_gloo(cache, tmp_path):
    env = dict(os.environ, HOGAN_CACHE=cache, OMP_NUM_THREADS="1")
    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29533",
           os.path.join(ROOT, "train.py"), "--config", TINY, "--no-progress", f"train.out_dir={out}",
           "train.max_steps=2", "data.num_workers=0", "optim.batch_size=1", "train.device=cpu"]
    res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "world size 2" in res.stdout
    lines = [json.loads(l) for l in open(out / "stats.jsonl")]
    assert lines[-1]["step"] == 2
    assert os.path.isfile(out / "export.pt")
