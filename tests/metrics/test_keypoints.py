"""hogan.metrics.keypoints: the tracking crop, the crop warp, the joint order, the bootstrap, the metric's
plumbing (with a stand-in landmarker) and the real MediaPipe landmark model on synthetic frames."""
import math
import os
import sys

import numpy as np
import pytest
import torch

from hogan.hand.joints import NATIVE21_NAMES, SNAP21_NAMES
from hogan.hand.output import HandOutput
from hogan.metrics import keypoints as kpm
from hogan.metrics.keypoints import (
    NO_THUMB_JOINTS,
    HandLandmarker,
    KeypointMetric,
    LandmarkOutput,
    TrackingCrop,
    bootstrap_ci,
    box_size,
    joints_to_keypoints_px,
    pose_keypoints_px,
    tracking_crop,
    warp_to_crop,
)

try:
    import ai_edge_litert.interpreter  # noqa: F401
    HAVE_LITERT = True
except ImportError:
    HAVE_LITERT = False
NO_LITERT = "ai-edge-litert is not installed (pip install ai-edge-litert)"
needs_litert = pytest.mark.skipif(not HAVE_LITERT, reason=NO_LITERT)


def vertical_hand(x=50.0, wrist_y=100.0, step=2.0):
    """(1, 21, 2): joint k at (x, wrist_y - step k): a hand on a vertical line, fingers up."""
    k = torch.arange(21, dtype=torch.float64)
    return torch.stack([torch.full_like(k, x), wrist_y - step * k], -1)[None]


def rotate(points, angle, about=(0.0, 0.0)):
    """Rotate (..., 2) image points by ``angle`` (radians, image axes: +pi/2 takes up (0, -1) to +x)."""
    c, s = math.cos(angle), math.sin(angle)
    r = points.new_tensor([[c, -s], [s, c]])
    o = points.new_tensor(about)
    return (points - o) @ r.T + o


# ----------------------------------------------------------------------------------------- crop rule
def test_crop_of_an_upright_hand_on_a_vertical_line_by_hand():
    kp = vertical_hand()
    crop = tracking_crop(kp)
    # ROI joints 0..18 span y in [100 - 2*18, 100] = [64, 100]: height 36, width 0; centre (50, 82),
    # shifted by -0.1 * 36 along the down axis (0, 1) -> (50, 78.4); side 2 * 36.
    assert crop.angle.item() == 0.0
    torch.testing.assert_close(crop.centre, torch.tensor([[50.0, 78.4]], dtype=torch.float64))
    torch.testing.assert_close(crop.side, torch.tensor([72.0], dtype=torch.float64))
    right, down = crop.axes()
    torch.testing.assert_close(right, torch.tensor([[1.0, 0.0]], dtype=torch.float64))
    torch.testing.assert_close(down, torch.tensor([[0.0, 1.0]], dtype=torch.float64))


def test_crop_ignores_fingertips_and_dips_and_uses_the_scale_and_shift():
    kp = vertical_hand()
    moved = kp.clone()
    moved[:, [4, 7, 8, 11, 12, 15, 16, 19, 20]] += torch.tensor([30.0, -40.0], dtype=torch.float64)
    a, b = tracking_crop(kp), tracking_crop(moved)
    torch.testing.assert_close(a.centre, b.centre)
    torch.testing.assert_close(a.side, b.side)
    c = tracking_crop(kp, scale=3.0, shift_y=0.0)
    torch.testing.assert_close(c.centre, torch.tensor([[50.0, 82.0]], dtype=torch.float64))
    torch.testing.assert_close(c.side, torch.tensor([108.0], dtype=torch.float64))
    # all 21 joints: y in [60, 100], height 40 -> centre 80 - 4, side 80
    d = tracking_crop(kp, roi_joints=None)
    torch.testing.assert_close(d.centre, torch.tensor([[50.0, 76.0]], dtype=torch.float64))
    torch.testing.assert_close(d.side, torch.tensor([80.0], dtype=torch.float64))


