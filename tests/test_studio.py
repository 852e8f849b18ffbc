"""HOGAN Studio: the pose maths, the cached engine (equal to the uncached model), uploads and their
errors, the command line, and the page itself in a real headless Chromium.

The browser tests drive ``/usr/bin/chromium`` (or ``$HOGAN_CHROMIUM``) through Playwright's
``executable_path`` (nothing is downloaded; ``playwright install`` is not needed) and skip, saying
why, where gradio, playwright or Chromium is not installed. ``HOGAN_STUDIO_SCREENSHOT=<path>``
makes the slider test save a screenshot of the page there (``benchmarks/studio_screenshot.py``
writes ``assets/studio.png`` the same way).
"""
import math
import os
import pickle
import socket
import subprocess
import sys
import urllib.request

import numpy as np
import pytest
import torch

from hogan.apps.studio_pose import (FINGER_JOINTS, FINGERS, Controls, apply_controls, controls_from_dict,
                                    euler_matrix, finger_pose_with, hand_kinematics, hand_object_centre,
                                    interpolate_controls, matrix_to_rotvec, orbit_matrix, rotvec_to_matrix)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CHROMIUM = os.environ.get("HOGAN_CHROMIUM", "/usr/bin/chromium")


# ----------------------------------------------------------------------------------------------
# fixtures

@pytest.fixture(scope="module")
def hand():
    from hogan.hand import load_hand_model

    return load_hand_model("procedural").eval()


@pytest.fixture(scope="module")
def kin(hand):
    return hand_kinematics(hand, torch.zeros(10))


def _sample(seed=0):
    """A hand-object pose in front of the camera (no image needed by the pose maths)."""
    g = torch.Generator().manual_seed(seed)
    rot = torch.linalg.qr(torch.randn(3, 3, generator=g, dtype=torch.float64)).Q
    rot = (rot * torch.linalg.det(rot)).float()
    pose = torch.zeros(48)
    pose[:3] = torch.randn(3, generator=g) * 0.8
    pose[3:] = torch.rand(45, generator=g) * 0.3
    return {"hand_pose": pose, "hand_betas": torch.zeros(10), "hand_trans": torch.tensor([0.02, -0.01, 0.45]),
            "obj_rot": rot, "obj_trans": torch.tensor([0.05, 0.01, 0.47]), "obj_name": "mug",
            "K": torch.tensor([[280.0, 0, 63.5], [0, 280.0, 63.5], [0, 0, 1]]), "image": torch.zeros(3, 128, 128)}


def _posed(hand, s):
    """``(hand verts, hand joints)`` of a sample, camera space."""
    with torch.no_grad():
        p = s["hand_pose"][None]
        out = hand(global_orient=p[:, :3], hand_pose=p[:, 3:], betas=s["hand_betas"][None], transl=s["hand_trans"][None])
    return out.vertices[0].double(), out.joints[0].double()


def _project(K, x):
    x = torch.as_tensor(x, dtype=torch.float64)
    y = K.double() @ x
    return y[:2] / y[2]


# ----------------------------------------------------------------------------------------------
# the pose maths

def test_neutral_controls_leave_the_sample_bit_identical(kin):
    s = _sample()
    t = apply_controls(s, Controls(), kin)
    for k in ("hand_pose", "hand_trans", "obj_rot", "obj_trans"):
        assert torch.equal(t[k], s[k]), k
        assert t[k] is not s[k]  # new tensors: the source is never edited in place
    assert t["K"] is s["K"] and t["image"] is s["image"]


def test_curl_zero_keeps_that_fingers_pose(kin):
    s = _sample()
    curl = (0.0, 0.7, 0.0, -0.4, 0.0)
    fp = finger_pose_with(s["hand_pose"][3:], curl, (0.0,) * 5, kin).reshape(15, 3)
    base = s["hand_pose"][3:].reshape(15, 3)
    for f, c in zip(FINGERS, curl):
        rows = [j - 1 for j in FINGER_JOINTS[f]]
        if c == 0:
            assert torch.equal(fp[rows], base[rows]), f
        else:
            assert not torch.allclose(fp[rows], base[rows]), f


def test_curl_one_closes_and_minus_one_opens_to_the_limits(hand, kin):
    s = _sample()
    for c, col in ((1.0, 1), (-1.0, 0), (0.5, None)):
        fp = finger_pose_with(s["hand_pose"][3:], (0, c, 0, 0, 0), (0,) * 5, kin)
        ang = hand.pose_to_angles(fp[None])[0]
        ang0 = hand.pose_to_angles(s["hand_pose"][3:][None])[0]
        for j in FINGER_JOINTS["index"]:
            lo, hi = hand.joint_limits[j - 1, 0]
            want = (lo, hi)[col] if col is not None else ang0[j - 1, 0] + 0.5 * (hi - ang0[j - 1, 0])
            assert abs(float(ang[j - 1, 0] - want)) < 1e-5
            assert torch.allclose(ang[j - 1, 1:], ang0[j - 1, 1:], atol=1e-6)  # abduction and twist untouched


