"""MANO reader and layer: chumpy-free unpickling, validation, analytic forward checks, smplx parity."""
from __future__ import annotations

import os
import pickle
import struct
import sys

import numpy as np
import pytest
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mano_fixture import fake_mano_arrays, write_fake_mano_pkl, write_pickle_with_globals  # noqa: E402
from conftest import DEVICES  # noqa: E402

from hogan.hand.mano import MANOLayer, find_mano_file, load_mano, read_mano_pkl  # noqa: E402
from hogan.hand.output import HandOutput  # noqa: E402
from hogan.utils.errors import DataError, UnsafeFileError  # noqa: E402

TOL = {torch.float32: 1e-6, torch.float64: 1e-12}


@pytest.fixture(scope="module")
def mano_dir(tmp_path_factory):
    """A folder with an official-style MANO_RIGHT.pkl / MANO_LEFT.pkl (chumpy + CSC encoded)."""
    root = tmp_path_factory.mktemp("mano")
    arrays = {side: write_fake_mano_pkl(root / f"MANO_{side.upper()}.pkl", side=side) for side in ("right", "left")}
    return root, arrays


@pytest.fixture(scope="module")
def data_right(mano_dir):
    return read_mano_pkl(mano_dir[0] / "MANO_RIGHT.pkl")


def _layer(data, dtype=torch.float64, **kw):
    return MANOLayer(data, dtype=dtype, **kw)


def _rand(bsz, n, seed, scale=1.0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(bsz, n, generator=g, dtype=torch.float64) * scale).to(dtype)


def _assert_same_arrays(got, want):
    assert set(want) <= set(got)
    for key, value in want.items():
        if isinstance(value, str):
            assert got[key] == value, key
        else:
            assert isinstance(got[key], np.ndarray), key
            assert got[key].shape == value.shape, key
            np.testing.assert_array_equal(got[key], value, err_msg=key)


# ------------------------------------------------------------------------------------------
# Reader


@pytest.mark.parametrize("csc", ["stub", "scipy"])
@pytest.mark.parametrize("shapedirs_style", ["select", "ch"])
def test_read_official_encoding(tmp_path, csc, shapedirs_style):
    path = tmp_path / "MANO_RIGHT.pkl"
    want = write_fake_mano_pkl(path, csc=csc, shapedirs_style=shapedirs_style)
    raw = path.read_bytes()
    # The fixture must reference the real global names that the official file uses.
    assert b"cchumpy.ch\nCh\n" in raw and b"c__builtin__\nset\n" in raw
    assert b"cnumpy.core.multiarray\n_reconstruct\n" in raw
    assert (b"cscipy.sparse.csc\ncsc_matrix\n" if csc == "stub" else b"cscipy.sparse._csc\ncsc_matrix\n") in raw
    assert (b"cchumpy.reordering\nSelect\n" in raw) == (shapedirs_style == "select")
    got = read_mano_pkl(path)
    _assert_same_arrays(got, want)
    assert got["f"].dtype == np.int64 and got["kintree_table"].dtype == np.int64
    for key in ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "hands_components"):
        assert got[key].dtype == np.float64, key


def test_read_cleaned_plain_arrays(tmp_path):
    path = tmp_path / "MANO_LEFT.pkl"
    want = write_fake_mano_pkl(path, side="left", seed=3, with_chumpy_objects=False)
    assert b"chumpy" not in path.read_bytes()
    _assert_same_arrays(read_mano_pkl(path), want)


def test_read_needs_neither_chumpy_nor_scipy(mano_dir, monkeypatch):
    for mod in ("chumpy", "chumpy.ch", "chumpy.reordering", "scipy", "scipy.sparse", "scipy.sparse.csc",
                "scipy.sparse._csc"):
        monkeypatch.setitem(sys.modules, mod, None)  # any import of these now fails
    _assert_same_arrays(read_mano_pkl(mano_dir[0] / "MANO_RIGHT.pkl"), mano_dir[1]["right"])


def test_directory_layouts_and_env_var(tmp_path, monkeypatch):
    for sub in ("", "models", "mano", os.path.join("mano", "models")):
        root = tmp_path / f"layout_{sub.replace(os.sep, '_') or 'flat'}"
        (root / sub).mkdir(parents=True)
        write_fake_mano_pkl(root / sub / "MANO_LEFT.pkl", side="left", with_chumpy_objects=False)
        assert find_mano_file(root, "left") == os.path.join(str(root), *([sub] if sub else []), "MANO_LEFT.pkl")
    monkeypatch.setenv("HOGAN_MANO_DIR", str(tmp_path / "layout_models"))
    assert find_mano_file(None, "left").endswith(os.path.join("models", "MANO_LEFT.pkl"))
    assert load_mano(side="left").side == "left"