def test_crop_of_a_hand_turned_by_90_degrees():
    kp = rotate(vertical_hand(), math.pi / 2, about=(64.0, 64.0))  # fingers now point to +x
    crop = tracking_crop(kp)
    assert abs(crop.angle.item() - math.pi / 2) < 1e-12
    torch.testing.assert_close(crop.centre, rotate(torch.tensor([[50.0, 78.4]], dtype=torch.float64), math.pi / 2,
                                                   about=(64.0, 64.0)))
    torch.testing.assert_close(crop.side, torch.tensor([72.0], dtype=torch.float64))
    # in the crop, the fingers point up and the hand lies on the crop's vertical centre line
    q = crop.image_to_crop(kp)
    assert q[0, 20, 1] < q[0, 0, 1] - 50
    torch.testing.assert_close(q[0, :, 0], torch.full((21,), 112.0, dtype=torch.float64))


def test_crop_angle_follows_the_hand_in_every_direction_and_a_degenerate_pose_is_safe():
    for deg in (-135.0, -60.0, 30.0, 170.0):
        kp = rotate(vertical_hand(), math.radians(deg), about=(10.0, -5.0))
        assert abs(tracking_crop(kp).angle.item() - math.radians(deg)) < 1e-9
    flat = torch.full((1, 21, 2), 40.0)
    crop = tracking_crop(flat)
    assert crop.angle.item() == 0.0 and crop.side.item() == 8.0 and torch.isfinite(crop.centre).all()


def test_box_size_is_the_longer_side_of_the_keypoint_box():
    kp = torch.tensor([[[0.0, 0.0], [30.0, 10.0], [5.0, -20.0]]])
    assert box_size(kp).tolist() == [30.0]
    assert box_size(kp[..., [1, 0]]).tolist() == [30.0]


