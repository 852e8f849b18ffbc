"""Novel-condition data creation (python -m hogan.apps.augment) on the tiny synthetic set."""
import json
import math
import os
import pickle
import subprocess
import sys

import numpy as np
import pytest
import torch
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = os.path.join(ROOT, "configs", "synthetic_tiny.yaml")


def _tiny_args():
    with open(TINY) as f:
        return dict(yaml.safe_load(f)["data"]["args"])


@pytest.fixture(scope="module")
def tiny_set(synthetic_cache):
    """The tiny synthetic set's folder (3 train + 2 test sequences of 4 frames, 64 px)."""
    from hogan.data.synthetic import SyntheticDataset

    return SyntheticDataset(split="train", progress=False, **_tiny_args()).root


def _run(tiny_set, out, *extra):
    from hogan.apps.augment import main

    assert main(["--source-set", tiny_set, "--out", str(out), "--no-progress", *extra]) == 0
    with open(os.path.join(out, "summary.json")) as f:
        return json.load(f)


@pytest.fixture(scope="module")
def coarse_run(tiny_set, tmp_path_factory):
    out = tmp_path_factory.mktemp("aug") / "coarse"
    return out, _run(tiny_set, out, "--per-frame", "3", "--method", "coarse", "--seed", "5")


@pytest.fixture(scope="module")
def truth_run(tiny_set, tmp_path_factory):
    out = tmp_path_factory.mktemp("aug") / "truth"
    return out, _run(tiny_set, out, "--per-frame", "3", "--method", "truth", "--seed", "5")


def _conditions(out):
    with open(os.path.join(out, "conditions.json")) as f:
        return json.load(f)["conditions"]


def _meta(out, seq, fid, split="train"):
    with open(os.path.join(out, split, seq, "meta", fid + ".pkl"), "rb") as f:
        return pickle.load(f)


# ---------------------------------------------------------------------------------- geometry units

def test_rest_grasp_inverts_compose_pose_and_view_rotation_is_rigid():
    from hogan.apps.novel_conditions import rest_grasp, rotate_group
    from hogan.data.synthetic.grasp import compose_pose, random_rotation, rodrigues

    rng = np.random.default_rng(0)
    j0 = rng.normal(size=3) * 0.05
    pose = {"hand_pose": rng.normal(size=48) * 0.3, "hand_trans": rng.normal(size=3) * 0.1,
            "obj_rot": random_rotation(rng, 180), "obj_trans": np.array([0.0, 0.0, 0.5]) + rng.normal(size=3) * 0.05}
    g = rest_grasp(pose["hand_pose"], pose["hand_trans"], pose["obj_rot"], pose["obj_trans"], j0)
    back = compose_pose(g["view"], g["finger_pose"], g["rest_rot"], g["rest_centre"], g["transl"], j0)
    for k in pose:
        np.testing.assert_allclose(back[k], pose[k], atol=1e-12)
    # Turning the group: points move rigidly about the centre, the grasp (rest frame) is unchanged.
    V, c = random_rotation(rng, 30), rng.normal(size=3)
    rot = rotate_group(pose, V, c, j0)
    x_rest = rng.normal(size=3) * 0.05
    hand_pt = lambda p: rodrigues(p["hand_pose"][:3]) @ (x_rest - j0) + j0 + p["hand_trans"]  # noqa: E731
    np.testing.assert_allclose(hand_pt(rot), V @ (hand_pt(pose) - c) + c, atol=1e-12)
    x_model = rng.normal(size=3) * 0.05
    np.testing.assert_allclose(rot["obj_rot"] @ x_model + rot["obj_trans"],
                               V @ (pose["obj_rot"] @ x_model + pose["obj_trans"] - c) + c, atol=1e-12)
    g2 = rest_grasp(rot["hand_pose"], rot["hand_trans"], rot["obj_rot"], rot["obj_trans"], j0)
    np.testing.assert_allclose(g2["rest_rot"], g["rest_rot"], atol=1e-9)
    np.testing.assert_allclose(g2["rest_centre"], g["rest_centre"], atol=1e-9)