def _assert_where_mano_comes_from(msg):
    for part in ("mano.is.tue.mpg.de", "mano_v1_2.zip", "models/MANO_RIGHT.pkl", "HOGAN_MANO_DIR"):
        assert part in msg


def test_missing_file_errors(tmp_path, monkeypatch):
    missing = tmp_path / "nope" / "MANO_RIGHT.pkl"
    with pytest.raises(FileNotFoundError) as err:
        read_mano_pkl(missing)
    assert str(missing) in str(err.value)
    _assert_where_mano_comes_from(str(err.value))
    with pytest.raises(FileNotFoundError) as err:
        load_mano(tmp_path, side="left")  # an existing folder without the file
    assert os.path.join(str(tmp_path), "models", "MANO_LEFT.pkl") in str(err.value)
    _assert_where_mano_comes_from(str(err.value))
    monkeypatch.delenv("HOGAN_MANO_DIR", raising=False)
    with pytest.raises(FileNotFoundError) as err:
        load_mano()
    _assert_where_mano_comes_from(str(err.value))


def _write_modified(path, **changes):
    arrays = fake_mano_arrays()
    for key, value in changes.items():
        if value is None:
            del arrays[key]
        else:
            arrays[key] = value
    write_pickle_with_globals(arrays, path, {})
    return path


def test_missing_key_is_named(tmp_path):
    path = _write_modified(tmp_path / "MANO_RIGHT.pkl", posedirs=None)
    with pytest.raises(KeyError) as err:
        read_mano_pkl(path)
    assert "posedirs" in str(err.value) and str(path) in str(err.value)


@pytest.mark.parametrize("key, bad, expect", [
    ("shapedirs", np.zeros((778, 3, 9)), "(778, 3, 10)"),
    ("v_template", np.zeros((777, 3)), "(778, 3)"),
    ("J_regressor", np.full((16, 779), 1 / 779), "(16, 778)"),
    ("hands_components", np.zeros((45, 44)), "(45, 45)"),
    ("f", np.zeros((1538, 3)), "integer"),
    ("f", np.full((1538, 3), 778, dtype=np.uint32), "[0, 777]"),
    ("weights", np.full((778, 16), 0.5), "sum to 1"),
    ("kintree_table", np.array([[4294967295] + list(range(15)), list(range(15, -1, -1))]), "row 1"),
    ("kintree_table", np.array([[4294967295, 2] + list(range(1, 15)), list(range(16))]), "before"),
    ("bs_style", "lbs_dual", "lbs"),
])
def test_wrong_content_is_named(tmp_path, key, bad, expect):
    path = _write_modified(tmp_path / "MANO_RIGHT.pkl", **{key: bad})
    with pytest.raises(ValueError) as err:
        read_mano_pkl(path)
    msg = str(err.value)
    assert repr(key) in msg and expect in msg and str(path) in msg


def _raw_reduce_pickle(module: str, name: str, arg: str) -> bytes:
    """Protocol-2 pickle of ``module.name(arg)``: the classic code-execution payload."""
    data = arg.encode()
    return (b"\x80\x02c" + module.encode() + b"\n" + name.encode() + b"\n"
            + b"X" + struct.pack("<I", len(data)) + data + b"\x85R.")


@pytest.mark.parametrize("module, name", [
    ("os", "system"), ("posix", "system"), ("subprocess", "getoutput"), ("builtins", "eval"),
    ("__builtin__", "getattr"), ("numpy", "load"), ("scipy.sparse", "load_npz"),
])
def test_malicious_pickle_is_refused(tmp_path, module, name):
    marker = tmp_path / "pwned"
    path = tmp_path / "MANO_RIGHT.pkl"
    path.write_bytes(_raw_reduce_pickle(module, name, f"touch {marker}"))
    with pytest.raises(UnsafeFileError) as err:
        read_mano_pkl(path)
    assert isinstance(err.value, pickle.UnpicklingError)  # still what callers catch
    assert f"{module}.{name}" in str(err.value) and str(path) in str(err.value)
    assert "MANO" in str(err.value)
    assert not marker.exists()


