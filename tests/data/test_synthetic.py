"""The embedded synthetic dataset: determinism, splits, contract, contacts, cache, consistency."""
import json
import os

import numpy as np
import pytest
import torch

from hogan.data import collate_pairs, load_pairs, validate_sample
from hogan.data.synthetic import SyntheticConfig, SyntheticDataset, ensure_synthetic, generate_synthetic, main

SMALL = dict(image_size=48, num_train_sequences=2, num_test_sequences=2, frames_per_sequence=3, texture_size=64,
             obj_max_faces=600, num_test_pairs=5)


@pytest.fixture(scope="module")
def dataset_root(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("syn") / "a")
    generate_synthetic(SyntheticConfig(seed=3, **SMALL), root, progress=False)
    return root


def _files(root):
    out = {}
    for d, _, names in os.walk(root):
        for n in names:
            p = os.path.join(d, n)
            out[os.path.relpath(p, root)] = open(p, "rb").read()
    return out


def test_same_seed_same_bytes_and_new_seed_new_data(dataset_root, tmp_path):
    again = str(tmp_path / "b")
    generate_synthetic(SyntheticConfig(seed=3, **SMALL), again, progress=False)
    assert _files(dataset_root) == _files(again)
    other = str(tmp_path / "c")
    generate_synthetic(SyntheticConfig(seed=4, **SMALL), other, progress=False)
    a = SyntheticDataset(dataset_root, "test")[0]["image"]
    b = SyntheticDataset(other, "test")[0]["image"]
    assert (a - b).abs().mean() > 0.02
    with pytest.raises(FileExistsError):
        generate_synthetic(SyntheticConfig(seed=3, **SMALL), again, progress=False)


def test_splits_are_disjoint_in_sequences_and_samples_follow_the_contract(dataset_root):
    train, test = SyntheticDataset(dataset_root, "train"), SyntheticDataset(dataset_root, "test")
    assert len(train) == 6 and len(test) == 6
    assert not set(train.sequence_index()) & set(test.sequence_index())
    for ds in (train, test):
        for i in range(len(ds)):
            s = ds[i]
            validate_sample(s, name=f"{ds.split}[{i}]")
            assert s["image"].shape == (3, 48, 48)
            assert s["mask_hand"].sum() > 0 and s["mask_obj"].sum() > 0
    info = json.load(open(os.path.join(dataset_root, "info.json")))
    assert info["frame"] == "opencv" and info["digest"] == SyntheticConfig(seed=3, **SMALL).digest()


def test_fixed_test_pairs_are_saved_within_sequences(dataset_root):
    ids, meta = load_pairs(os.path.join(dataset_root, "test_pairs.json"))
    assert len(ids) == 5
    for (sa, fa), (sb, fb) in ids:
        assert sa == sb and fa != fb