# ----------------------------------------------------------------------------------------- crop warp
def random_crops(n=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    return TrackingCrop(centre=40 + 40 * torch.rand(n, 2, generator=g, dtype=torch.float64),
                        angle=(torch.rand(n, generator=g, dtype=torch.float64) - 0.5) * 2 * math.pi,
                        side=20 + 30 * torch.rand(n, generator=g, dtype=torch.float64))


def test_crop_map_and_its_inverse_agree():
    crop = random_crops()
    g = torch.Generator().manual_seed(1)
    p = torch.rand(5, 21, 2, generator=g, dtype=torch.float64) * 128
    torch.testing.assert_close(crop.crop_to_image(crop.image_to_crop(p)), p, atol=1e-4, rtol=0)
    q = torch.rand(5, 21, 2, generator=g) * 224
    torch.testing.assert_close(crop.image_to_crop(crop.crop_to_image(q)), q, atol=1e-4, rtol=0)
    # the crop's corners and centre land where the definition says
    corners = torch.tensor([[[0.0, 0.0], [224.0, 224.0], [112.0, 112.0]]], dtype=torch.float64).expand(5, -1, -1)
    img = crop.crop_to_image(corners)
    right, down = crop.axes()
    half = (crop.side / 2)[:, None]
    torch.testing.assert_close(img[:, 2], crop.centre)
    torch.testing.assert_close(img[:, 0], crop.centre - half * (right + down))
    torch.testing.assert_close(img[:, 1], crop.centre + half * (right + down))


def test_warp_samples_the_image_at_the_mapped_pixel_centres():
    # ramp images: pixel (i, j) holds its centre's x = j + 0.5 (channel 0) and y = i + 0.5 (channel 1), so
    # bilinear sampling with align_corners=False returns the sampled position itself inside the image
    h = w = 128
    ys, xs = torch.meshgrid(torch.arange(h) + 0.5, torch.arange(w) + 0.5, indexing="ij")
    image = torch.stack([xs, ys, torch.zeros_like(xs)]).double()[None].expand(5, -1, -1, -1)
    crop = random_crops()
    out = warp_to_crop(image, crop)
    assert out.shape == (5, 3, 224, 224) and out.dtype == torch.float64
    t = torch.arange(224, dtype=torch.float64) + 0.5
    qy, qx = torch.meshgrid(t, t, indexing="ij")
    want = crop.crop_to_image(torch.stack([qx, qy], -1).reshape(1, -1, 2).expand(5, -1, -1)).reshape(5, 224, 224, 2)
    inside = ((want > 0.5) & (want < 127.5)).all(-1)
    assert inside.float().mean() > 0.9
    got = out[:, :2].permute(0, 2, 3, 1)
    torch.testing.assert_close(got[inside], want[inside], atol=1e-6, rtol=0)


# ------------------------------------------------------------------------------------------ joint order
class _PointHand(torch.nn.Module):
    """Stand-in hand model: native joint k sits at (k / 100, 0, 1) metres plus ``transl``."""

    def __init__(self):
        super().__init__()
        self.register_buffer("v_template", torch.zeros(5, 3))

    def forward(self, global_orient=None, hand_pose=None, betas=None, transl=None):
        n = transl.shape[0]
        joints = torch.zeros(n, 21, 3)
        joints[:, :, 0] = torch.arange(21) / 100.0
        joints[:, :, 2] = 1.0
        return HandOutput(vertices=torch.zeros(n, 5, 3), joints=joints + transl[:, None], full_pose=torch.zeros(n, 48))


def test_pose_keypoints_are_projected_with_the_half_pixel_and_in_snap_order():
    side = {"hand_pose": torch.zeros(2, 48), "hand_betas": torch.zeros(2, 10),
            "hand_trans": torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.1, 1.0]]),
            "K": torch.tensor([[100.0, 0.0, 10.0], [0.0, 100.0, 20.0], [0.0, 0.0, 1.0]]).expand(2, 3, 3)}
    kp = pose_keypoints_px(_PointHand(), side)
    assert kp.shape == (2, 21, 2) and kp.dtype == torch.float32
    # hand-made: which native joint (by name) each SNAP slot takes
    native_of = {"wrist": "wrist", "thumb_mcp": "thumb1", "thumb_pip": "thumb2", "thumb_dip": "thumb3",
                 "thumb_tip": "thumb_tip", "index_mcp": "index1", "index_pip": "index2", "index_dip": "index3",
                 "index_tip": "index_tip", "middle_mcp": "middle1", "middle_pip": "middle2", "middle_dip": "middle3",
                 "middle_tip": "middle_tip", "ring_mcp": "ring1", "ring_pip": "ring2", "ring_dip": "ring3",
                 "ring_tip": "ring_tip", "little_mcp": "pinky1", "little_pip": "pinky2", "little_dip": "pinky3",
                 "little_tip": "pinky_tip"}
    native_index = [NATIVE21_NAMES.index(native_of[name]) for name in SNAP21_NAMES]
    assert native_index[:5] == [0, 13, 14, 15, 16] and native_index[-1] == 20
    for s, n in enumerate(native_index):
        # pair 0: x = 100 * n / 100 + 10 + 0.5, y = 20.5; pair 1 at depth 2: x = 100 * (n / 100) / 2 + 10.5
        assert kp[0, s].tolist() == pytest.approx([n + 10.5, 20.5], abs=1e-4)
        assert kp[1, s].tolist() == pytest.approx([n / 2 + 10.5, 100 * 0.1 / 2 + 20.5], abs=1e-4)


# ------------------------------------------------------------------------------------------- bootstrap
def test_bootstrap_interval_holds_the_mean_is_deterministic_and_has_the_right_width():
    rng = np.random.default_rng(3)
    v = rng.normal(2.0, 1.0, size=400)
    a, b = bootstrap_ci(v, seed=7), bootstrap_ci(v, seed=7)
    assert a == b
    assert a["ci_low"] < a["mean"] < a["ci_high"]
    assert a["mean"] == pytest.approx(v.mean())
    half = (a["ci_high"] - a["ci_low"]) / 2
    assert half == pytest.approx(1.96 * v.std() / math.sqrt(v.size), rel=0.2)
    assert bootstrap_ci(v, seed=8) != a
    assert bootstrap_ci(np.full(10, 0.25)) == {"mean": 0.25, "ci_low": 0.25, "ci_high": 0.25}
    assert bootstrap_ci([]) == {"mean": None, "ci_low": None, "ci_high": None}
    with pytest.raises(ValueError):
        bootstrap_ci([1.0, float("nan")])


