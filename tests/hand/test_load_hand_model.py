"""``hogan.hand.load_hand_model``: the procedural hand, MANO files and folders, clear errors."""
from __future__ import annotations

import os
import sys

import pytest
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mano_fixture import write_fake_mano_pkl  # noqa: E402

import hogan.hand as hand_pkg  # noqa: E402
from hogan.hand import load_hand_model  # noqa: E402
from hogan.hand.mano import MANOLayer  # noqa: E402
from hogan.hand.procedural import ProceduralHand  # noqa: E402


@pytest.fixture(scope="module")
def mano_pkl(tmp_path_factory):
    path = tmp_path_factory.mktemp("mano") / "MANO_RIGHT.pkl"
    write_fake_mano_pkl(path)
    return path


def _forward_shapes(model, bsz=2):
    dt = model.v_template.dtype
    out = model(global_orient=torch.zeros(bsz, 3, dtype=dt), hand_pose=torch.zeros(bsz, 45, dtype=dt),
                betas=torch.zeros(bsz, 10, dtype=dt), transl=torch.zeros(bsz, 3, dtype=dt))
    return out.vertices.shape, out.joints.shape, out.full_pose.shape


def test_procedural_is_the_default():
    model = load_hand_model()
    assert isinstance(model, ProceduralHand) and model.side == "right"
    assert model.v_template.dtype == torch.float32
    v, j, p = _forward_shapes(model)
    assert v == (2, model.num_verts, 3) and j == (2, 21, 3) and p == (2, 48)
    assert isinstance(load_hand_model("procedural", dtype=torch.float64).v_template, torch.Tensor)
    assert load_hand_model("procedural", dtype=torch.float64).v_template.dtype == torch.float64


def test_procedural_accepts_only_the_no_op_mano_options():
    load_hand_model("procedural", use_pca=False, flat_hand_mean=True, num_pca_comps=45, side="right")
    with pytest.raises(ValueError, match="no pose PCA"):
        load_hand_model("procedural", use_pca=True)
    with pytest.raises(ValueError, match="no pose PCA"):
        load_hand_model("procedural", flat_hand_mean=False)
    with pytest.raises(ValueError, match="right hand only"):
        load_hand_model("procedural", side="left")
    with pytest.raises(TypeError, match="unexpected options"):
        load_hand_model("procedural", tip_convention="ho3d")


def test_unknown_names_and_paths_list_the_choices(tmp_path):
    for bad in ("bogus", str(tmp_path / "nope.pkl"), str(tmp_path)):
        with pytest.raises(ValueError) as info:
            load_hand_model(bad)
        message = str(info.value)
        assert "'procedural'" in message and "MANO_RIGHT.pkl" in message and ".pkl" in message
    with pytest.raises(TypeError, match="name_or_path"):
        load_hand_model(3)


def test_a_mano_pickle_dispatches_to_the_mano_layer(mano_pkl):
    model = load_hand_model(str(mano_pkl))
    assert isinstance(model, MANOLayer) and model.num_verts == 778
    v, j, p = _forward_shapes(model)
    assert v == (2, 778, 3) and j == (2, 21, 3) and p == (2, 48)
    # Options reach load_mano.
    pca = load_hand_model(mano_pkl, use_pca=True, num_pca_comps=6, dtype=torch.float64)
    assert pca.use_pca and pca.num_pca_comps == 6 and pca.v_template.dtype == torch.float64


def test_a_mano_folder_dispatches_to_the_mano_layer(mano_pkl):
    model = load_hand_model(mano_pkl.parent)
    assert isinstance(model, MANOLayer)
    nested = mano_pkl.parent.parent / "nested_root"
    (nested / "models").mkdir(parents=True)
    write_fake_mano_pkl(nested / "models" / "MANO_RIGHT.pkl")
    assert isinstance(load_hand_model(str(nested)), MANOLayer)


def test_package_exports_are_lazy_and_complete():
    from hogan.hand.output import HandOutput

    assert hand_pkg.HandOutput is HandOutput
    assert hand_pkg.ProceduralHand is ProceduralHand
    assert set(hand_pkg.__all__) >= {"load_hand_model", "HandOutput", "ProceduralHand"}
    with pytest.raises(AttributeError):
        hand_pkg.not_a_thing  # noqa: B018