def test_winding_numbers_and_penetration_checks():
    from hogan.apps.novel_conditions import CheckSettings, GeometryChecks, winding_numbers
    from hogan.hand import load_hand_model
    from hogan.objects.procedural import load_procedural_object

    box = load_procedural_object("cracker_box", max_faces=600)
    v = box.verts.double().numpy()
    lo, hi = v.min(0), v.max(0)
    c = (lo + hi) / 2
    inside = np.stack([c, c + 0.4 * (hi - c), c - 0.4 * (hi - c)])
    outside = np.stack([hi + 0.01, lo - 0.02, c + np.array([0.0, 0.0, 1.5]) * (hi - c)])  # the last: beyond a face
    w = np.abs(winding_numbers(np.concatenate([inside, outside]), v, box.faces.numpy()))
    assert (w[:3] > 0.9).all() and (w[3:] < 0.1).all(), w
    hand = load_hand_model("procedural").eval()
    chk = GeometryChecks(hand, {"cracker_box": box}, CheckSettings(max_penetration=0.005, max_gap=0.01))
    with torch.no_grad():
        rest = hand(global_orient=torch.zeros(1, 3), hand_pose=torch.zeros(1, 45), betas=torch.zeros(1, 10),
                    transl=torch.zeros(1, 3)).vertices[0].double().numpy()
    palm = rest.mean(0)
    eye = np.eye(3)
    # The box centred on the hand's centre: deep penetration; far away: no contact; just touching: fine.
    pen, gap = chk.penetration(rest, "cracker_box", eye, palm - c)
    assert pen > 0.01 and gap == 0
    pen, gap = chk.penetration(rest, "cracker_box", eye, palm - c + np.array([0.0, 0.0, 1.0]))
    assert pen == 0 and gap > 0.5
    top = rest[rest[:, 2].argmax()]  # the box's bottom face centred 2 mm above the highest hand vertex
    pen, gap = chk.penetration(rest, "cracker_box", eye, np.array([top[0] - c[0], top[1] - c[1], top[2] + 0.002 - lo[2]]))
    assert pen == 0 and 0.0015 < gap < 0.005  # the surface sample is a few mm apart
    m = {"outside": 0.0, "penetration_mm": 6.0, "gap_mm": 0.0}
    assert chk.reason(m) == "penetration" and chk.reason(m, allowance_mm=2.0) is None
    assert chk.reason({**m, "outside": 0.5}) == "out_of_frame"
    assert chk.reason({"outside": 0.0, "penetration_mm": 0.0, "gap_mm": 11.0}) == "no_contact"


# ---------------------------------------------------------------------------------- the CLI

def test_written_set_loads_and_its_annotations_reproject(tiny_set, coarse_run):
    """coarse: outside the target's rendered foreground the written image is the source image; the
    read-back annotations reproduce the written image, masks and joints."""
    from hogan.apps.augment import _derived_config
    from hogan.data import collate_pairs
    from hogan.data.sample import validate_sample
    from hogan.data.synthetic import SyntheticDataset
    from hogan.inference import HOGANInference

    out, summary = coarse_run
    src = SyntheticDataset(root=tiny_set, split="train")
    ds = SyntheticDataset(root=str(out), split="train")
    assert summary["conditions"] == 3 * len(src) and summary["source_frames"] == len(src)
    assert len(ds) == summary["kept"] > 0
    assert summary["kept"] + sum(summary["dropped"].values()) == summary["conditions"]
    assert os.path.isfile(os.path.join(out, "contact_sheet.png")) and os.path.isfile(os.path.join(out, "test_pairs.json"))
    model = HOGANInference(_derived_config(src), base=src)
    for k in range(len(ds)):
        s = ds[k]
        validate_sample(s, f"augmented[{k}]")
        seq, fid = ds.frame_ids()[k]
        meta = _meta(out, seq, fid)
        assert set(meta) >= {"srcSeq", "srcFrame", "condition", "method"} and meta["method"] == "coarse"
        assert all(isinstance(v, (np.ndarray, str, int, float)) for v in meta.values())
        source = src[src.index_of(meta["srcSeq"], meta["srcFrame"])]
        res = model.generate(collate_pairs([{"src": source, "tgt": s}]), method="coarse")
        fg = res["maps"].mask_fg_tgt[0, 0]
        written_fg = torch.maximum(s["mask_hand"], s["mask_obj"])[0]
        assert (written_fg != fg).float().mean() < 0.002  # the seg is the annotations' rendered mask
        assert fg.sum() > 20
        diff = (s["image"] - res["image"][0]).abs().amax(0)
        assert (diff <= 1.5 / 127.5).float().mean() > 0.995, float(diff.mean())  # only 8-bit rounding
        outside = fg < 0.5
        assert (s["image"] - source["image"]).abs().amax(0)[outside].max() <= 1.5 / 127.5
        assert (s["image"] - source["image"]).abs().amax(0)[~outside].mean() > 0.02
        with torch.no_grad():
            hp = s["hand_pose"][None]
            j = model.pipeline.hand_model(global_orient=hp[:, :3], hand_pose=hp[:, 3:], betas=s["hand_betas"][None],
                                          transl=s["hand_trans"][None]).joints[0]
        assert torch.allclose(j, s["hand_joints"], atol=1e-5)
        uv = s["hand_joints"] @ s["K"].T
        uv = uv[:, :2] / uv[:, 2:]
        assert ((uv > -0.5) & (uv < 63.5)).all()  # joints in the frame (the out-of-frame check)


