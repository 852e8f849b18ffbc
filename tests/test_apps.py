"""test.py end to end, the pose-transfer demo and the texture editor, on a tiny trained checkpoint."""
import json
import math
import os
import subprocess
import sys

import pytest
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = os.path.join(ROOT, "configs", "synthetic_tiny.yaml")


@pytest.fixture(scope="module")
def tiny_checkpoint(synthetic_cache, tmp_path_factory):
    """Train the tiny config for two steps (64x64) and return its export."""
    from hogan.training import Trainer, load_config

    out = str(tmp_path_factory.mktemp("run"))
    tr = Trainer(load_config(TINY, [f"train.out_dir={out}", "train.max_steps=2", "data.num_workers=0"]), progress=False)
    tr.fit()
    return os.path.join(out, "export.pt")


@pytest.mark.parametrize("method", ["hogan", "coarse", "classical", "copy_source"])
def test_test_py_writes_images_and_metrics(tiny_checkpoint, tmp_path, method):
    sys.path.insert(0, ROOT)
    import test as test_script  # the repository's test.py entry point

    out = str(tmp_path / method)
    assert test_script.main(["--checkpoint", tiny_checkpoint, "--out", out, "--method", method, "--num-pairs", "3"]) == 0
    m = json.load(open(os.path.join(out, "metrics.json")))
    assert m["method"] == method and m["num_pairs"] == 3 and isinstance(m["protocol"], str)
    assert set(m["metrics"]) >= {"psnr", "ssim", "l1", "psnr_fg", "ssim_fg", "lpips", "fid"}
    for k in ("psnr", "ssim", "l1", "psnr_fg", "ssim_fg"):
        assert isinstance(m["metrics"][k], float) and math.isfinite(m["metrics"][k]), k
    assert 0 < m["metrics"]["ssim"] <= 1
    for k in ("lpips", "fid"):  # no pretrained weights on the test machines
        if m["metrics"][k] is None:
            assert ".pth" in m["unavailable"][k]
    assert (m["checkpoint"] is None) == (method != "hogan")
    from hogan.metrics.regions import REGIONS

    regions = m["regions"]
    assert list(regions) == list(REGIONS)
    assert abs(sum(r["fraction"] for r in regions.values()) - 1) < 1e-9
    if method in ("hogan", "classical"):   # the tiny config has no seam band: the known background is copied
        assert regions["known_bg"]["psnr"] == 100.0 and regions["known_bg"]["l1"] == 0.0
    if method == "coarse":                 # the coarse baseline leaves the source hand in the hole
        assert regions["hole"]["psnr"] < regions["known_bg"]["psnr"]
    assert 0 <= m["period2_energy"] <= 1 and 0 <= m["period2_energy_target"] <= 1
    names = sorted(os.listdir(os.path.join(out, "images")))
    assert len(names) == 15
    stems = {n.rsplit("_", 1)[0] for n in names}
    assert len(stems) == 3
    for stem in stems:
        for kind in ("source", "target", "generated", "coarse", "mask"):
            assert f"{stem}_{kind}.png" in names


def test_test_py_new_seed_gives_new_pairs(tiny_checkpoint, tmp_path):
    sys.path.insert(0, ROOT)
    import test as test_script

    a, b = str(tmp_path / "a"), str(tmp_path / "b")
    test_script.main(["--checkpoint", tiny_checkpoint, "--out", a, "--method", "copy_source", "--num-pairs", "2"])
    test_script.main(["--checkpoint", tiny_checkpoint, "--out", b, "--method", "copy_source", "--num-pairs", "2",
                      "--seed", "11"])
    ma, mb = json.load(open(os.path.join(a, "metrics.json"))), json.load(open(os.path.join(b, "metrics.json")))
    assert ma["protocol"] != mb["protocol"] and ma["metrics"]["psnr"] != mb["metrics"]["psnr"]


def test_copy_source_of_identical_pair_is_perfect(tiny_checkpoint):
    """Metric plumbing: when target == source, copy_source must score PSNR inf and SSIM 1."""
    from hogan.data import collate_pairs
    from hogan.data.synthetic import SyntheticDataset
    from hogan.apps import load_inference

    model = load_inference(tiny_checkpoint)
    ds = SyntheticDataset(split="test", **{k: v for k, v in model.config.data.args.items()})
    s = ds[0]
    res = model.generate(collate_pairs([{"src": s, "tgt": s}]), method="copy_source")
    assert torch.equal(res["image"][0], s["image"])
    # The no-learning methods need no generator; the generator method then says how to get one.
    from hogan.inference import HOGANInference

    bare = HOGANInference(model.config)
    assert torch.equal(bare.generate(collate_pairs([{"src": s, "tgt": s}]), method="copy_source")["image"][0], s["image"])
    with pytest.raises(ValueError, match="load_inference"):
        bare.generate(collate_pairs([{"src": s, "tgt": s}]), method="hogan")


def test_pose_transfer_demo_runs_and_writes_frames_and_gif(tiny_checkpoint, tmp_path):
    from hogan.apps.pose_transfer import run

    res = run(tiny_checkpoint, str(tmp_path / "pt"), frames=4, progress=False)
    assert len(res["frames"]) == 4 and all(os.path.isfile(p) for p in res["frames"])
    from PIL import Image

    gif = Image.open(res["gif"])
    assert gif.n_frames == 4 and gif.size == (3 * 64, 64)