def test_spread_moves_fingers_away_from_the_middle_finger(hand, kin):
    s = _sample()
    fp = finger_pose_with(s["hand_pose"][3:], (0,) * 5, (0, 1.0, 0, 1.0, 0), kin)
    ang = hand.pose_to_angles(fp[None])[0]
    i, r = FINGER_JOINTS["index"][0] - 1, FINGER_JOINTS["ring"][0] - 1
    assert abs(float(ang[i, 1] - hand.joint_limits[i, 1, 1])) < 1e-5  # index: toward the thumb (+)
    assert abs(float(ang[r, 1] - hand.joint_limits[r, 1, 0])) < 1e-5  # ring: away from it (-)


def test_curl_needs_joint_frames(kin):
    from hogan.apps.studio_pose import HandKinematics

    bare = HandKinematics(root=kin.root)
    s = _sample()
    assert torch.equal(apply_controls(s, Controls(orbit=(5, 0)), bare)["hand_pose"][3:], s["hand_pose"][3:])
    with pytest.raises(ValueError, match="joint frames"):
        apply_controls(s, Controls(curl=(0.5, 0, 0, 0, 0)), bare)


def test_orbit_zero_is_the_unchanged_camera(kin):
    s = _sample()
    t = apply_controls(s, Controls(orbit=(0.0, 0.0), curl=(0.2, 0, 0, 0, 0)), kin)
    assert torch.equal(t["hand_trans"], s["hand_trans"]) and torch.equal(t["obj_rot"], s["obj_rot"])
    assert torch.equal(t["obj_trans"], s["obj_trans"]) and torch.equal(t["hand_pose"][:3], s["hand_pose"][:3])
    assert t["K"] is s["K"]


def test_orbit_is_a_rigid_turn_about_the_hand_object_centre(hand, kin):
    s = _sample(1)
    v0, j0 = _posed(hand, s)
    # The pivot is the midpoint of the wrist joint (as the hand model poses it) and the object centre.
    c = 0.5 * (j0[0].numpy() + s["obj_trans"].double().numpy())
    assert np.allclose(hand_object_centre(s["hand_trans"], s["obj_trans"], kin), c, atol=1e-6)
    t = apply_controls(s, Controls(orbit=(25.0, -18.0)), kin)
    R = torch.from_numpy(orbit_matrix((25.0, -18.0)))
    cc = torch.from_numpy(c)
    # The posed hand (through the hand model) is the turned hand, so the root maths is right.
    v1, j1 = _posed(hand, t)
    assert torch.allclose(v1, (v0 - cc) @ R.T + cc, atol=2e-6)
    # The object: X -> R (X - c) + c.
    x = torch.tensor([0.01, -0.02, 0.03], dtype=torch.float64)
    xo = s["obj_rot"].double() @ x + s["obj_trans"].double()
    x1 = t["obj_rot"].double() @ x + t["obj_trans"].double()
    assert torch.allclose(x1, R @ (xo - cc) + cc, atol=1e-6)
    # The centre keeps its projection (it is the pivot) and is again the centre of the new pose;
    # other points move.
    c1 = 0.5 * (j1[0].numpy() + t["obj_trans"].double().numpy())
    assert np.allclose(c1, c, atol=1e-6)
    assert torch.allclose(_project(t["K"], c1), _project(s["K"], c), atol=1e-4)
    assert float((_project(s["K"], j1[5]) - _project(s["K"], j0[5])).norm()) > 1.0  # pixels


def test_orbit_is_limited_to_30_degrees():
    Controls(orbit=(30.0, -30.0))
    for bad in ((31.0, 0.0), (0.0, -30.5)):
        with pytest.raises(ValueError, match="orbit"):
            Controls(orbit=bad)


@pytest.mark.parametrize("bad", [{"curl": (1.5, 0, 0, 0, 0)}, {"spread": (0, 0, 0, 0)}, {"wrist": (float("nan"), 0, 0)},
                                 {"obj_offset": (0.6, 0, 0)}, {"orbit": ("a", 0)}])
