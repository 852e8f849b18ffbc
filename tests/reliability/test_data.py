"""Dataset files are untrusted: truncated images, broken labels, degenerate frames, MANO / YCB paths
and unknown object names each give one clear error naming the file (or the known names), and valid
data gives exactly the samples it gave before.

Every broken file here is real: a valid image written with cv2 / PIL and then cut, a label archive
rewritten with a NaN or without a key, a fixture tree in the exact DexYCB layout
(``tests/data/fixtures.py``).
"""
import re
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[2]
for _p in (ROOT / "tests" / "data", ROOT / "tests" / "hand"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from fixtures import DEX_SERIALS, make_dexycb_fixture, make_mano_dir, make_ycb_fixture  # noqa: E402
from hogan.data.dexycb import DexYCBDataset  # noqa: E402
from hogan.data.paths import DataPathError, mano_model_path  # noqa: E402
from hogan.data.sample import read_image_file, read_mask_file  # noqa: E402
from hogan.utils.errors import DataError, MissingFileError  # noqa: E402

S01 = "20200709-subject-01"


def _image(h=48, w=64, seed=0):
    """A smooth BGR test image (compresses like a photo, not like noise)."""
    rng = np.random.default_rng(seed)
    img = rng.uniform(0, 255, (h // 4, w // 4, 3)).astype(np.uint8)
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_CUBIC)


def _cut(path, keep):
    data = Path(path).read_bytes()
    Path(path).write_bytes(data[:keep] if keep >= 0 else data[:len(data) + keep])


# ---------------------------------------------------------------------------------------------
# read_image_file / read_mask_file


@pytest.mark.parametrize("ext", [".jpg", ".png"])
def test_valid_image_reads_like_cv2_imread(tmp_path, ext):
    bgr = _image()
    path = tmp_path / f"ok{ext}"
    assert cv2.imwrite(str(path), bgr)
    rgb = read_image_file(path)
    want = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert rgb.dtype == np.uint8 and rgb.shape == (48, 64, 3) and rgb.flags["C_CONTIGUOUS"]
    assert np.array_equal(rgb, want[:, :, ::-1])  # exactly cv2's pixels, in RGB order
    assert np.array_equal(read_mask_file(path), cv2.imread(str(path), cv2.IMREAD_GRAYSCALE))


def test_grey_rgba_and_progressive_images_read_like_cv2(tmp_path):
    from PIL import Image

    bgr = _image()
    grey, rgba, prog = tmp_path / "grey.png", tmp_path / "rgba.png", tmp_path / "prog.jpg"
    cv2.imwrite(str(grey), bgr[:, :, 0])
    cv2.imwrite(str(rgba), np.dstack([bgr, np.full(bgr.shape[:2], 128, np.uint8)]))
    Image.fromarray(bgr[:, :, ::-1]).save(prog, "JPEG", progressive=True)
    for p in (grey, rgba, prog):
        assert np.array_equal(read_image_file(p), cv2.imread(str(p), cv2.IMREAD_COLOR)[:, :, ::-1]), p
    assert np.array_equal(read_mask_file(grey), bgr[:, :, 0])


@pytest.mark.parametrize("ext,kind", [(".jpg", "JPEG"), (".png", "PNG")])
@pytest.mark.parametrize("keep", [0.5, 0.9, -1, -2, 40])
def test_truncated_image_is_a_data_error_naming_the_file(tmp_path, ext, kind, keep):
    path = tmp_path / f"frame_0001{ext}"
    assert cv2.imwrite(str(path), _image())
    size = path.stat().st_size
    _cut(path, int(size * keep) if isinstance(keep, float) else keep)
    with pytest.raises(DataError, match=re.escape(str(path)) + f".*not a complete {kind} image.*truncated") as e:
        read_image_file(path)
    assert isinstance(e.value, ValueError)
    with pytest.raises(DataError, match=re.escape(str(path))):
        read_mask_file(path)


def test_truncation_is_caught_whatever_pil_is_told(tmp_path, monkeypatch):
    """The process-wide PIL switch that makes PIL accept truncated files changes nothing here."""
    from PIL import Image, ImageFile

    path = tmp_path / "cut.jpg"
    Image.fromarray(_image()[:, :, ::-1]).save(path, "JPEG", quality=95)
    _cut(path, -300)
    monkeypatch.setattr(ImageFile, "LOAD_TRUNCATED_IMAGES", True)
    with pytest.raises(DataError, match="cut.jpg"):
        read_image_file(path)
    assert ImageFile.LOAD_TRUNCATED_IMAGES is True  # and it is left as it was


def test_missing_empty_and_garbage_image_files(tmp_path):
    with pytest.raises(MissingFileError, match="missing image file .*nope.png"):
        read_image_file(tmp_path / "nope.png")
    (tmp_path / "empty.jpg").write_bytes(b"")
    with pytest.raises(DataError, match="empty.jpg.*is empty"):
        read_image_file(tmp_path / "empty.jpg")
    (tmp_path / "text.png").write_bytes(b"this is not an image at all")
    with pytest.raises(DataError, match="text.png.*cannot be decoded"):
        read_image_file(tmp_path / "text.png")
    with pytest.raises(DataError, match="is not a file"):
        read_image_file(tmp_path)
    # A JPEG followed by a camera trailer is complete and reads as before.
    ok = tmp_path / "trailer.jpg"
    cv2.imwrite(str(ok), _image())
    ok.write_bytes(ok.read_bytes() + b"TRAILER\x00\xff\x00")
    assert np.array_equal(read_image_file(ok), cv2.imread(str(ok))[:, :, ::-1])


# ---------------------------------------------------------------------------------------------
# DexYCB: truncated images, broken labels, degenerate frames


@pytest.fixture(scope="module")
def dex(tmp_path_factory):
    base = tmp_path_factory.mktemp("dex_reliability")
    truth = make_dexycb_fixture(base / "dex_ycb", with_models=False)
    make_mano_dir(base / "mano", sides=("right", "left"))
    clean = DexYCBDataset(base / "dex_ycb", mano_dir=base / "mano", serials=DEX_SERIALS)
    samples = {fid: clean[i] for i, fid in enumerate(clean.frame_ids())}
    return {"base": base, "root": base / "dex_ycb", "mano": base / "mano", "truth": truth, "clean": clean,
            "samples": samples}


def _copy(dex, tmp_path):
    root = tmp_path / "dex_ycb"
    shutil.copytree(dex["root"], root)
    return root


def _frame_dir(dex, root, i=0, serial=DEX_SERIALS[0]):
    return root / S01 / dex["truth"]["sequences"][(S01, i)] / serial


def _same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], torch.Tensor):
            assert torch.equal(a[k], b[k]), k
        else:
            assert a[k] == b[k], k