def test_pose_transfer_with_user_annotations(tiny_checkpoint, tmp_path):
    """The argument form: an image file and HO3D-style meta pickles (here: a synthetic frame's)."""
    from hogan.apps.pose_transfer import main
    from hogan.data.synthetic import SyntheticDataset
    from hogan.training.checkpoint import read_config

    cfg = read_config(tiny_checkpoint)
    ds = SyntheticDataset(split="test", **dict(cfg.data.args))
    seq = os.path.join(ds.root, "test", ds.frame_ids()[0][0])
    out = str(tmp_path / "user")
    assert main(["--checkpoint", tiny_checkpoint, "--out", out, "--source-image", os.path.join(seq, "rgb", "0000.png"),
                 "--source-meta", os.path.join(seq, "meta", "0000.pkl"),
                 "--target-meta", os.path.join(seq, "meta", "0001.pkl"), os.path.join(seq, "meta", "0002.pkl")]) == 0
    assert sorted(os.listdir(os.path.join(out, "frames"))) == ["0000.png", "0001.png"]
    with pytest.raises(ValueError, match="together"):
        main(["--checkpoint", tiny_checkpoint, "--out", out, "--source-image", os.path.join(seq, "rgb", "0000.png")])


def test_edit_texture_changes_the_object_not_the_background(tiny_checkpoint, tmp_path):
    from hogan.apps.edit_texture import edit_texture_image, run

    res = run(tiny_checkpoint, str(tmp_path / "edit"), text="HOGAN 2022", num_targets=2, method="coarse")
    assert os.path.isfile(res["texture"]) and os.path.isfile(res["comparison"])
    assert res["change_in_object"] > 0.004 and res["change_in_background"] == 0.0
    # The edit lives in texture space: it shows on the object in every target pose.
    before, after = res["before"]["image"], res["after"]["image"]
    obj = res["after"]["maps"].mask_obj_tgt
    for b in range(before.shape[0]):
        assert ((after[b] - before[b]).abs().sum(0) * obj[b, 0]).gt(0.1).sum() > 3
    # Through the (barely trained) generator the change is concentrated on the object too.
    res = run(tiny_checkpoint, str(tmp_path / "edit_g"), text="HOGAN 2022", num_targets=2)
    assert res["change_in_object"] > 2 * res["change_in_background"]
    tex = torch.rand(3, 32, 32)
    edited = edit_texture_image(tex, text="A", pos=(0.5, 0.5), scale=0.5, color=(1.0, 0.0, 0.0))
    changed = (edited - tex).abs().sum(0) > 0.05
    ys, xs = torch.nonzero(changed, as_tuple=True)
    assert changed.any() and abs(xs.float().mean() - 16) < 4 and abs(ys.float().mean() - 16) < 5
    with pytest.raises(ValueError, match="exactly one"):
        edit_texture_image(tex)


def test_shipped_checkpoint_edits_are_visible_on_the_object(tmp_path):
    """The shipped model: the texture edit is visible on the object and not on the background."""
    from hogan.apps.edit_texture import run
    from hogan.inference import DEFAULT_CHECKPOINT

    assert os.path.isfile(DEFAULT_CHECKPOINT), "the shipped checkpoint assets/hogan_synthetic.pt is missing"
    res = run(DEFAULT_CHECKPOINT, str(tmp_path / "edit"), text="HOGAN 2022", num_targets=2)
    assert res["change_in_object"] > 0.03
    assert res["change_in_object"] > 10 * res["change_in_background"]


def test_entry_points_have_help():
    for mod in (["train.py"], ["test.py"], ["-m", "hogan.data.synthetic"], ["-m", "hogan.apps.pose_transfer"],
                ["-m", "hogan.apps.edit_texture"]):
        res = subprocess.run([sys.executable, *mod, "--help"], cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert res.returncode == 0 and "usage" in res.stdout.lower(), mod


def test_keypoint_metric_in_the_evaluation(tiny_checkpoint, tmp_path):
    """test.py's keypoint metric: the target pose's keypoints from the pipeline's hand; the ground
    truth scored as the generated image gives exactly zero paired differences."""
    pytest.importorskip("ai_edge_litert")
    from hogan.apps import load_inference
    from hogan.apps.evaluation import _target_keypoints, run_test
    from hogan.data.factory import build_frame_dataset
    from hogan.metrics.evaluate import choose_pairs, evaluate, make_protocol

    res = run_test(tiny_checkpoint, str(tmp_path / "kp"), num_pairs=4, write_images=False, verbose=False)
    assert res["keypoints"]["num_pairs"] == 4 and res["keypoints"]["num_skipped"] == 0
    assert json.load(open(tmp_path / "kp" / "metrics.json"))["keypoints"] == res["keypoints"]
    model = load_inference(tiny_checkpoint)
    base = build_frame_dataset(model.config.data, "test")
    pairs, label = choose_pairs(base, 0, 4, use_fixed=True)

    def oracle(batch):
        out = model.generate(batch, method="coarse")
        return {"image": batch["tgt"]["image"], "maps": out["maps"]}

    got = evaluate(oracle, base, pairs, str(tmp_path / "oracle"), protocol=make_protocol("synthetic", "test", 64, 4,
                   label, 0), write_images=False, progress=False, keypoints=_target_keypoints(model.pipeline.hand_model))
    diff = got["keypoints"]["all"]["difference"]
    assert diff["mean_error_px"]["mean"] == 0 and diff["pck"]["mean"] == 0
    assert got["keypoints"]["all"]["generated"] == got["keypoints"]["all"]["ground_truth"]
    off = run_test(tiny_checkpoint, str(tmp_path / "nokp"), num_pairs=2, write_images=False, verbose=False,
                   keypoints=False)
    assert "keypoints" not in off