def test_bad_controls_name_the_field(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        Controls(**bad)
    with pytest.raises(ValueError, match="unknown control"):
        controls_from_dict({"zoom": (1,)})


def test_object_offset_is_along_the_hand_axes_after_the_rotation(kin):
    s = _sample(2)
    R_g = torch.from_numpy(rotvec_to_matrix(s["hand_pose"][:3].double().numpy()))
    d = (0.01, -0.02, 0.015)
    t = apply_controls(s, Controls(obj_offset=d), kin)
    assert torch.allclose(t["obj_trans"].double(), s["obj_trans"].double() + R_g @ torch.tensor(d, dtype=torch.float64),
                          atol=1e-6)
    assert torch.allclose(t["obj_rot"], s["obj_rot"], atol=1e-6)
    # A rotation turns the object about its own centre; the offset does not turn with it.
    t2 = apply_controls(s, Controls(obj_rot=(0, 40, 10), obj_offset=d), kin)
    assert torch.allclose(t2["obj_trans"], t["obj_trans"], atol=1e-6)
    R_o = R_g @ torch.from_numpy(euler_matrix((0, 40, 10))) @ R_g.T @ s["obj_rot"].double()
    assert torch.allclose(t2["obj_rot"].double(), R_o, atol=1e-6)
    # Offsets add: d1 then d2 is d1 + d2.
    d1, d2 = (0.01, 0.0, 0.0), (0.0, 0.02, -0.01)
    a = apply_controls(apply_controls(s, Controls(obj_offset=d1), kin), Controls(obj_offset=d2), kin)
    b = apply_controls(s, Controls(obj_offset=tuple(x + y for x, y in zip(d1, d2))), kin)
    assert torch.allclose(a["obj_trans"], b["obj_trans"], atol=1e-6)


def test_wrist_turns_the_hand_about_the_wrist_and_carries_the_object(hand, kin):
    s = _sample(3)
    t = apply_controls(s, Controls(wrist=(20.0, -35.0, 10.0)), kin)
    _, j0 = _posed(hand, s)
    v1, j1 = _posed(hand, t)
    assert torch.allclose(j1[0], j0[0], atol=1e-6)  # the wrist stays
    assert float((j1[8] - j0[8]).norm()) > 0.01     # the fingers move
    R_g0 = rotvec_to_matrix(s["hand_pose"][:3].double().numpy())
    R_g1 = rotvec_to_matrix(t["hand_pose"][:3].double().numpy())
    assert np.allclose(R_g1, R_g0 @ euler_matrix((20.0, -35.0, 10.0)), atol=1e-6)
    w = j0[0]
    # The object's pose relative to the hand is kept (held).
    rel0 = (R_g0.T @ s["obj_rot"].double().numpy(), R_g0.T @ (s["obj_trans"].double() - w).numpy())
    rel1 = (R_g1.T @ t["obj_rot"].double().numpy(), R_g1.T @ (t["obj_trans"].double() - w).numpy())
    assert np.allclose(rel0[0], rel1[0], atol=1e-6) and np.allclose(rel0[1], rel1[1], atol=1e-6)


def test_rotvec_round_trip_including_near_pi():
    g = np.random.default_rng(0)
    for theta in (0.0, 1e-8, 0.3, 2.0, math.pi - 1e-6, math.pi):
        axis = g.normal(size=3)
        axis /= np.linalg.norm(axis)
        R = rotvec_to_matrix(theta * axis)
        assert np.allclose(rotvec_to_matrix(matrix_to_rotvec(R)), R, atol=1e-7), theta


def test_interpolate_controls_keeps_the_keyframes():
    a, b = Controls(curl=(0, 1, 0, 0, 0)), Controls(curl=(0, 0, 0, 0, 0), orbit=(20, 0))
    out = interpolate_controls([a, b, a], 4)
    assert len(out) == 9 and out[0] == a and out[4] == b and out[-1] == a
    assert abs(out[2].curl[1] - 0.5) < 1e-12 and abs(out[2].orbit[0] - 10) < 1e-12
    with pytest.raises(ValueError):
        interpolate_controls([], 3)


def test_default_threads_leave_a_core_for_the_browser(monkeypatch):
    from hogan.apps.studio import default_threads

    for cpus, want in ((1, 1), (2, 1), (3, 2), (16, 4), (None, 1)):
        monkeypatch.setattr(os, "cpu_count", lambda c=cpus: c)
        assert default_threads() == want, cpus


def test_slider_values_round_trip():
    from hogan.apps.studio import controls_of, slider_values

    c = Controls(curl=(0.1, 0.2, 0.3, 0.4, 0.5), spread=(-0.5, 0, 0, 0, 1), wrist=(1, 2, 3), obj_rot=(4, 5, 6),
                 obj_offset=(0.01, -0.02, 0.03), orbit=(-30, 30))
    assert controls_of(slider_values(c)) == c
    assert slider_values(c)[-5:-2] == pytest.approx([1.0, -2.0, 3.0])  # centimetres on the page


# ----------------------------------------------------------------------------------------------
# the engine: cached, and equal to the uncached model

@pytest.fixture(scope="module")
def model():
    from hogan.apps.common import load_inference

    return load_inference()


@pytest.fixture(scope="module")
def source(model):
    from hogan.apps.studio_sources import synthetic_source

    return synthetic_source(model, 0)


@pytest.fixture()
def engine(model, source):
    from hogan.apps.studio_engine import StudioEngine

    e = StudioEngine(model)
    e.set_source(source)
    return e


@pytest.fixture()
def make_studio(model):
    """``make_studio(**kwargs)``: a :class:`hogan.apps.studio.Studio` of the shipped model, closed afterwards."""
    from hogan.apps.studio import Studio

    made = []

    def make(**kwargs):
        made.append(Studio(model, **kwargs))
        return made[-1]

    yield make
    for st in made:
        st.close()


def _reference(model, source, target, texture=None):
    from hogan.data import collate_pairs

    batch = collate_pairs([{"src": source, "tgt": target}])
    with torch.no_grad():
        return model.generate(batch, object_texture=texture)


@pytest.mark.parametrize("controls", [Controls(), Controls(curl=(0.3, 0.6, -0.2, 0.1, 0.4), spread=(0, 0.5, 0, -0.5, 1)),
                                      Controls(wrist=(15, -10, 5), obj_rot=(0, 30, 0), obj_offset=(0.01, 0, 0),
                                               orbit=(25, -12))])
def test_engine_update_equals_the_uncached_model(engine, model, source, controls):
    res = engine.update(controls, keypoints=True, masks=True)
    ref = _reference(model, source, res.target)
    assert torch.equal(res.image, ref["image"][0])
    assert torch.equal(res.coarse, ref["inputs"].tgt.coarse[0])
    assert torch.equal(res.mask_hand, ref["maps"].mask_hand_tgt[0, 0])
    assert torch.equal(res.mask_obj, ref["maps"].mask_obj_tgt[0, 0])
    assert set(res.timings) == {"posing", "surface_maps", "inputs_fills", "generator", "compositing", "total"}
    assert res.strip.dtype == np.uint8 and res.strip.shape[1] > 5 * 128  # five panels
    if controls.is_neutral():  # the source pose redrawn: the model reproduces its source closely
        assert float((res.image - source["image"]).abs().mean()) < 0.1


def test_texture_edit_equals_the_uncached_model(engine, model, source):
    from hogan.apps.edit_texture import contrasting_colour, edit_texture_image
    from hogan.apps.studio_engine import TextureEdit

    c = Controls(obj_rot=(0, 60, 0))
    before = engine.update(c).image
    engine.set_texture_edit(TextureEdit(text="HOGAN", pos=(0.5, 0.5), scale=0.6))
    after = engine.update(c)
    tex = model.pipeline.objects[source["obj_name"]].texture.float()
    edited = edit_texture_image(tex, text="HOGAN", pos=(0.5, 0.5), scale=0.6, color=contrasting_colour(tex, (0.5, 0.5)))
    ref = _reference(model, source, after.target, edited[None])
    assert torch.equal(after.image, ref["image"][0])
    obj = after.mask_obj > 0
    assert float((after.image - before).abs().mean(0)[obj].mean()) > 10 * float((after.image - before).abs().mean(0)[~obj].mean())
    u, v = engine.visible_texture_centre()
    assert 0 <= u <= 1 and 0 <= v <= 1
    engine.set_texture_edit(None)
    assert torch.equal(engine.update(c).image, before)


def test_an_update_runs_no_source_side_work(engine, monkeypatch):
    """After set_source, an update never touches the source side: those functions may not be called."""
    import hogan.render.surface as S
    import hogan.utils.inpaint as inpaint

    def boom(*a, **k):
        raise AssertionError("source-side work during an update")

    monkeypatch.setattr(S, "source_to_atlas", boom)
    monkeypatch.setattr(inpaint, "telea_fill", boom)
    monkeypatch.setattr(engine.pipeline, "complete_hand_texture", boom)
    monkeypatch.setattr(engine.generator.background, "forward", boom)
    monkeypatch.setattr(engine.generator.hand.source_net, "encode_stem", boom)
    res = engine.update(Controls(curl=(0.2, 0.2, 0.2, 0.2, 0.2), orbit=(10, 10)))
    assert torch.isfinite(res.image).all()


def test_keypoints_are_the_target_hands(engine, model):
    from hogan.metrics.keypoints import pose_keypoints_px

    res = engine.update(Controls(orbit=(20, 0)))
    side = {k: res.target[k][None] for k in ("hand_pose", "hand_betas", "hand_trans", "K")}
    assert torch.allclose(res.keypoints, pose_keypoints_px(model.pipeline.hand_model, side)[0], atol=1e-4)


# ----------------------------------------------------------------------------------------------
# uploads

def _write_png(path, image):
    import cv2

    rgb = ((image.permute(1, 2, 0).numpy() + 1) * 127.5).round().clip(0, 255).astype(np.uint8)
    cv2.imwrite(str(path), rgb[:, :, ::-1])
    return rgb


def _meta_of(source):
    from hogan.data.ho3d import matrix_to_rotvec as m2r

    return {"handPose": source["hand_pose"].numpy(), "handBeta": source["hand_betas"].numpy(),
            "handTrans": source["hand_trans"].numpy(), "objRot": m2r(source["obj_rot"].double().numpy()),
            "objTrans": source["obj_trans"].numpy(), "objName": source["obj_name"], "camMat": source["K"].numpy()}


def test_ho3d_upload_gives_the_source_back(model, source, tmp_path):
    from hogan.apps.studio_sources import load_upload

    _write_png(tmp_path / "img.png", source["image"])
    with open(tmp_path / "meta.pkl", "wb") as f:
        pickle.dump(_meta_of(source), f)
    s, notes = load_upload(model, str(tmp_path / "img.png"), str(tmp_path / "meta.pkl"))
    assert notes == []
    assert torch.allclose(s["K"], source["K"], atol=1e-5)
    assert float((s["image"] - source["image"]).abs().max()) < 1.0 / 127
    for k in ("hand_pose", "hand_trans", "obj_trans"):
        assert torch.allclose(s[k], source[k], atol=1e-6), k


def test_non_square_upload_is_cropped_around_hand_and_object(model, source, tmp_path):
    """The source pasted into a wider, taller canvas (K shifted): the crop finds the hand again."""
    from hogan.apps.studio_engine import StudioEngine
    from hogan.apps.studio_sources import load_upload

    rgb = _write_png(tmp_path / "small.png", source["image"])
    canvas = np.zeros((300, 420, 3), np.uint8)
    canvas[100:228, 200:328] = rgb
    import cv2

    cv2.imwrite(str(tmp_path / "wide.png"), canvas[:, :, ::-1])
    meta = _meta_of(source)
    meta["camMat"] = meta["camMat"].copy()
    meta["camMat"][0, 2] += 200
    meta["camMat"][1, 2] += 100
    with open(tmp_path / "meta.pkl", "wb") as f:
        pickle.dump(meta, f)
    s, notes = load_upload(model, str(tmp_path / "wide.png"), str(tmp_path / "meta.pkl"))
    assert any("cropped" in n for n in notes)
    e = StudioEngine(model)
    e.set_source(s)
    vis = e.source_visibility()
    assert vis["hand"] > 200 and vis["object"] > 200
    # The crop's camera sees the hand where the crop shows it: the rendered hand mask covers
    # pixels that differ from the black canvas.
    m = e._src["mask_hand_src"][0, 0] > 0
    assert float((s["image"].mean(0)[m] > -0.9).float().mean()) > 0.95


def test_dexycb_upload_matches_the_ho3d_one(model, source, tmp_path):
    from hogan.apps.studio_sources import load_upload

    _write_png(tmp_path / "img.png", source["image"])
    pose_y = np.concatenate([source["obj_rot"].numpy(), source["obj_trans"].numpy()[:, None]], 1)
    pose_m = np.concatenate([source["hand_pose"].numpy(), source["hand_trans"].numpy()])[None]
    K = source["K"].numpy()
    np.savez(tmp_path / "lab.npz", pose_m=pose_m, pose_y=pose_y[None], betas=source["hand_betas"].numpy(),
             fx=K[0, 0], fy=K[1, 1], ppx=K[0, 2], ppy=K[1, 2], obj_name=source["obj_name"], mano_pca=0)
    s, _ = load_upload(model, str(tmp_path / "img.png"), str(tmp_path / "lab.npz"))
    for k in ("hand_pose", "hand_trans", "obj_rot", "obj_trans", "K"):
        assert torch.allclose(s[k], source[k], atol=1e-5), k
    # DexYCB's own labels are MANO PCA coefficients: the procedural hand cannot read them.
    np.savez(tmp_path / "pca.npz", pose_m=pose_m, pose_y=pose_y, betas=source["hand_betas"].numpy(), K=K,
             obj_name=source["obj_name"])
    from hogan.utils.errors import DataError

    with pytest.raises(DataError, match="PCA"):
        load_upload(model, str(tmp_path / "img.png"), str(tmp_path / "pca.npz"))


class _Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned",))


@pytest.mark.parametrize("case", ["truncated_png", "missing_key", "evil_pickle", "object_npz", "unknown_object",
                                  "wrong_extension", "behind_camera", "outside_image"])
def test_bad_uploads_are_one_clear_sentence(make_studio, source, tmp_path, case):
    from hogan.utils.errors import DataError, UnsafeFileError

    img = tmp_path / "img.png"
    _write_png(img, source["image"])
    meta = _meta_of(source)
    ann = tmp_path / "meta.pkl"
    expect, err = r".", (DataError, UnsafeFileError)
    if case == "truncated_png":
        data = img.read_bytes()
        img.write_bytes(data[: len(data) // 2])
        expect = "truncated"
    elif case == "missing_key":
        del meta["objTrans"]
        expect = "objTrans"
    elif case == "unknown_object":
        meta["objName"] = "021_bleach_cleanser"
        expect = "known objects are"
    elif case == "behind_camera":
        meta["objTrans"] = np.array([0.0, 0.0, 0.0])
        expect = "behind the camera"
    elif case == "outside_image":
        meta["handTrans"] = meta["handTrans"] + np.array([2.0, 0.0, 0.0])
        meta["objTrans"] = meta["objTrans"] + np.array([2.0, 0.0, 0.0])
        expect = "neither the hand nor the object"
    if case == "evil_pickle":
        ann.write_bytes(pickle.dumps({"x": _Evil()}))
        expect, err = "system", UnsafeFileError
    elif case == "object_npz":
        ann = tmp_path / "lab.npz"
        np.savez(ann, pose_m=np.array([{"a": 1}], dtype=object))
        expect = "pickled"
    elif case == "wrong_extension":
        ann = tmp_path / "meta.json"
        ann.write_text("{}")
        expect = "unknown annotation type"
    else:
        with open(ann, "wb") as f:
            pickle.dump(meta, f)
    studio = make_studio(num_samples=1)
    with pytest.raises(err, match=expect) as e:
        studio.add_upload(str(img), str(ann))
    assert "\n" not in str(e.value) and "Traceback" not in str(e.value)


# ----------------------------------------------------------------------------------------------
# recording and the command line

def test_record_writes_an_animated_gif(make_studio, tmp_path):
    from PIL import Image

    studio = make_studio(num_samples=2, out_dir=str(tmp_path))
    keys = [Controls(), Controls(curl=(0, 0.8, 0.8, 0.8, 0.8), orbit=(20, 0))]
    path = studio.record("synthetic:1", keys, steps=3, fps=5)
    with Image.open(path) as im:
        assert im.format == "GIF" and im.n_frames == 4
    with pytest.raises(ValueError, match="two keyframes"):
        studio.record("synthetic:1", keys[:1], steps=3, fps=5)
    with pytest.raises(ValueError, match="too many"):
        studio.record("synthetic:1", keys * 20, steps=30, fps=5)


@pytest.mark.parametrize("args,words", [(["--port", "70000"], "--port"), (["--checkpoint", "nope.pt"], "nope.pt"),
                                        (["--threads", "0"], "--threads")])
def test_cli_mistakes_are_one_line(args, words):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("HOGAN_DEBUG", None)
    res = subprocess.run([sys.executable, "-m", "hogan.apps.studio", *args], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=120)
    err = [line for line in res.stderr.splitlines() if line.strip()]
    assert res.returncode == 2 and len(err) == 1 and err[0].startswith("error: ") and words in err[0], res.stderr


# ----------------------------------------------------------------------------------------------
# the page in a real browser

def _browser_requirements():
    """Skip (saying what is missing) without gradio, playwright or Chromium."""
    pytest.importorskip("gradio", reason="gradio is not installed (pip install -e .[studio])")
    pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e .[studio])")
    if not os.path.isfile(CHROMIUM):
        pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium, or set HOGAN_CHROMIUM)")


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def served(model):
    """The studio served on a free local port in this process: ``(url, studio)``."""
    _browser_requirements()
    from hogan.apps.studio import Studio, build_app, launch

    studio = Studio(model, num_samples=2)
    app = build_app(studio)
    url = launch(app, port=_free_port(), block=False, quiet=True)
    assert url.startswith("http://127.0.0.1:")
    assert app.analytics_enabled is False and os.environ["GRADIO_ANALYTICS_ENABLED"] == "False" and not app.share
    yield url, studio
    app.close()
    studio.close()


@pytest.fixture()
def page(served):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True)
        pg = browser.new_page(viewport={"width": 1400, "height": 1000})
        outside = []

        def offline(route):  # the page must work with no network: anything not local is refused and noted
            outside.append(route.request.url)
            route.abort()

        pg.route(lambda u: not u.startswith(served[0].rstrip("/")) and not u.startswith(("data:", "blob:")), offline)
        pg.goto(served[0], wait_until="load")
        pg.wait_for_selector("#studio-output img", timeout=90_000)
        pg.outside_requests = outside
        yield pg
        browser.close()