@pytest.mark.parametrize("module, name", [("__builtin__", "set"), ("builtins", "frozenset")])
def test_the_shared_allow_list_applies(tmp_path, module, name):
    """The reader builds on hogan.utils.safe_pickle: its inert builtins load (no refusal), but a
    file holding one instead of a dict is still not a MANO model."""
    path = tmp_path / "MANO_RIGHT.pkl"
    path.write_bytes(_raw_reduce_pickle(module, name, "ab"))
    with pytest.raises(ValueError, match="a MANO pickle holds a dict"):
        read_mano_pkl(path)


def test_persistent_ids_are_refused(tmp_path):
    path = tmp_path / "MANO_RIGHT.pkl"
    path.write_bytes(b"\x80\x02X\x01\x00\x00\x00aQ.")  # BINPERSID on the string "a"
    with pytest.raises(UnsafeFileError, match="persistent ids"):
        read_mano_pkl(path)


def test_unknown_chumpy_class_is_a_clear_error(tmp_path):
    arrays = fake_mano_arrays()
    obj = dict(arrays)
    from mano_fixture import _stub_module  # the stand-in classes of the fixture
    obj["shapedirs"] = _stub_module().Select(a=1, b=2)
    path = tmp_path / "MANO_RIGHT.pkl"
    write_pickle_with_globals(obj, path, {"Select": "chumpy.ch_ops add"})
    with pytest.raises(ValueError) as err:
        read_mano_pkl(path)
    assert "chumpy.ch_ops.add" in str(err.value) and "'shapedirs'" in str(err.value)


def test_not_a_pickle(tmp_path):
    path = tmp_path / "MANO_RIGHT.pkl"
    path.write_bytes(b"not a pickle at all")
    with pytest.raises(DataError, match="not a readable MANO pickle"):
        read_mano_pkl(path)


# ------------------------------------------------------------------------------------------
# Layer: construction


def test_layer_buffers_and_attributes(mano_dir, data_right):
    layer = load_mano(mano_dir[0] / "MANO_RIGHT.pkl")
    assert layer.side == "right" and layer.num_verts == 778 and layer.num_joints == 16
    assert layer.dtype == torch.float32
    assert layer.faces.dtype == torch.int64 and tuple(layer.faces.shape) == (1538, 3)
    np.testing.assert_array_equal(layer.faces.numpy(), data_right["f"])
    assert layer.parents.tolist() == [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14]
    assert layer.tip_ids.tolist() == [745, 317, 444, 556, 673]
    assert tuple(layer.J_regressor.shape) == (16, 778)
    np.testing.assert_allclose(layer.J_regressor.double().numpy(), data_right["J_regressor"], rtol=1e-6)
    names = dict(layer.named_buffers())
    for key in ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "hands_components", "hands_mean"):
        assert key in names
    # posedirs is stored ready for one matmul: row = pose feature, column = 3 * vertex + xyz.
    pd = data_right["posedirs"]
    np.testing.assert_allclose(layer.posedirs[20, 3 * 100 + 2].item(), pd[100, 2, 20], rtol=1e-6)


def test_left_hand_and_shapedirs_fix(mano_dir):
    root, arrays = mano_dir
    plain = load_mano(root, side="left", dtype=torch.float64)
    fixed = load_mano(root, side="left", fix_left_shapedirs=True, dtype=torch.float64)
    assert plain.tip_ids.tolist() == [745, 317, 445, 556, 673]
    sd = arrays["left"]["shapedirs"]
    np.testing.assert_array_equal(plain.shapedirs.numpy(), sd)
    np.testing.assert_array_equal(fixed.shapedirs.numpy()[:, 0], -sd[:, 0])
    np.testing.assert_array_equal(fixed.shapedirs.numpy()[:, 1:], sd[:, 1:])
    with pytest.raises(ValueError, match="left hand"):
        load_mano(root, side="right", fix_left_shapedirs=True)
    with pytest.raises(ValueError, match="side='left'"):
        load_mano(root / "MANO_LEFT.pkl", side="right")


def test_tip_conventions(data_right):
    assert _layer(data_right, tip_convention="ho3d").tip_ids.tolist() == [744, 333, 444, 555, 672]
    assert _layer(data_right, tip_convention="smplx").tip_ids.tolist() == [744, 320, 443, 554, 671]
    with pytest.raises(ValueError, match="convention"):
        _layer(data_right, tip_convention="mano")


def test_bad_constructor_arguments(data_right):
    with pytest.raises(ValueError, match="num_pca_comps"):
        _layer(data_right, use_pca=True, num_pca_comps=46)
    with pytest.raises(ValueError, match="side"):
        _layer(data_right, side="both")