def _assert_other_frames_unchanged(dex, ds, bad_id):
    for i, fid in enumerate(ds.frame_ids()):
        if fid != bad_id:
            _same(ds[i], dex["samples"][fid])


def test_truncated_dexycb_image_is_named_or_skipped(dex, tmp_path, caplog):
    root = _copy(dex, tmp_path)
    img = _frame_dir(dex, root) / "color_000000.jpg"
    _cut(img, img.stat().st_size // 2)
    seq = f"{S01}/{dex['truth']['sequences'][(S01, 0)]}/{DEX_SERIALS[0]}"
    bad_id = (seq, "000000")

    ds = DexYCBDataset(root, mano_dir=dex["mano"], serials=DEX_SERIALS)
    assert ds.frame_ids() == dex["clean"].frame_ids()  # construction reads no image
    with pytest.raises(DataError, match=re.escape(str(img)) + r".*not a complete JPEG.*skip_bad_frames=True"):
        ds[ds.index_of(*bad_id)]
    _assert_other_frames_unchanged(dex, ds, bad_id)

    caplog.set_level("WARNING", logger="hogan.data")
    skip = DexYCBDataset(root, mano_dir=dex["mano"], serials=DEX_SERIALS, skip_bad_frames=True)
    assert bad_id not in skip.frame_ids() and len(skip) == len(dex["clean"]) - 1
    assert skip.skipped["bad colour image"] == 1
    assert len(skip.bad_frames) == 1 and "color_000000.jpg" in skip.bad_frames[0]
    assert "bad colour image: 1" in caplog.text
    _assert_other_frames_unchanged(dex, skip, bad_id)
    # The other skip counts are those of the clean set.
    assert {k: v for k, v in skip.skipped.items() if k != "bad colour image"} == dex["clean"].skipped


def test_missing_dexycb_image_keeps_its_file_not_found_type(dex, tmp_path):
    root = _copy(dex, tmp_path)
    img = _frame_dir(dex, root) / "color_000000.jpg"
    img.unlink()
    ds = DexYCBDataset(root, mano_dir=dex["mano"], serials=DEX_SERIALS)
    with pytest.raises(DataPathError, match=re.escape(str(img))):
        ds[0]
    assert isinstance(DataPathError("x"), MissingFileError) and isinstance(DataPathError("x"), FileNotFoundError)
    skip = DexYCBDataset(root, mano_dir=dex["mano"], serials=DEX_SERIALS, skip_bad_frames=True)
    assert skip.skipped["bad colour image"] == 1


def _rewrite_labels(path, **change):
    with np.load(path) as lab:
        arrays = {k: lab[k] for k in lab.files}
    for k, v in change.items():
        if v is None:
            arrays.pop(k)
        else:
            arrays[k] = v(arrays[k].copy())
    np.savez_compressed(path, **arrays)


def _nan_at(index):
    def f(a):
        a = a.astype(np.float32)
        a[index] = np.nan
        return a
    return f


def _behind_camera(grasp):
    def f(a):
        a[grasp, 2, 3] = -abs(a[grasp, 2, 3])
        return a
    return f


def _far_right(grasp):
    def f(a):
        a[grasp, 0, 3] = 15.0 * a[grasp, 2, 3]  # projects some 9000 pixels right of the image
        return a
    return f


# (label change, raised at construction, message pattern, skip category)
LABEL_CASES = {
    "nan joint_2d": (dict(joint_2d=_nan_at((0, 3, 1))), False, r"key 'joint_2d' has 1 non-finite", "bad label file"),
    "nan joint_3d": (dict(joint_3d=_nan_at((0, 0, 0))), False, r"key 'joint_3d' has 1 non-finite", "bad label file"),
    "nan pose_m": (dict(pose_m=_nan_at((0, 7))), True, r"key 'pose_m' has 1 non-finite", "bad label file"),
    "nan grasped pose_y": (dict(pose_y=_nan_at((1, 0, 3))), True, r"key 'pose_y' \(grasped object, block 1\) has 1",
                           "bad label file"),
    "no joint_3d": (dict(joint_3d=None), False, r"lacks the key 'joint_3d'; present keys", "bad label file"),
    "no seg": (dict(seg=None), False, r"lacks the key 'seg'", "bad label file"),
    "no pose_y": (dict(pose_y=None), True, r"lacks the key 'pose_y'", "bad label file"),
    "short joint_3d": (dict(joint_3d=lambda a: a[:, :20]), False, r"key 'joint_3d' must be 63 values.*\(1, 20, 3\)",
                       "bad label file"),
    "float seg": (dict(seg=lambda a: a.astype(np.float32)), False, r"key 'seg' must be a 2-D integer", "bad label file"),
    "small seg": (dict(seg=lambda a: a[:240]), False, r"key 'seg' has shape \(240, 640\)", "bad label file"),
    "object behind camera": (dict(pose_y=_behind_camera(1)), False, r"degenerate frame.*z = -", "degenerate frame"),
    "no finite keypoint": (dict(joint_2d=lambda a: np.full_like(a, np.inf)), False,
                           r"key 'joint_2d' has 42 non-finite", "bad label file"),
    "crop off the image": (dict(joint_2d=lambda a: a + 9000.0, pose_y=_far_right(1)), False,
                           r"degenerate frame: the crop box .* does not overlap the 640x480 image", "degenerate frame"),
}


@pytest.mark.parametrize("case", sorted(LABEL_CASES))
def test_bad_dexycb_label_is_named_or_skipped(dex, tmp_path, case):
    change, at_construction, pattern, reason = LABEL_CASES[case]
    root = _copy(dex, tmp_path)
    lab = _frame_dir(dex, root) / "labels_000000.npz"
    _rewrite_labels(lab, **change)
    seq = f"{S01}/{dex['truth']['sequences'][(S01, 0)]}/{DEX_SERIALS[0]}"
    bad_id = (seq, "000000")
    message = re.escape(str(lab)) + ".*" + pattern
    if at_construction:
        with pytest.raises(DataError, match=message):
            DexYCBDataset(root, mano_dir=dex["mano"], serials=DEX_SERIALS)
    else:
        ds = DexYCBDataset(root, mano_dir=dex["mano"], serials=DEX_SERIALS)
        with pytest.raises(DataError, match=message):
            ds[ds.index_of(*bad_id)]
    skip = DexYCBDataset(root, mano_dir=dex["mano"], serials=DEX_SERIALS, skip_bad_frames=True)
    assert bad_id not in skip.frame_ids() and len(skip) == len(dex["clean"]) - 1
    assert skip.skipped[reason] == 1, skip.skipped
    assert re.search(message, skip.bad_frames[0]), skip.bad_frames
    _assert_other_frames_unchanged(dex, skip, bad_id)


def test_unreadable_label_archive(dex, tmp_path):
    root = _copy(dex, tmp_path)
    lab = _frame_dir(dex, root, 3) / "labels_000001.npz"
    _cut(lab, lab.stat().st_size // 2)
    with pytest.raises(DataError, match=re.escape(str(lab)) + r".*cannot read the DexYCB label file"):
        DexYCBDataset(root, mano_dir=dex["mano"], serials=DEX_SERIALS)
    skip = DexYCBDataset(root, mano_dir=dex["mano"], serials=DEX_SERIALS, skip_bad_frames=True)
    assert skip.skipped["bad label file"] == 1 and len(skip) == len(dex["clean"]) - 1


def test_bad_sequence_meta_and_calibration_name_file_and_key(dex, tmp_path):
    import yaml

    root = _copy(dex, tmp_path)
    meta = root / S01 / dex["truth"]["sequences"][(S01, 0)] / "meta.yml"
    good = meta.read_text()
    meta.write_text(good.replace("num_frames: 2", "num_frames: two"))
    with pytest.raises(DataError, match=re.escape(str(meta)) + r".*key 'num_frames' must be an integer"):
        DexYCBDataset(root, mano_dir=dex["mano"], serials=DEX_SERIALS)
    meta.write_text("ycb_ids: [1, 2\n")
    with pytest.raises(DataError, match=re.escape(str(meta)) + ".*not a valid YAML file"):
        DexYCBDataset(root, mano_dir=dex["mano"], serials=DEX_SERIALS)
    meta.write_text("!!python/object/apply:os.system ['echo unsafe']\n")  # plain data only
    with pytest.raises(DataError, match="not a valid YAML file"):
        DexYCBDataset(root, mano_dir=dex["mano"], serials=DEX_SERIALS)
    meta.write_text(good)
    betas = root / "calibration" / "mano_20200709_140042_subject-01_right" / "mano.yml"
    betas.write_text(yaml.safe_dump({"betas": [0.1] * 9 + [float("nan")]}))
    with pytest.raises(DataError, match=re.escape(str(betas)) + r".*key 'betas' has 1 non-finite"):
        DexYCBDataset(root, mano_dir=dex["mano"], serials=DEX_SERIALS)


# ---------------------------------------------------------------------------------------------
# MANO paths: the folder or the .pkl itself


def test_mano_model_path_takes_the_pkl_or_its_folder(tmp_path, monkeypatch):
    make_mano_dir(tmp_path / "flat")
    right, left = tmp_path / "flat" / "MANO_RIGHT.pkl", tmp_path / "flat" / "MANO_LEFT.pkl"
    assert mano_model_path("right", tmp_path / "flat") == right
    assert mano_model_path("right", right) == right
    assert mano_model_path("left", right) == left  # the other side: its sibling
    assert mano_model_path("right", str(left)) == right
    monkeypatch.setenv("HOGAN_MANO_DIR", str(right))
    assert mano_model_path("right") == right
    monkeypatch.delenv("HOGAN_MANO_DIR")
    # HOGAN's own asset layout, .../models/mano/, which find_mano_file always searched.
    make_mano_dir(tmp_path / "assets" / "models" / "mano", sides=("right",))
    assert mano_model_path("right", tmp_path / "assets") == tmp_path / "assets" / "models" / "mano" / "MANO_RIGHT.pkl"
    with pytest.raises(DataPathError, match=r"is the right hand, and the left hand's MANO_LEFT.pkl is not next to it"):
        mano_model_path("left", tmp_path / "assets" / "models" / "mano" / "MANO_RIGHT.pkl")
    with pytest.raises(DataPathError, match=r"MANO model file .*nope\.pkl.* does not exist"):
        mano_model_path("right", tmp_path / "nope.pkl")
    with pytest.raises(DataPathError, match=r"(?s)tried:.*models/mano/MANO_LEFT\.pkl"):
        mano_model_path("left", tmp_path / "assets")
    # A file under another name is the file the user named, for either side (as find_mano_file).
    shutil.copy(right, tmp_path / "my_mano.pkl")
    assert mano_model_path("left", tmp_path / "my_mano.pkl") == tmp_path / "my_mano.pkl"


def test_dexycb_mano_dir_as_pkl_gives_the_same_samples(dex):
    pkl = DexYCBDataset(dex["root"], mano_dir=dex["mano"] / "MANO_RIGHT.pkl", serials=DEX_SERIALS)
    assert pkl.frame_ids() == dex["clean"].frame_ids()
    for i, fid in enumerate(pkl.frame_ids()):
        _same(pkl[i], dex["samples"][fid])
    both = DexYCBDataset(dex["root"], mano_dir=dex["mano"] / "MANO_RIGHT.pkl", serials=DEX_SERIALS[:1],
                         sides=("right", "left"))
    ref = DexYCBDataset(dex["root"], mano_dir=dex["mano"], serials=DEX_SERIALS[:1], sides=("right", "left"))
    left = [i for i in range(len(ref)) if ref[i]["hand_side"] == "left"]
    assert left
    for i in left:
        _same(both[i], ref[i])


# ---------------------------------------------------------------------------------------------
# YCB roots and unknown object names


@pytest.fixture(scope="module")
def dex_models(tmp_path_factory):
    base = tmp_path_factory.mktemp("dex_models")
    make_dexycb_fixture(base / "dex_ycb", with_models=True)
    make_mano_dir(base / "mano", sides=("right",))
    return base


def test_build_assets_takes_the_ycb_root_from_the_dataset(dex_models, monkeypatch, tmp_path):
    from hogan.config import DataConfig
    from hogan.data.factory import build_assets
    from hogan.objects.ycb import load_ycb_object

    monkeypatch.delenv("HOGAN_YCB_ROOT", raising=False)
    root = dex_models / "dex_ycb"
    ds = DexYCBDataset(root, mano_dir=dex_models / "mano", serials=DEX_SERIALS)
    assert ds.ycb_root == (root / "models").absolute()
    data = DataConfig(name="dexycb", hand_model=str(dex_models / "mano" / "MANO_RIGHT.pkl"), obj_max_faces=100,
                      ycb_root=str(tmp_path / "not_used"))
    hand, objects = build_assets(data, base=ds)
    assert sorted(objects) == sorted({ds[i]["obj_name"] for i in range(len(ds))})
    for name, mesh in objects.items():
        assert torch.equal(mesh.verts, load_ycb_object(name, root=root, max_faces=100).verts)
    assert hand.num_verts == 778

    data = DataConfig(name="dexycb", hand_model=str(dex_models / "mano"), objects=("099_no_such_model",))
    with pytest.raises(MissingFileError, match=r"the YCB model of object '099_no_such_model' is missing, using YCB "
                       + re.escape(f"root {str(root / 'models')!r} (from the dexycb dataset's ycb_root)")
                       + r".*models found under .*019_pitcher_base"):
        build_assets(data, base=ds)
    # Without a dataset root, data.ycb_root is used, and the message says so.
    data = DataConfig(name="dexycb", hand_model=str(dex_models / "mano"), objects=("099_no_such_model",),
                      ycb_root=str(root))
    with pytest.raises(MissingFileError, match=r"\(from data\.ycb_root\)"):
        build_assets(data, base=None)
    data = DataConfig(name="dexycb", hand_model=str(dex_models / "mano"), objects=("099_no_such_model",))
    with pytest.raises(MissingFileError, match=r"no YCB root \(the dataset knows none"):
        build_assets(data, base=None)


def test_unknown_ycb_model_lists_the_models_found(tmp_path, monkeypatch):
    from hogan.objects.ycb import list_ycb_models, load_ycb_object

    truth = make_ycb_fixture(tmp_path, "006_mustard_bottle")
    make_ycb_fixture(tmp_path, "025_mug")
    assert list_ycb_models(tmp_path) == ["006_mustard_bottle", "025_mug"]
    mesh = load_ycb_object("006_mustard_bottle", root=tmp_path)
    assert mesh.num_faces == len(truth["faces"])
    with pytest.raises(MissingFileError, match=re.escape(str(tmp_path / "models" / "no_such_object"))
                       + r".*models found under .*: 006_mustard_bottle, 025_mug") as e:
        load_ycb_object("no_such_object", root=tmp_path)
    assert isinstance(e.value, FileNotFoundError)
    monkeypatch.setenv("HOGAN_YCB_ROOT", str(tmp_path / "models"))
    with pytest.raises(MissingFileError, match=r"\(YCB root from \$HOGAN_YCB_ROOT\); models found under "):
        load_ycb_object("no_such_object")
    with pytest.raises(MissingFileError, match=r"the YCB root .*elsewhere \(from the root argument\) is not a folder"):
        load_ycb_object("025_mug", root=tmp_path / "elsewhere")
    with pytest.raises(MissingFileError, match="no model folder"):
        load_ycb_object("025_mug", root=tmp_path / "models" / "025_mug")


def test_unknown_procedural_object_lists_the_known_ones():
    from hogan.objects.procedural import list_procedural_objects, load_procedural_object

    with pytest.raises(KeyError) as e:
        load_procedural_object("no_such")
    msg = e.value.args[0]
    assert "unknown procedural object 'no_such'" in msg
    assert all(n in msg for n in list_procedural_objects())
    assert load_procedural_object("soup_can", max_faces=300).num_faces <= 300


def test_pipeline_names_the_unknown_object_and_the_known_ones():
    from hogan.hand import load_hand_model
    from hogan.objects.procedural import load_procedural_object
    from hogan.pipeline import GeometryPipeline, UnknownObjectError
    from hogan.utils.cli import error_line

    objects = {n: load_procedural_object(n, max_faces=200) for n in ("soup_can", "mug")}
    pipe = GeometryPipeline(load_hand_model("procedural"), objects, atlas_size=32)
    assert pipe.object_indices(["mug", "soup_can", "mug"]).tolist() == [1, 0, 1]
    side = {"hand_pose": torch.zeros(2, 48), "hand_betas": torch.zeros(2, 10), "hand_trans": torch.zeros(2, 3),
            "obj_rot": torch.eye(3).expand(2, 3, 3), "obj_trans": torch.tensor([[0.0, 0.0, 0.5]] * 2),
            "obj_name": ["soup_can", "no_such_object"]}
    want = r"the batch names the object 'no_such_object' \(sample 1\), which this pipeline does not know; its " \
           r"known objects are soup_can, mug"
    with pytest.raises(UnknownObjectError, match=want) as e:
        pipe.pose(side)  # was a bare KeyError: 'no_such_object' from the mesh lookup
    assert isinstance(e.value, KeyError) and isinstance(e.value, DataError)
    assert str(e.value).startswith("the batch names") and error_line(e.value).startswith("error: the batch names")
    side["obj_name"] = ["soup_can", "mug"]
    verts = pipe.pose(side)  # valid names: as before (the unused object's vertices are NaN by design)
    finite = torch.isfinite(verts).all(-1).sum(1).tolist()
    nh = pipe.atlas.num_hand_verts
    assert finite == [nh + objects["soup_can"].num_verts, nh + objects["mug"].num_verts]