def _output_pixels(pg):
    """The displayed strip as an array, fetched from the page's own image URL."""
    import io

    from PIL import Image

    src = pg.locator("#studio-output img").get_attribute("src")
    with urllib.request.urlopen(src, timeout=30) as r:
        return src, np.asarray(Image.open(io.BytesIO(r.read())).convert("RGB"))


def _page_has_no_error(pg):
    text = pg.locator("body").inner_text()
    assert "Traceback" not in text and 'File "' not in text
    assert pg.locator("#studio-messages textarea").input_value() == ""


def test_page_moving_a_slider_changes_the_generated_image(page):
    src0, before = _output_pixels(page)
    w = before.shape[1]
    slider = page.locator("#studio-curl-1 input[type=range]")
    box = slider.bounding_box()
    page.mouse.click(box["x"] + 0.9 * box["width"], box["y"] + box["height"] / 2)  # drag the index finger closed
    page.wait_for_function("s => document.querySelector('#studio-output img').src !== s", arg=src0, timeout=60_000)
    assert float(page.locator("#studio-curl-1 input[type=number]").input_value()) > 0.5
    _, after = _output_pixels(page)
    assert after.shape == before.shape
    third = slice(2 * w // 3, w)  # the generated panel (source | coarse | generated)
    assert np.abs(after[:, third].astype(int) - before[:, third].astype(int)).mean() > 0.5
    assert np.array_equal(after[:, : w // 3 - 2], before[:, : w // 3 - 2])  # the source panel stays
    assert "update" in page.locator("#studio-timing").inner_text()
    _page_has_no_error(page)
    assert page.outside_requests == []
    shot = os.environ.get("HOGAN_STUDIO_SCREENSHOT")
    if shot:
        page.screenshot(path=shot, full_page=True)


def test_page_shows_a_bad_upload_as_a_message(page, tmp_path, source):
    img = tmp_path / "img.png"
    _write_png(img, source["image"])
    ann = tmp_path / "meta.pkl"
    ann.write_bytes(pickle.dumps({"handPose": np.zeros(48)}))  # most keys missing
    page.get_by_text("Upload a source").click()  # open the accordion
    page.locator("#studio-upload-image input[type=file]").set_input_files(str(img))
    page.locator("#studio-upload-annotation input[type=file]").set_input_files(str(ann))
    page.wait_for_timeout(500)
    page.locator("#studio-use-upload").click()
    page.wait_for_function("() => document.querySelector('#studio-messages textarea').value.startsWith('error:')",
                           timeout=60_000)
    msg = page.locator("#studio-messages textarea").input_value()
    assert "missing keys" in msg and "Traceback" not in msg
    assert "Traceback" not in page.locator("body").inner_text()
    # The page keeps working on the previous source.
    src0, _ = _output_pixels(page)
    page.locator("#studio-orbit-0 input[type=range]").focus()
    for _ in range(5):
        page.keyboard.press("ArrowRight")
    page.wait_for_function("s => document.querySelector('#studio-output img').src !== s", arg=src0, timeout=60_000)


def test_page_uses_an_uploaded_source(page, tmp_path, model):
    from hogan.apps.studio_sources import synthetic_source

    other = synthetic_source(model, 5)  # not one of the page's two synthetic sources
    img = tmp_path / "up.png"
    _write_png(img, other["image"])
    ann = tmp_path / "up.pkl"
    with open(ann, "wb") as f:
        pickle.dump(_meta_of(other), f)
    src0, before = _output_pixels(page)
    page.get_by_text("Upload a source").click()
    page.locator("#studio-upload-image input[type=file]").set_input_files(str(img))
    page.locator("#studio-upload-annotation input[type=file]").set_input_files(str(ann))
    page.wait_for_timeout(500)
    page.locator("#studio-use-upload").click()
    page.wait_for_function("s => document.querySelector('#studio-output img').src !== s", arg=src0, timeout=60_000)
    _, after = _output_pixels(page)
    w = after.shape[1]
    shown = after[:, : w // 3 - 2]  # the source panel now shows the upload (upscaled, nearest)
    k = shown.shape[0] // 128
    want = ((other["image"].permute(1, 2, 0).numpy() + 1) * 127.5).round().astype(int)
    assert np.abs(shown[::k, ::k][:128, :128].astype(int) - want).max() <= 1
    _page_has_no_error(page)


def test_page_records_a_gif(page):
    import io

    from PIL import Image

    def set_number(elem, value):
        box = page.locator(f"#{elem} input[type=number]")
        box.fill(str(value))
        box.press("Enter")

    page.locator("#studio-add-keyframe").click()
    page.wait_for_function("() => document.querySelector('#studio-keyinfo textarea, #studio-keyinfo input').value"
                           " === '1 keyframes'", timeout=30_000)
    set_number("studio-orbit-0", 20)
    set_number("studio-curl-2", 0.7)
    page.locator("#studio-add-keyframe").click()
    page.wait_for_function("() => document.querySelector('#studio-keyinfo textarea, #studio-keyinfo input').value"
                           " === '2 keyframes'", timeout=30_000)
    set_number("studio-steps", 2)
    page.locator("#studio-record").click()
    page.wait_for_selector("#studio-recording img", timeout=120_000)
    src = page.locator("#studio-recording img").get_attribute("src")
    with urllib.request.urlopen(src, timeout=30) as r:
        with Image.open(io.BytesIO(r.read())) as im:
            assert im.format == "GIF" and im.n_frames == 3
    assert page.locator("#studio-messages textarea").input_value().startswith("recorded 3 frames")


def test_ho3d_upload_in_the_opengl_frame_is_converted(model, source, tmp_path):
    from hogan.apps.studio_sources import load_upload
    from hogan.data.ho3d import opengl_to_opencv_mano, rotvec_to_matrix as r2m, matrix_to_rotvec as m2r

    _write_png(tmp_path / "img.png", source["image"])
    meta = _meta_of(source)
    D = np.diag([1.0, -1.0, -1.0])
    j0 = np.zeros(3)  # the procedural hand's rest wrist is the origin for every shape
    meta["handPose"], meta["handTrans"] = opengl_to_opencv_mano(meta["handPose"], meta["handTrans"], j0)  # an involution
    meta["objRot"] = m2r(D @ r2m(meta["objRot"]))
    meta["objTrans"] = D @ meta["objTrans"]
    with open(tmp_path / "gl.pkl", "wb") as f:
        pickle.dump(meta, f)
    s, notes = load_upload(model, str(tmp_path / "img.png"), str(tmp_path / "gl.pkl"))
    assert any("OpenGL" in n for n in notes)
    for k in ("hand_pose", "hand_trans", "obj_rot", "obj_trans"):
        assert torch.allclose(s[k], source[k], atol=1e-5), k


@pytest.mark.parametrize("variant", ["union_pushpull_constant", "single_stream"])
def test_engine_equals_the_model_for_other_pipelines_and_generators(model, source, variant):
    """The branches the shipped model does not take: a known background that depends on the target
    (recomputed per update), push-pull holes, constant hand fill, a seam band, and a generator
    without the split (run whole on GeneratorInputs)."""
    import dataclasses

    from hogan.apps.studio_engine import StudioEngine
    from hogan.inference import HOGANInference
    from hogan.models.config import GeneratorConfig
    from hogan.models.generator import build_generator

    cfg = model.config
    if variant == "single_stream":
        torch.manual_seed(0)
        gen = build_generator(GeneratorConfig(base_channels=4, max_channels=8, n_down=2, split_and_combine=False,
                                              refine_coarse=True, paste_known=True)).eval()
    else:
        cfg = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, bg_known="union", hole_fill="push_pull",
                                                                hand_fill="constant", bg_dilate=5))
        gen = model.generator
    other = HOGANInference(cfg, generator=gen)
    e = StudioEngine(other)
    e.set_source(source)
    for c in (Controls(), Controls(curl=(0.2, 0.5, 0.5, 0.5, 0.5), orbit=(-20, 10))):
        res = e.update(c)
        assert torch.equal(res.image, _reference(other, source, res.target)["image"][0])


def test_studio_runs_every_torch_call_on_one_thread(make_studio, monkeypatch):
    """Loading, sources and updates all run on the compute thread, whoever calls (one OpenMP team)."""
    import threading

    import hogan.apps.studio_engine as SE
    from hogan.apps.common import load_inference

    seen = set()
    real = SE.StudioEngine.update

    def spy(self, *a, **k):
        seen.add(threading.current_thread().name)
        return real(self, *a, **k)

    monkeypatch.setattr(SE.StudioEngine, "update", spy)
    loaded_on = []

    def loader():
        loaded_on.append(threading.current_thread().name)
        return load_inference()

    studio = make_studio(num_samples=1)
    other = type(studio)(loader, num_samples=1)
    try:
        results = []
        workers = [threading.Thread(target=lambda: results.append(other.render("synthetic:0", Controls())))
                   for _ in range(3)]
        for w in workers:
            w.start()
        for w in workers:
            w.join()
        assert len(results) == 3 and all(torch.equal(r.image, results[0].image) for r in results)
        assert loaded_on[0].startswith("hogan-studio-compute")
        assert len(seen) == 1 and next(iter(seen)).startswith("hogan-studio-compute")
    finally:
        other.close()