def test_truth_is_the_synthetic_render_of_the_written_annotations(tiny_set, truth_run):
    from hogan.apps.augment import TruthRenderer
    from hogan.data.synthetic import SyntheticDataset
    from hogan.data.synthetic.render import render_frames

    out, summary = truth_run
    assert summary["method"] == "truth" and summary["kept"] > 0
    src = SyntheticDataset(root=tiny_set, split="train")
    tr = TruthRenderer(src)
    # The renderer with the stored skin reproduces a source frame's own image (up to 8-bit textures).
    s0 = src[0]
    again = tr.render(s0["seq"], s0["obj_name"], s0["hand_betas"], s0["K"].numpy(),
                      [{k: s0[k].double().numpy() for k in ("hand_pose", "hand_trans", "obj_rot", "obj_trans")}])[0]
    assert (again - s0["image"]).abs().mean() < 0.01
    ds = SyntheticDataset(root=str(out), split="train")
    for k in range(len(ds)):
        s = ds[k]
        pose = {key: s[key].double().numpy() for key in ("hand_pose", "hand_trans", "obj_rot", "obj_trans")}
        img = tr.render(s["seq"], s["obj_name"], s["hand_betas"], s["K"].numpy(), [pose])[0]
        diff = (img - s["image"]).abs().amax(0)
        assert (diff <= 1.5 / 127.5).float().mean() > 0.995, float(diff.mean())
        atlas, bg = tr._textures(s["seq"], s["obj_name"])
        _, frag, _ = render_frames(tr.ctx, tr.cfg, s["obj_name"], s["hand_betas"], atlas, bg, s["K"].double().numpy(),
                                   [pose])
        fg = (frag.pix_to_face[0] >= 0).float()
        assert (fg != torch.maximum(s["mask_hand"], s["mask_obj"])[0]).float().mean() < 0.002


def test_same_seed_same_conditions_for_every_method(tiny_set, coarse_run, truth_run, tmp_path):
    (c_out, c_sum), (t_out, t_sum) = coarse_run, truth_run
    a, b = _conditions(c_out), _conditions(t_out)
    keys = ("id", "hand_pose", "hand_trans", "obj_rot", "obj_trans", "donor", "status", "seq", "frame")
    assert [{k: r.get(k) for k in keys} for r in a] == [{k: r.get(k) for k in keys} for r in b]
    assert c_sum["kept"] == t_sum["kept"] and c_sum["dropped"] == t_sum["dropped"]
    for r in a:
        if r["status"] == "kept":
            ma, mb = _meta(c_out, r["seq"], r["frame"]), _meta(t_out, r["seq"], r["frame"])
            for key in ("handPose", "handTrans", "objRot", "objTrans", "handJoints3D"):
                np.testing.assert_array_equal(ma[key], mb[key])
    # A subset of the frames draws the same conditions for those frames; another seed draws others.
    sub = _run(tiny_set, tmp_path / "sub", "--per-frame", "3", "--method", "coarse", "--seed", "5",
               "--sequences", "T0001")
    rows = [r for r in a if r["src_seq"] == "T0001"]
    assert sub["conditions"] == len(rows)
    assert [r["hand_pose"] for r in _conditions(tmp_path / "sub")] == [r["hand_pose"] for r in rows]
    _run(tiny_set, tmp_path / "other", "--per-frame", "3", "--method", "coarse", "--seed", "6")
    other = _conditions(tmp_path / "other")
    assert all(x["hand_pose"] != y["hand_pose"] for x, y in zip(a, other))