# ------------------------------------------------------------------------------- metric, stand-in model
class _FakeLandmarker:
    """Returns, for a crop of registered target keypoints, those keypoints plus ``offsets`` times the
    crop's image mean (so images of ones get the offsets and images of zeros are exact)."""

    model_path = "fake.tflite"

    def __init__(self, keypoints, offsets):
        self.keypoints = keypoints.double()
        self.centres = tracking_crop(self.keypoints).centre
        self.offsets = offsets.double()

    def detect(self, images, crop, padding_mode="border"):
        d = (crop.centre.double().cpu()[:, None] - self.centres[None]).norm(dim=-1)
        which = d.argmin(1)
        assert torch.all(d.min(1).values < 1e-4)
        level = images.double().mean((1, 2, 3)).cpu()[:, None, None]
        lm = self.keypoints[which] + level * self.offsets
        n = images.shape[0]
        return lm.float(), LandmarkOutput(landmarks=torch.zeros(n, 21, 3), presence=level.reshape(n).float(),
                                          handedness=torch.zeros(n), world=torch.zeros(n, 21, 3))


def _box100_keypoints(n):
    kp = vertical_hand(x=60.0, wrist_y=110.0, step=5.0).float().expand(n, -1, -1).clone()  # box size 100
    kp += torch.arange(n, dtype=torch.float32)[:, None, None] * 3  # distinct crops per pair
    return kp


def test_pck_error_and_presence_against_hand_computed_values():
    n = 4
    kp = _box100_keypoints(n)
    assert box_size(kp).tolist() == [100.0] * n
    offsets = torch.zeros(21, 2)
    offsets[:10, 0] = 5.0  # within 0.1 * 100 px
    offsets[10:, 1] = -15.0  # outside
    metric = KeypointMetric(_FakeLandmarker(kp, offsets))
    ones, zeros = torch.ones(n, 3, 8, 8), torch.zeros(n, 3, 8, 8)
    metric.update(ones[:3], zeros[:3], kp[:3])
    metric.update(ones[3:], zeros[3:], kp[3:])
    r = metric.compute()
    assert r["num_pairs"] == n and r["num_skipped"] == 0
    a, nt = r["all"], r["no_thumb"]
    assert a["generated"]["pck"]["mean"] == pytest.approx(10 / 21)
    assert a["generated"]["mean_error_px"]["mean"] == pytest.approx((10 * 5 + 11 * 15) / 21)
    assert a["ground_truth"]["pck"]["mean"] == 1.0 and a["ground_truth"]["mean_error_px"]["mean"] == 0.0
    assert a["difference"]["pck"] == {"mean": pytest.approx(10 / 21 - 1), "ci_low": pytest.approx(10 / 21 - 1),
                                      "ci_high": pytest.approx(10 / 21 - 1)}
    assert a["generated"]["presence"]["mean"] == 1.0 and a["ground_truth"]["presence"]["mean"] == 0.0
    assert a["generated"]["presence_score"]["mean"] == 1.0
    # no thumb: joints 0 and 5..9 within (6 of 17), 11 outside
    assert NO_THUMB_JOINTS == (0,) + tuple(range(5, 21))
    assert nt["generated"]["pck"]["mean"] == pytest.approx(6 / 17)
    assert nt["generated"]["mean_error_px"]["mean"] == pytest.approx((6 * 5 + 11 * 15) / 17)
    lines = kpm.summary_lines(r)
    assert len(lines) == 6 and "4 pairs scored" in lines[0]