# ------------------------------------------------------------------------------------------
# Layer: analytic forward checks


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_zero_parameters_give_the_template(data_right, device, dtype):
    layer = _layer(data_right, dtype=dtype).to(device)
    out = layer()
    assert isinstance(out, HandOutput)
    assert out.vertices.shape == (1, 778, 3) and out.joints.shape == (1, 21, 3) and out.full_pose.shape == (1, 48)
    assert out.vertices.dtype == dtype and out.vertices.device.type == device
    v_t = torch.as_tensor(data_right["v_template"])
    tol = TOL[dtype]
    torch.testing.assert_close(out.vertices[0].cpu().double(), v_t, atol=tol, rtol=0)
    j16 = torch.as_tensor(data_right["J_regressor"] @ data_right["v_template"])
    torch.testing.assert_close(out.joints[0, :16].cpu().double(), j16, atol=tol, rtol=0)
    torch.testing.assert_close(out.joints[0, 16:].cpu().double(), v_t[[745, 317, 444, 556, 673]], atol=tol, rtol=0)
    assert torch.count_nonzero(out.full_pose) == 0


def _rotation_matrix(rotvec: torch.Tensor) -> torch.Tensor:
    """Independent reference: the matrix exponential of the cross-product matrix."""
    x, y, z = rotvec.tolist()
    k = torch.tensor([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]], dtype=torch.float64)
    return torch.linalg.matrix_exp(k)


def test_global_orient_rotates_about_the_wrist(data_right):
    layer = _layer(data_right)
    betas = _rand(2, 10, 1)
    go = _rand(2, 3, 2)
    rest = layer(betas=betas)
    posed = layer(global_orient=go, betas=betas)
    j0 = torch.einsum("v,bvc->bc", layer.J_regressor[0], rest.vertices)
    torch.testing.assert_close(posed.joints[:, 0], j0, atol=1e-12, rtol=0)  # the wrist stays put
    # Rodrigues adds 1e-8 to the axis-angle components before the norm (the standard MANO
    # convention, kept for smplx parity), so the exact rotation differs by O(1e-8) relative.
    for b in range(2):
        rot = _rotation_matrix(go[b])
        want = (rest.vertices[b] - j0[b]) @ rot.T + j0[b]
        torch.testing.assert_close(posed.vertices[b], want, atol=1e-9, rtol=0)
        torch.testing.assert_close(posed.joints[b], (rest.joints[b] - j0[b]) @ rot.T + j0[b], atol=1e-9, rtol=0)


def test_transl_is_added_after_skinning(data_right):
    layer = _layer(data_right)
    args = dict(global_orient=_rand(3, 3, 1), hand_pose=_rand(3, 45, 2, 0.4), betas=_rand(3, 10, 3))
    transl = _rand(3, 3, 4, 0.2)
    base = layer(**args)
    moved = layer(**args, transl=transl)
    assert torch.equal(moved.vertices, base.vertices + transl[:, None])
    assert torch.equal(moved.joints, base.joints + transl[:, None])
    assert torch.equal(moved.full_pose, base.full_pose)


def test_full_pca_equals_axis_angle_with_mean(data_right):
    pca = _layer(data_right, use_pca=True, num_pca_comps=45, flat_hand_mean=False)
    flat = _layer(data_right, use_pca=False, flat_hand_mean=True)
    coeffs = _rand(2, 45, 5, 0.5)
    hand_pose = torch.as_tensor(data_right["hands_mean"] + coeffs.numpy() @ data_right["hands_components"])
    go, betas = _rand(2, 3, 6), _rand(2, 10, 7)
    a = pca(global_orient=go, hand_pose=coeffs, betas=betas)
    b = flat(global_orient=go, hand_pose=hand_pose, betas=betas)
    torch.testing.assert_close(a.full_pose, b.full_pose, atol=1e-12, rtol=0)
    torch.testing.assert_close(a.vertices, b.vertices, atol=1e-12, rtol=0)
    torch.testing.assert_close(a.joints, b.joints, atol=1e-12, rtol=0)


def test_hand_mean_in_axis_angle_and_truncated_pca(data_right):
    mean = torch.as_tensor(data_right["hands_mean"])
    aa = _layer(data_right, flat_hand_mean=False)
    torch.testing.assert_close(aa().full_pose[0, 3:], mean, atol=0, rtol=0)
    pca = _layer(data_right, use_pca=True, num_pca_comps=6, flat_hand_mean=True)
    coeffs = _rand(1, 6, 8)
    want = coeffs.numpy() @ data_right["hands_components"][:6]
    np.testing.assert_allclose(pca(hand_pose=coeffs).full_pose[0, 3:].numpy(), want[0], atol=1e-12)