def test_strict_settings_drop_and_count(tiny_set, tmp_path):
    from hogan.data.synthetic import SyntheticDataset

    # Big views with no vertex allowed outside, no penetration allowed: both reasons occur.
    s = _run(tiny_set, tmp_path / "strict", "--per-frame", "4", "--method", "coarse", "--max-view-deg", "180",
             "--max-penetration-mm", "0.5")
    rows = _conditions(tmp_path / "strict")
    assert s["dropped"]["out_of_frame"] > 0 and s["dropped"]["penetration"] > 0
    for reason, n in s["dropped"].items():
        assert n == sum(r["status"] == reason for r in rows)
    assert s["kept"] == sum(r["status"] == "kept" for r in rows) == len(SyntheticDataset(root=str(tmp_path / "strict")))
    assert all(r["penetration_mm"] > 0.5 for r in rows if r["status"] == "penetration")
    assert all(r["outside"] > 0 for r in rows if r["status"] == "out_of_frame")
    assert s["failed"]["penetration"] >= s["dropped"]["penetration"]
    # Area thresholds no hand can meet: everything past the pose checks is dropped as too small.
    s = _run(tiny_set, tmp_path / "small", "--per-frame", "2", "--method", "coarse", "--min-hand-area", "0.9")
    assert s["kept"] == 0 and s["dropped"]["hand_too_small"] > 0
    assert s["dropped"]["hand_too_small"] == s["conditions"] - sum(
        n for r, n in s["dropped"].items() if r != "hand_too_small")
    assert len(SyntheticDataset(root=str(tmp_path / "small"))) == 0
    s = _run(tiny_set, tmp_path / "obj", "--per-frame", "2", "--method", "coarse", "--min-obj-area", "0.9")
    assert s["kept"] == 0 and s["dropped"]["object_too_small"] > 0
    s = _run(tiny_set, tmp_path / "gap", "--per-frame", "2", "--method", "coarse", "--max-inhand-deg", "180",
             "--max-gap-mm", "0.01", "--max-penetration-mm", "1000")
    assert s["dropped"]["no_contact"] > 0


class _EveryOther:
    """A keypoint check failing every other condition it sees."""

    name, unit, threshold = "every_other", "px", 5.0

    def __init__(self):
        self.seen = 0

    def __call__(self, images, tgt, hand_model):
        assert images.shape[1:] == (3, 64, 64) and images.min() >= -1 and tgt["K"].shape[1:] == (3, 3)
        out = np.array([0.0 if (self.seen + b) % 2 == 0 else math.inf for b in range(images.shape[0])])
        self.seen += images.shape[0]
        return out


def test_keypoint_step_is_pluggable(tiny_set, tmp_path):
    from hogan.apps.augment import augment

    check = _EveryOther()
    s = augment(tiny_set, str(tmp_path / "kp"), 2, method="coarse", seed=1, keypoint_check=check, progress=False)
    assert s["keypoint_filter"] == "every_other" and check.seen > 0
    assert s["failed"]["keypoints"] == check.seen // 2
    assert s["dropped"]["keypoints"] >= 1 and s["kept"] >= 1
    rows = _conditions(tmp_path / "kp")
    assert all("keypoint_error" in r for r in rows if r["status"] in ("kept", "keypoints"))


def test_mediapipe_keypoint_check_on_truth_renders(truth_run):
    """The MediaPipe check finds the hand of ground-truth renders near the target pose; not of a grey image."""
    from hogan.apps.novel_conditions import keypoint_module_available, load_keypoint_check

    if not keypoint_module_available():
        with pytest.raises(ValueError, match="keypoints.py"):
            load_keypoint_check("mediapipe", 0.25)
        pytest.skip("hogan/metrics/keypoints.py is not in this checkout")
    pytest.importorskip("ai_edge_litert")
    from hogan.data import collate_samples
    from hogan.data.synthetic import SyntheticDataset
    from hogan.hand import load_hand_model

    out, _ = truth_run
    ds = SyntheticDataset(root=str(out), split="train")
    samples = [ds[k] for k in range(min(len(ds), 6))]
    tgt = collate_samples(samples)
    check = load_keypoint_check("mediapipe", 0.25)
    hand = load_hand_model("procedural").eval()
    err = check(tgt["image"], tgt, hand)
    assert err.shape == (len(samples),)
    assert np.median(err) < 0.25, err
    grey = check(torch.zeros_like(tgt["image"]), tgt, hand)
    assert (grey > 0.25).all(), grey