def _winding_number(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Generalised winding number of points w.r.t. a closed triangle mesh (Van Oosterom-Strackee)."""
    a = tri[None, :, 0] - points[:, None]
    b = tri[None, :, 1] - points[:, None]
    c = tri[None, :, 2] - points[:, None]
    la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
    det = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
    den = la * lb * lc + (a * b).sum(-1) * lc + (b * c).sum(-1) * la + (c * a).sum(-1) * lb
    return np.arctan2(det, den).sum(1) / (2 * np.pi)


def test_hand_touches_without_interpenetration(dataset_root):
    """Independent check: hand vertices inside the object (winding number) lie within the contact
    tolerance of its surface (exact closest points), for every frame."""
    from hogan.hand import load_hand_model
    from hogan.objects.decimate import closest_points_on_faces
    from hogan.objects.procedural import load_procedural_object

    hand = load_hand_model("procedural")
    ds = SyntheticDataset(dataset_root, "train")
    cfg = SyntheticConfig(seed=3, **SMALL)
    worst, touching = 0.0, 0
    for i in range(len(ds)):
        s = ds[i]
        obj = load_procedural_object(s["obj_name"], max_faces=cfg.obj_max_faces)
        with torch.no_grad():
            out = hand(global_orient=s["hand_pose"][None, :3], hand_pose=s["hand_pose"][None, 3:],
                       betas=s["hand_betas"][None], transl=s["hand_trans"][None])
        v = ((out.vertices[0] - s["obj_trans"]) @ s["obj_rot"]).double().numpy()  # into the model frame
        tri = obj.verts.double().numpy()[obj.faces.numpy()]
        inside = np.abs(_winding_number(v, tri)) > 0.5
        k = tri.shape[0]
        cp, _ = closest_points_on_faces(np.repeat(v, k, 0), np.tile(tri[:, 0], (len(v), 1)),
                                        np.tile(tri[:, 1], (len(v), 1)), np.tile(tri[:, 2], (len(v), 1)))
        dist = np.linalg.norm(cp - np.repeat(v, k, 0), axis=1).reshape(len(v), k).min(1)
        if inside.any():
            worst = max(worst, float(dist[inside].max()))
        touching += int((dist < 0.004).any())
    assert worst <= cfg.contact_tol + 0.0015, f"penetration {worst * 1000:.1f} mm"
    assert touching >= len(ds) - 1  # the hand holds the object in (almost) every frame


def test_rendered_masks_agree_with_the_geometry_pipeline(dataset_root):
    """The surface maps rebuilt from the annotations see the same hand/object pixels as the
    renderer that made the images (same meshes, same rasterizer)."""
    from hogan.pipeline import GeometryPipeline
    from hogan.config import ExperimentConfig
    from hogan.data.factory import build_assets

    ds = SyntheticDataset(dataset_root, "test")
    cfg = ExperimentConfig.from_dict({"data": {"name": "synthetic", "image_size": 48, "atlas_size": 32}})
    hand, objects = build_assets(cfg.data, ds)
    pipe = GeometryPipeline(hand, objects, atlas_size=32)
    seqs = ds.sequence_index()
    idx = list(seqs.values())[0]
    batch = collate_pairs([{"src": ds[idx[0]], "tgt": ds[idx[1]]}])
    maps = pipe.surface_maps(batch)
    for key, tgt in (("mask_hand", maps.mask_hand_tgt), ("mask_obj", maps.mask_obj_tgt)):
        ref = batch["tgt"][key]
        assert (tgt != ref).float().mean() < 0.002, key


def test_cache_reuses_and_regenerates_on_change(tmp_path):
    cfg = SyntheticConfig(seed=5, **SMALL)
    root = ensure_synthetic(cfg, str(tmp_path), progress=False)
    stamp = os.path.getmtime(os.path.join(root, "info.json"))
    assert ensure_synthetic(cfg, str(tmp_path), progress=False) == root
    assert os.path.getmtime(os.path.join(root, "info.json")) == stamp
    changed = SyntheticConfig(seed=5, **dict(SMALL, frames_per_sequence=2))
    root2 = ensure_synthetic(changed, str(tmp_path), progress=False)
    assert root2 != root and len(SyntheticDataset(root2, "train")) == 4
    ds = SyntheticDataset(split="train", cache_root=str(tmp_path), seed=5, **SMALL)
    assert ds.root == root
    with pytest.raises(FileNotFoundError, match="python -m hogan.data.synthetic"):
        SyntheticDataset(split="train", cache_root=str(tmp_path), generate=False, seed=6, **SMALL)


def test_cli(tmp_path, capsys):
    out = str(tmp_path / "cli")
    assert main(["--out", out, "--seed", "1", "--image-size", "32", "--train-sequences", "1", "--test-sequences", "1",
                 "--frames", "2", "--test-pairs", "2", "--objects", "soup_can"]) == 0
    assert "wrote the synthetic dataset" in capsys.readouterr().out
    s = SyntheticDataset(out, "train")[0]
    assert s["obj_name"] == "soup_can" and s["image"].shape == (3, 32, 32)
    with pytest.raises(ValueError, match="unknown procedural objects"):
        generate_synthetic(SyntheticConfig(objects=("teapot",), **SMALL), str(tmp_path / "x"), progress=False)


def test_stored_frames_decode_to_the_rendered_frames(dataset_root):
    """Rebuilding one test sequence in memory from the package's parts (identity, poses,
    rendering) gives the stored files: images quantised as ``floor(255 v + 0.5)``, the masks of
    the renderer's rasterization, the poses, the skin texture."""
    import cv2

    from hogan.data.synthetic.appearance import sample_identity
    from hogan.data.synthetic.grasp import sequence_poses
    from hogan.data.synthetic.render import SyntheticContext, atlas_image, frame_samples, render_frames
    from hogan.utils.image import to_uint8

    cfg = SyntheticConfig(seed=3, **SMALL)
    ctx = SyntheticContext(cfg)
    name = "E0000"
    rng = np.random.default_rng([cfg.seed] + [ord(c) for c in name])  # the generator's per-sequence seed
    betas, obj_name, skin, background = sample_identity(ctx, cfg, rng)
    frames, K = sequence_poses(ctx, cfg, rng, obj_name, betas)
    img, frag, out = render_frames(ctx, cfg, obj_name, betas, atlas_image(ctx, skin, obj_name), background, K, frames)
    samples = frame_samples(ctx, obj_name, betas, K, frames, img, frag, out, seq=name)
    ds = SyntheticDataset(dataset_root, "test")
    idx = ds.sequence_index()[name]
    assert len(idx) == len(samples) == SMALL["frames_per_sequence"]
    for i, want, im in zip(idx, samples, img):
        got = ds[i]
        assert torch.equal(got["image"], torch.floor(im.clamp(0, 1) * 255 + 0.5) / 127.5 - 1)
        assert torch.equal(got["mask_hand"], want["mask_hand"]) and torch.equal(got["mask_obj"], want["mask_obj"])
        assert got["obj_name"] == obj_name
        for key in ("hand_pose", "hand_trans", "obj_trans", "hand_joints"):
            assert torch.equal(got[key], want[key]), key
        torch.testing.assert_close(got["obj_rot"], want["obj_rot"], atol=1e-5, rtol=0)
    folder = os.path.join(dataset_root, "test", name)
    assert np.array_equal(cv2.imread(os.path.join(folder, "skin.png"))[:, :, ::-1], to_uint8(skin, (0, 1)))
    assert np.array_equal(cv2.imread(os.path.join(folder, "background.png"))[:, :, ::-1], to_uint8(background, (0, 1)))


def test_package_keeps_the_names_of_the_former_module():
    """``hogan.data.synthetic`` became a package; its public names and ``python -m`` still work."""
    import importlib.util

    import hogan.data.synthetic as syn
    from hogan.data.synthetic.grasp import GraspSolver
    from hogan.data.synthetic.render import make_trajectory

    for name in ("SyntheticConfig", "generate_synthetic", "ensure_synthetic", "SyntheticDataset", "default_cache_root",
                 "make_trajectory", "main", "GENERATOR_VERSION", "SurfaceSDF", "GraspSolver", "make_background",
                 "make_skin_texture", "SKIN_TONES", "FINGERS"):
        assert name in syn.__all__ and hasattr(syn, name), name
    assert syn.GraspSolver is GraspSolver and syn.make_trajectory is make_trajectory
    assert importlib.util.find_spec("hogan.data.synthetic.__main__") is not None  # python -m hogan.data.synthetic