def test_inputs_are_checked(data_right):
    layer = _layer(data_right)
    with pytest.raises(ValueError, match="hand_pose"):
        layer(hand_pose=torch.zeros(2, 44, dtype=torch.float64))
    with pytest.raises(ValueError, match="B=2"):
        layer(global_orient=torch.zeros(2, 3, dtype=torch.float64), betas=torch.zeros(3, 10, dtype=torch.float64))
    with pytest.raises(TypeError, match="float64"):
        layer(betas=torch.zeros(1, 10, dtype=torch.float32))
    with pytest.raises(TypeError, match="torch.Tensor"):
        layer(transl=np.zeros((1, 3)))
    pca = _layer(data_right, use_pca=True, num_pca_comps=12)
    with pytest.raises(ValueError, match="hand_pose"):
        pca(hand_pose=torch.zeros(1, 45, dtype=torch.float64))
    out = layer(betas=torch.zeros(4, 10, dtype=torch.float64))  # the others default to zeros
    assert out.vertices.shape == (4, 778, 3)


def test_to_dtype_and_gradients(data_right):
    layer = _layer(data_right, dtype=torch.float32).to(torch.float64)
    assert layer.dtype == torch.float64 and layer.faces.dtype == torch.int64 and layer.parents.dtype == torch.int64
    go = _rand(1, 3, 9).requires_grad_()
    betas = _rand(1, 10, 10).requires_grad_()
    hand_pose = _rand(1, 45, 11, 0.3)

    def f(go, betas):
        out = layer(global_orient=go, hand_pose=hand_pose, betas=betas)
        return out.vertices[:, ::97], out.joints

    assert torch.autograd.gradcheck(f, (go, betas), eps=1e-6, atol=1e-6)


# ------------------------------------------------------------------------------------------
# Parity with smplx (a test-only dependency)


def _smplx_inputs(bsz, pose_dim, seed):
    return dict(global_orient=_rand(bsz, 3, seed), hand_pose=_rand(bsz, pose_dim, seed + 1, 0.5),
                betas=_rand(bsz, 10, seed + 2), transl=_rand(bsz, 3, seed + 3, 0.1))


@pytest.fixture(scope="module")
def smplx_dir(tmp_path_factory):
    """A cleaned (plain-array) MANO file, float32-exact because smplx rounds through float32."""
    root = tmp_path_factory.mktemp("smplx")
    (root / "mano").mkdir()
    arrays = write_fake_mano_pkl(root / "mano" / "MANO_RIGHT.pkl", seed=11, with_chumpy_objects=False,
                                 float32_exact=True)
    return root, arrays


@pytest.mark.parametrize("use_pca, ncomps, flat", [
    (False, 45, True), (False, 45, False), (True, 12, False), (True, 12, True),
])
def test_parity_with_smplx(smplx_dir, use_pca, ncomps, flat):
    smplx = pytest.importorskip("smplx")
    root, _ = smplx_dir
    for dtype, tol in ((torch.float64, 1e-12), (torch.float32, 1e-6)):
        # smplx.create joins the model type onto the folder: <root>/mano/MANO_RIGHT.pkl.
        ref = smplx.create(str(root), "mano", use_pca=use_pca, num_pca_comps=ncomps, flat_hand_mean=flat,
                           is_rhand=True, dtype=dtype)
        ours = load_mano(root / "mano", use_pca=use_pca, num_pca_comps=ncomps, flat_hand_mean=flat, dtype=dtype)
        inputs = {k: v.to(dtype) for k, v in _smplx_inputs(3, ncomps if use_pca else 45, 20).items()}
        with torch.no_grad():
            want = ref(**inputs)
            got = ours(**inputs)
        torch.testing.assert_close(got.vertices, want.vertices, atol=tol, rtol=0)
        torch.testing.assert_close(got.joints[:, :16], want.joints[:, :16], atol=tol, rtol=0)


def test_parity_with_smplx_mano_class_and_file_path(smplx_dir):
    smplx = pytest.importorskip("smplx")
    root, _ = smplx_dir
    path = root / "mano" / "MANO_RIGHT.pkl"
    ref = smplx.MANO(model_path=str(path), use_pca=False, flat_hand_mean=True, dtype=torch.float64)
    ours = load_mano(path, dtype=torch.float64)
    inputs = _smplx_inputs(2, 45, 30)
    with torch.no_grad():
        torch.testing.assert_close(ours(**inputs).vertices, ref(**inputs).vertices, atol=1e-12, rtol=0)