def test_invalid_pairs_are_counted_and_skipped():
    n = 5
    kp = _box100_keypoints(n)
    offsets = torch.full((21, 2), 2.0)
    fake = _FakeLandmarker(kp, offsets)
    bad = kp.clone()
    bad[1, 3, 0] = float("nan")
    bad[4] = 20.0  # a zero-size keypoint box
    metric = KeypointMetric(fake)
    gen = torch.rand(n, 3, 8, 8, generator=torch.Generator().manual_seed(0))
    tgt = torch.zeros(n, 3, 8, 8)
    metric.update(gen, tgt, bad, valid=torch.tensor([True, True, False, True, True]))
    assert metric.num_pairs == 2 and metric.num_skipped == 3
    ref = KeypointMetric(fake)
    ref.update(gen[[0, 3]], tgt[[0, 3]], kp[[0, 3]])
    assert metric.compute()["all"] == ref.compute()["all"]
    metric.update(gen[:2], tgt[:2], kp[:2], valid=torch.tensor([False, False]))
    assert metric.num_pairs == 2 and metric.num_skipped == 5
    empty = KeypointMetric(fake)
    empty.update(gen[:2], tgt[:2], kp[:2], valid=torch.zeros(2, dtype=torch.bool))
    r = empty.compute()
    assert r["num_pairs"] == 0 and r["num_skipped"] == 2
    assert r["all"]["difference"]["pck"] == {"mean": None, "ci_low": None, "ci_high": None}
    metric.reset()
    assert metric.num_pairs == 0 and metric.num_skipped == 0


def test_update_rejects_images_outside_0_1():
    kp = _box100_keypoints(1)
    metric = KeypointMetric(_FakeLandmarker(kp, torch.zeros(21, 2)))
    with pytest.raises(ValueError, match=r"\(x \+ 1\) / 2"):
        metric.update(torch.full((1, 3, 8, 8), -0.5), torch.zeros(1, 3, 8, 8), kp)
    with pytest.raises(ValueError):
        metric.update(torch.zeros(1, 3, 8, 8), torch.zeros(1, 3, 8, 8), kp[:, :20])


class _EchoLandmarker(HandLandmarker):
    """HandLandmarker whose network "detects" known image points: returns them in crop coordinates."""

    def __init__(self, points_px, crop):
        self.model_path = "echo.tflite"
        self.landmarks = torch.cat([crop.image_to_crop(points_px.double()), torch.zeros(points_px.shape[0], 21, 1,
                                                                                        dtype=torch.float64)], -1)

    def __call__(self, crops):
        n = crops.shape[0]
        assert crops.shape[1:] == (3, 224, 224)
        return LandmarkOutput(landmarks=self.landmarks.float(), presence=torch.ones(n), handedness=torch.zeros(n),
                              world=torch.zeros(n, 21, 3))


def test_detect_maps_the_crop_landmarks_back_to_image_pixels():
    kp = _box100_keypoints(2).double()
    crop = tracking_crop(rotate(kp, 0.7, about=(64.0, 64.0)))
    g = torch.Generator().manual_seed(4)
    points = (torch.rand(2, 21, 2, generator=g, dtype=torch.float64) * 128)
    lm, out = _EchoLandmarker(points, crop).detect(torch.zeros(2, 3, 128, 128), crop)
    torch.testing.assert_close(lm.double(), points, atol=2e-4, rtol=0)
    assert out.presence.tolist() == [1.0, 1.0]


# ------------------------------------------------------------------------------------ loading errors
def test_missing_model_file_names_the_file_and_the_fix(tmp_path):
    path = str(tmp_path / "nope.tflite")
    with pytest.raises(FileNotFoundError, match="nope.tflite") as info:
        HandLandmarker(path)
    assert "assets/hand_landmark" in str(info.value) and "mediapipe==0.10.21" in str(info.value)


def test_a_different_model_file_is_refused(tmp_path):
    path = tmp_path / "other.tflite"
    path.write_bytes(b"not the model")
    with pytest.raises(ValueError, match="sha256"):
        HandLandmarker(str(path))


