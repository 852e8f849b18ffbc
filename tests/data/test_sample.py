"""The sample contract, collation, crops, root resolution and the dataset registry."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from hogan.data import DATASETS, build_dataset, collate_samples, register_dataset, validate_sample
from hogan.data.paths import DataPathError, mano_model_path, require_path, resolve_root
from hogan.data.sample import crop_and_resize, image_to_tensor, mask_to_tensor, to_float32
from hogan.render.camera import crop_intrinsics, square_box


def make_sample(h=16, w=16, **over):
    s = {
        "image": torch.zeros(3, h, w), "K": torch.tensor([[100.0, 0, 8], [0, 100.0, 8], [0, 0, 1]]),
        "hand_pose": torch.zeros(48), "hand_betas": torch.zeros(10), "hand_trans": torch.zeros(3),
        "obj_rot": torch.eye(3), "obj_trans": torch.tensor([0.0, 0.0, 0.5]), "obj_name": "003_cracker_box",
        "seq": "ABF10", "frame": "0000", "hand_side": "right",
        "mask_hand": torch.zeros(1, h, w), "crop_box": torch.tensor([0.0, 0.0, 100.0, 100.0]),
        "has_hand_pose": True, "source": "test",
    }
    s.update(over)
    return s


def test_valid_sample_passes():
    validate_sample(make_sample())
    validate_sample(make_sample(h=8, w=12, mask_hand=torch.ones(1, 8, 12)))


@pytest.mark.parametrize("over, match", [
    ({"hand_pose": torch.zeros(45)}, r"'hand_pose' must have shape \(48\)"),
    ({"hand_betas": torch.zeros(10, dtype=torch.float64)}, "'hand_betas' must be float32"),
    ({"image": np.zeros((3, 16, 16), np.float32)}, "'image' must be a torch.Tensor"),
    ({"image": torch.full((3, 16, 16), 1.5)}, r"'image' values must be in \[-1, 1\]"),
    ({"mask_hand": torch.zeros(1, 8, 8)}, "'mask_hand' has shape"),
    ({"mask_hand": torch.full((1, 16, 16), 2.0)}, r"'mask_hand' values must be in \[0, 1\]"),
    ({"obj_rot": torch.diag(torch.tensor([1.0, 1.0, -1.0]))}, "'obj_rot' must be a rotation"),
    ({"obj_rot": 2 * torch.eye(3)}, "'obj_rot' must be a rotation"),
    ({"obj_trans": torch.tensor([0.0, 0.0, -0.5])}, "in front of the camera"),
    ({"K": torch.tensor([[100.0, 0, 8], [0, 100.0, 8], [0, 1.0, 1]])}, "last row"),
    ({"K": torch.tensor([[-100.0, 0, 8], [0, 100.0, 8], [0, 0, 1]])}, "positive fx"),
    ({"hand_trans": torch.tensor([0.0, float("nan"), 0.0])}, "non-finite"),
    ({"hand_side": "both"}, "'hand_side' must be one of"),
    ({"frame": 3}, "'frame' must be a non-empty str"),
    ({"crop_box": torch.tensor([0.0, 0.0, 0.0, 10.0])}, "positive width"),
    ({"has_hand_pose": 1}, "'has_hand_pose' must be bool"),
])
def test_invalid_samples_are_named(over, match):
    with pytest.raises((TypeError, ValueError), match=match):
        validate_sample(make_sample(**over), name="s[3]")


def test_missing_key_is_named():
    s = make_sample()
    del s["obj_trans"]
    with pytest.raises(ValueError, match=r"s\[0\]: missing required keys \['obj_trans'\]"):
        validate_sample(s, name="s[0]")


def test_collate_samples():
    b = collate_samples([make_sample(frame="0000"), make_sample(frame="0001", has_hand_pose=False)])
    assert b["image"].shape == (2, 3, 16, 16) and b["K"].shape == (2, 3, 3)
    assert b["frame"] == ["0000", "0001"] and b["obj_name"] == ["003_cracker_box"] * 2
    assert b["has_hand_pose"].dtype == torch.bool and b["has_hand_pose"].tolist() == [True, False]
    other = make_sample()
    del other["mask_hand"]
    with pytest.raises(ValueError, match=r"only in sample 0: \['mask_hand'\]"):
        collate_samples([make_sample(), other])
    with pytest.raises(ValueError, match="shapes differ"):
        collate_samples([make_sample(), make_sample(h=8, w=8, mask_hand=torch.zeros(1, 8, 8))])
    with pytest.raises(ValueError, match="at least one"):
        collate_samples([])
    with pytest.raises(TypeError, match="cannot collate 'extra'"):
        collate_samples([make_sample(extra=1.0)])


def test_image_and_mask_conversion():
    bgr = np.zeros((2, 3, 3), np.uint8)
    bgr[0, 0] = (0, 0, 255)
    t = image_to_tensor(bgr)
    assert t.dtype == torch.float32 and t.shape == (3, 2, 3)
    assert t[:, 0, 0].tolist() == [1.0, -1.0, -1.0] and t[:, 1, 1].tolist() == [-1.0, -1.0, -1.0]
    with pytest.raises(ValueError, match="uint8"):
        image_to_tensor(bgr.astype(np.float32))
    m = mask_to_tensor(np.array([[0, 255], [255, 0]], np.uint8))
    assert m.shape == (1, 2, 2) and m.tolist() == [[[0.0, 1.0], [1.0, 0.0]]]
    with pytest.raises(ValueError, match="9 values"):
        to_float32(np.zeros(8), (3, 3), "K")


def test_crop_image_and_intrinsics_agree():
    """Cropping pixels (crop_and_resize) and cropping K (crop_intrinsics) agree.

    The images are the source pixel coordinates themselves (x and y ramps, which bilinear
    interpolation reproduces exactly), so the crop's value at the point where the crop K projects
    a 3D point must be the pixel where the full K projects it. A half-pixel convention error would
    be off by about 1.3 source pixels here.
    """
    K = np.array([[500.0, 0, 320.0], [0, 480.0, 240.0], [0, 0, 1]])
    ys, xs = np.mgrid[0:480, 0:640].astype(np.float32)
    rng = np.random.default_rng(0)
    for _ in range(5):
        p = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.4, 0.8)])
        u, v = (K @ p)[:2] / p[2]
        box = square_box(np.array([[u - 60.0, v - 40.0], [u + 50.0, v + 70.0]]) + 0.5, scale=1.2)
        cx_img, cy_img = crop_and_resize(xs, box, 64), crop_and_resize(ys, box, 64)
        q = crop_intrinsics(K, box, 64) @ p
        cu, cv = q[:2] / q[2]
        j0, i0 = int(np.floor(cu)), int(np.floor(cv))
        fu, fv = cu - j0, cv - i0

        def interp(img):
            top = img[i0, j0] * (1 - fu) + img[i0, j0 + 1] * fu
            bot = img[i0 + 1, j0] * (1 - fu) + img[i0 + 1, j0 + 1] * fu
            return top * (1 - fv) + bot * fv

        np.testing.assert_allclose([interp(cx_img), interp(cy_img)], [u, v], atol=0.15)
    out = crop_and_resize(np.zeros((4, 4, 3), np.uint8), (-10.0, -10.0, 30.0, 30.0), 16, nearest=True)
    assert out.shape == (16, 16, 3) and out.dtype == np.uint8


def test_resolve_root(tmp_path, monkeypatch):
    monkeypatch.delenv("HOGAN_HO3D_DIR", raising=False)
    with pytest.raises(DataPathError, match="HOGAN_HO3D_DIR") as e:
        resolve_root("ho3d")
    assert "train.txt" in str(e.value)  # the expected layout is in the message
    monkeypatch.setenv("HOGAN_HO3D_DIR", str(tmp_path))
    assert resolve_root("ho3d") == tmp_path.absolute()
    assert resolve_root("ho3d", tmp_path / ".") == (tmp_path / ".").absolute()
    monkeypatch.setenv("HOGAN_HO3D_DIR", str(tmp_path / "nope"))
    with pytest.raises(DataPathError, match=r"nope.*environment variable HOGAN_HO3D_DIR"):
        resolve_root("ho3d")
    with pytest.raises(KeyError, match="valid kinds"):
        resolve_root("coco")
    with pytest.raises(DataPathError, match=r"missing DexYCB labels file: .*labels_000000\.npz"):
        require_path(tmp_path / "labels_000000.npz", "dexycb", "DexYCB labels")


def test_mano_model_path(tmp_path, monkeypatch):
    monkeypatch.delenv("HOGAN_MANO_DIR", raising=False)
    with pytest.raises(DataPathError, match="HOGAN_MANO_DIR"):
        mano_model_path("right")
    with pytest.raises(DataPathError, match=r"(?s)MANO_LEFT\.pkl.*models/MANO_LEFT\.pkl.*mano/MANO_LEFT\.pkl.*mano/models/MANO_LEFT\.pkl"):
        mano_model_path("left", tmp_path)
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "MANO_RIGHT.pkl").write_bytes(b"x")
    monkeypatch.setenv("HOGAN_MANO_DIR", str(tmp_path))
    assert mano_model_path("right") == tmp_path.absolute() / "models" / "MANO_RIGHT.pkl"
    with pytest.raises(ValueError, match="side"):
        mano_model_path("both", tmp_path)


def test_registry():
    assert {"ho3d", "dexycb"} <= set(DATASETS)
    with pytest.raises(KeyError, match=r"unknown dataset 'coco'; registered datasets: \[.*'dexycb'.*'ho3d'"):
        build_dataset("coco")
    with pytest.raises(TypeError, match=r"unknown config keys \['imgsize'\]; valid keys: \['root', 'split'"):
        build_dataset("ho3d", imgsize=64)

    @register_dataset("_test_tiny")
    class Tiny:
        def __init__(self, n=2):
            self.n = n

    try:
        assert build_dataset("_test_tiny", n=3).n == 3
        assert register_dataset("_test_tiny")(Tiny) is Tiny  # re-registering the same class is fine
        with pytest.raises(ValueError, match="already registered"):
            register_dataset("_test_tiny")(type("Other", (), {}))
    finally:
        DATASETS.pop("_test_tiny")
    with pytest.raises(ValueError, match="non-empty"):
        register_dataset("")