def test_bad_inputs_are_clear_errors(tiny_set, tmp_path, capsys):
    from hogan.apps.augment import augment, main
    from hogan.apps.novel_conditions import load_keypoint_check
    from hogan.inference import DEFAULT_CHECKPOINT
    from hogan.utils.cli import run_cli

    (tmp_path / "notaset").mkdir()
    assert run_cli(main, ["--source-set", str(tmp_path / "notaset"), "--out", str(tmp_path / "o"), "--per-frame", "1"]) == 2
    assert "not a synthetic set" in capsys.readouterr().err
    assert run_cli(main, ["--source-set", tiny_set, "--out", str(tmp_path), "--per-frame", "1"]) == 2
    assert "already exists" in capsys.readouterr().err
    assert run_cli(main, ["--source-set", tiny_set, "--out", str(tmp_path / "o"), "--per-frame", "0",
                          "--method", "coarse"]) == 2
    assert "--per-frame" in capsys.readouterr().err
    if os.path.isfile(DEFAULT_CHECKPOINT):  # the shipped 128 px model on the 64 px tiny set
        assert run_cli(main, ["--source-set", tiny_set, "--out", str(tmp_path / "o"), "--per-frame", "1"]) == 2
        err = capsys.readouterr().err
        assert "128px" in err and "64px" in err
    with pytest.raises(ValueError, match="--sequences"):
        augment(tiny_set, str(tmp_path / "o"), 1, method="coarse", sequences=["NOPE"], progress=False)
    with pytest.raises(ValueError, match="--max-view-deg"):
        main(["--source-set", tiny_set, "--out", str(tmp_path / "o"), "--per-frame", "1", "--max-view-deg", "200"])
    with pytest.raises(ValueError, match="split folder"):
        augment(os.path.join(tiny_set, "train"), str(tmp_path / "o"), 1, method="coarse", split="test", progress=False)
    with pytest.raises(ValueError, match="MODULE:FACTORY"):
        load_keypoint_check("nonsense", 1.0)
    assert not os.path.exists(tmp_path / "o")  # nothing half-written


def test_help():
    res = subprocess.run([sys.executable, "-m", "hogan.apps.augment", "--help"], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0 and "--per-frame" in res.stdout and "truth" in res.stdout


@pytest.fixture(scope="module")
def tiny_checkpoint(synthetic_cache, tmp_path_factory):
    """The tiny config trained for two steps (64x64), as tests/test_apps.py does."""
    from hogan.training import Trainer, load_config

    out = str(tmp_path_factory.mktemp("run"))
    Trainer(load_config(TINY, [f"train.out_dir={out}", "train.max_steps=2", "data.num_workers=0"]), progress=False).fit()
    return os.path.join(out, "export.pt")


def test_hogan_method_keeps_the_same_conditions(tiny_set, coarse_run, tiny_checkpoint, tmp_path):
    from hogan.data.synthetic import SyntheticDataset

    c_out, c_sum = coarse_run
    s = _run(tiny_set, tmp_path / "hogan", "--per-frame", "3", "--seed", "5", "--checkpoint", tiny_checkpoint)
    assert s["method"] == "hogan" and s["checkpoint"] == tiny_checkpoint
    assert s["kept"] == c_sum["kept"] and s["dropped"] == c_sum["dropped"]
    assert [r["status"] for r in _conditions(tmp_path / "hogan")] == [r["status"] for r in _conditions(c_out)]
    a, b = SyntheticDataset(root=str(tmp_path / "hogan")), SyntheticDataset(root=str(c_out))
    assert not torch.equal(a[0]["image"], b[0]["image"])  # the generator's image, not the coarse one
    assert torch.equal(a[0]["hand_pose"], b[0]["hand_pose"]) and torch.equal(a[0]["mask_hand"], b[0]["mask_hand"])