def test_missing_runtime_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "ai_edge_litert", None)
    monkeypatch.setitem(sys.modules, "ai_edge_litert.interpreter", None)
    with pytest.raises(ImportError, match="pip install ai-edge-litert"):
        HandLandmarker()


def test_the_shipped_model_file_is_the_mediapipe_one():
    assert os.path.getsize(kpm.DEFAULT_MODEL_PATH) == 5478917
    assert kpm._sha256(kpm.DEFAULT_MODEL_PATH) == kpm.MODEL_SHA256


# ------------------------------------------------------------------------------- the real model
@pytest.fixture(scope="module")
def frames():
    """Three rendered synthetic frames (128 px; a trajectory whose hands the model finds): images in
    [0, 1], target keypoints, and the collated samples."""
    from hogan.data.sample import collate_samples
    from hogan.data.synthetic import SyntheticConfig, make_trajectory

    cfg = SyntheticConfig(image_size=128, texture_size=128, obj_max_faces=600)
    src, tgt = make_trajectory(cfg, seed=2, num_frames=2, keyframes=2)
    batch = collate_samples([src] + tgt)
    images = (batch["image"] + 1) / 2
    return images, joints_to_keypoints_px(batch["hand_joints"], batch["K"]), batch


@pytest.fixture(scope="module")
def landmarker():
    if not HAVE_LITERT:
        pytest.skip(NO_LITERT)
    return HandLandmarker(num_threads=1)


def test_pose_keypoints_of_the_procedural_hand_match_the_annotated_joints(frames):
    from hogan.hand import load_hand_model

    _, kp, batch = frames
    got = pose_keypoints_px(load_hand_model("procedural"), batch)
    torch.testing.assert_close(got, kp, atol=1e-3, rtol=0)
    assert (kp > 0).all() and (kp < 128).all()


@needs_litert
def test_the_model_finds_the_synthetic_hands_and_their_joints(frames, landmarker):
    images, kp, _ = frames
    crop = tracking_crop(kp)
    lm, out = landmarker.detect(images, crop)
    assert lm.shape == (3, 21, 2) and out.landmarks.shape == (3, 21, 3) and out.world.shape == (3, 21, 3)
    err = (lm - kp).norm(dim=-1)
    assert (out.presence > 0.5).all(), out.presence
    assert (err.mean(1) < 8.0).all(), err.mean(1)
    assert ((err <= 0.1 * box_size(kp)[:, None]).float().mean(1) >= 0.6).all()
    grey = landmarker(torch.full((2, 3, 224, 224), 0.5))
    assert (grey.presence < 0.1).all()


@needs_litert
def test_batched_and_single_runs_agree(frames, landmarker):
    images, kp, _ = frames
    crops = warp_to_crop(images, tracking_crop(kp))
    together = landmarker(crops)
    for b in range(3):
        one = landmarker(crops[b:b + 1])
        torch.testing.assert_close(one.landmarks, together.landmarks[b:b + 1], atol=1e-3, rtol=1e-4)
        torch.testing.assert_close(one.presence, together.presence[b:b + 1], atol=1e-4, rtol=0)


@needs_litert
def test_ground_truth_against_itself_gives_zero_difference(frames, landmarker):
    images, kp, _ = frames
    metric = KeypointMetric(landmarker)
    metric.update(images, images, kp)
    r = metric.compute()
    assert r["num_pairs"] == 3
    for block in ("all", "no_thumb"):
        assert r[block]["generated"] == r[block]["ground_truth"]
        for stat in r[block]["difference"].values():
            assert stat == {"mean": 0.0, "ci_low": 0.0, "ci_high": 0.0}
    assert r["all"]["ground_truth"]["pck"]["mean"] >= 0.6


@needs_litert
def test_a_shifted_generated_hand_scores_worse(frames, landmarker):
    images, kp, _ = frames
    metric = KeypointMetric(landmarker)
    metric.update(torch.roll(images, shifts=16, dims=3), images, kp)
    r = metric.compute()["all"]
    assert r["difference"]["mean_error_px"]["mean"] > 8.0
    assert r["difference"]["pck"]["ci_high"] < 0
