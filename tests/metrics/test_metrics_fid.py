"""FID: Fréchet distance closed forms, the InceptionV3 loading path and blocks, statistics and cache.

The Inception blocks are pytorch-fid's; the tests here check that the network we build from them
(without pytorch-fid's download) loads the published key layout and gives pytorch-fid's features.

No test here uses real Inception weights; the network tests load a random state dict through the
same path as the real file (a temporary TORCH_HOME), and their numbers mean nothing.
"""
import os
import warnings

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from pytorch_fid import inception as pytorch_fid_inception
from pytorch_fid.inception import FIDInceptionA, FIDInceptionC, FIDInceptionE_1, FIDInceptionE_2
from torchvision.models import inception as tv_inception

from hogan.metrics import fid
from hogan.metrics.fid import (
    FID_WEIGHTS_FILE, FeatureStats, cached_reference_stats, fid_inception_from_state_dict, frechet_distance, load_fid_inception,
    load_stats, protocol_hash, save_stats, stats_cache_path,
)
from hogan.utils.weights import WeightsUnavailable


def _random_spd(rng, d):
    a = rng.standard_normal((d, d))
    return a @ a.T + 0.1 * np.eye(d)


# ---------------------------------------------------------------- Fréchet distance

def test_frechet_equal_covariances_is_mean_distance():
    rng = np.random.default_rng(0)
    s = _random_spd(rng, 6)
    mu1, mu2 = rng.standard_normal(6), rng.standard_normal(6)
    assert frechet_distance(mu1, s, mu2, s) == pytest.approx(float(((mu1 - mu2) ** 2).sum()), abs=1e-8)
    assert frechet_distance(mu1, s, mu1, s) == pytest.approx(0.0, abs=1e-8)


def test_frechet_diagonal_closed_form():
    rng = np.random.default_rng(1)
    a, b = rng.uniform(0.1, 3, 5), rng.uniform(0.1, 3, 5)
    mu1, mu2 = rng.standard_normal(5), rng.standard_normal(5)
    expected = ((mu1 - mu2) ** 2).sum() + ((np.sqrt(a) - np.sqrt(b)) ** 2).sum()
    assert frechet_distance(mu1, np.diag(a), mu2, np.diag(b)) == pytest.approx(expected, rel=1e-10)


def test_frechet_commuting_covariances_closed_form():
    # same eigenvectors: the distance of the eigenvalues, as in the diagonal case
    rng = np.random.default_rng(2)
    q, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    a, b = rng.uniform(0.5, 2, 4), rng.uniform(0.5, 2, 4)
    s1, s2 = q @ np.diag(a) @ q.T, q @ np.diag(b) @ q.T
    s1, s2 = (s1 + s1.T) / 2, (s2 + s2.T) / 2
    expected = ((np.sqrt(a) - np.sqrt(b)) ** 2).sum()
    assert frechet_distance(np.zeros(4), s1, np.zeros(4), s2) == pytest.approx(expected, rel=1e-8)


def test_frechet_symmetric_and_one_dimensional():
    rng = np.random.default_rng(3)
    s1, s2 = _random_spd(rng, 5), _random_spd(rng, 5)
    mu1, mu2 = rng.standard_normal(5), rng.standard_normal(5)
    assert frechet_distance(mu1, s1, mu2, s2) == pytest.approx(frechet_distance(mu2, s2, mu1, s1), rel=1e-8)
    # 1-D: (m1 - m2)^2 + (s1 - s2)^2 for standard deviations s1, s2
    assert frechet_distance([1.0], [[4.0]], [3.0], [[9.0]]) == pytest.approx(4.0 + 1.0, rel=1e-12)


def test_frechet_singular_covariances():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy warns that the product is singular
        value = frechet_distance(np.zeros(3), np.diag([1.0, 0.0, 0.0]), np.ones(3), np.diag([4.0, 0.0, 0.0]))
    assert value == pytest.approx(3.0 + 1.0, abs=1e-6)


def test_frechet_input_checks():
    with pytest.raises(ValueError, match="shape"):
        frechet_distance(np.zeros(3), np.eye(3), np.zeros(2), np.eye(2))
    with pytest.raises(ValueError, match="symmetric"):
        frechet_distance(np.zeros(2), np.array([[1.0, 0.5], [0.0, 1.0]]), np.zeros(2), np.eye(2))
    with pytest.raises(ValueError, match="NaN"):
        frechet_distance(np.zeros(2), np.full((2, 2), np.nan), np.zeros(2), np.eye(2))


# ---------------------------------------------------------------- feature statistics

def test_feature_stats_match_numpy():
    g = torch.Generator().manual_seed(0)
    feats = torch.rand(23, 7, generator=g) * 3 + 5  # an offset mean exercises the cancellation
    stats = FeatureStats(dim=7)
    for chunk in feats.split([5, 1, 10, 7]):
        stats.update(chunk)
    ref = feats.double().numpy()
    assert stats.n == 23
    assert stats.mean().dtype == np.float64 and stats.cov().dtype == np.float64
    np.testing.assert_allclose(stats.mean(), ref.mean(axis=0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(stats.cov(), np.cov(ref, rowvar=False), rtol=0, atol=1e-11)
    assert frechet_distance(stats.mean(), stats.cov(), stats.mean(), stats.cov()) == pytest.approx(0, abs=1e-8)


def test_feature_stats_checks():
    stats = FeatureStats(dim=4)
    with pytest.raises(ValueError, match="no features"):
        stats.mean()
    stats.update(torch.rand(1, 4))
    with pytest.raises(ValueError, match="at least 2"):
        stats.cov()
    with pytest.raises(ValueError, match="shape"):
        stats.update(torch.rand(3, 5))


# ---------------------------------------------------------------- the network

def _he_random_state_dict(seed: int = 0) -> dict:
    """A plain dict with the keys of torchvision's Inception3(1008 classes, no aux head), He init.

    Built from torchvision's own class, not from ours, so loading it checks key compatibility with
    the published layout. He-initialised convs keep activations from vanishing across 90 layers.
    """
    torch.manual_seed(seed)
    net = tv_inception.inception_v3(weights=None, aux_logits=False, num_classes=1008, init_weights=False)
    state = {}
    for k, v in net.state_dict().items():
        v = v.clone()
        if k.endswith("conv.weight"):
            v.normal_(0.0, (2.0 / v[0].numel()) ** 0.5)
        elif k.endswith("bn.bias"):
            v.uniform_(-0.1, 0.1)
        state[k] = v
    return state


@pytest.fixture(scope="module")
def fid_home(tmp_path_factory):
    """A TORCH_HOME holding a random FID weight file; returns (folder, state dict written)."""
    home = tmp_path_factory.mktemp("torch_home_fid")
    state = _he_random_state_dict()
    os.makedirs(home / "hub" / "checkpoints")
    torch.save(state, home / "hub" / "checkpoints" / FID_WEIGHTS_FILE)
    return str(home), state


@pytest.fixture(scope="module")
def fid_net(fid_home):
    mp = pytest.MonkeyPatch()
    mp.setenv("TORCH_HOME", fid_home[0])
    try:
        yield load_fid_inception("cpu")
    finally:
        mp.undo()


def test_load_path_loads_every_key(fid_home, fid_net):
    _, state = fid_home
    own = fid_net.state_dict()
    assert set(own) == set(state)
    for k, v in state.items():
        assert torch.equal(own[k], v), k
    assert not fid_net.training
    assert not any(p.requires_grad for p in fid_net.parameters())


def test_strict_load_rejects_other_layouts(fid_home):
    _, state = fid_home
    missing = dict(state)
    del missing["Mixed_7c.branch_pool.conv.weight"]
    with pytest.raises(RuntimeError, match="Missing key"):
        fid_inception_from_state_dict(missing)
    wrong_fc = dict(state, **{"fc.weight": torch.zeros(1000, 2048), "fc.bias": torch.zeros(1000)})
    with pytest.raises(RuntimeError, match="size mismatch"):
        fid_inception_from_state_dict(wrong_fc)
    extra = dict(state, **{"AuxLogits.fc.weight": torch.zeros(1008, 768)})
    with pytest.raises(RuntimeError, match="Unexpected key"):
        fid_inception_from_state_dict(extra)


def test_state_dict_without_bn_counters_loads():
    # a converted file may lack BatchNorm's num_batches_tracked; torch fills them in for plain dicts
    state = {k: v for k, v in _he_random_state_dict(1).items() if not k.endswith("num_batches_tracked")}
    fid_inception_from_state_dict(state)


def test_missing_weights_unavailable(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    monkeypatch.delenv("HOGAN_ALLOW_DOWNLOAD", raising=False)
    with pytest.raises(WeightsUnavailable) as info:
        load_fid_inception()
    msg = str(info.value)
    assert FID_WEIGHTS_FILE in msg
    assert os.path.join(str(tmp_path), "hub", "checkpoints") in msg


def test_feature_plumbing(fid_net):
    seen = {}
    h1 = fid_net.Conv2d_1a_3x3.register_forward_pre_hook(lambda m, a: seen.__setitem__("input", a[0]))
    h2 = fid_net.Mixed_7c.register_forward_hook(lambda m, a, out: seen.__setitem__("mixed7c", out))
    try:
        g = torch.Generator().manual_seed(0)
        x = torch.rand(2, 3, 48, 64, generator=g)
        feats = fid_net(x)
    finally:
        h1.remove()
        h2.remove()
    expected_in = 2 * F.interpolate(x, size=(299, 299), mode="bilinear", align_corners=False) - 1
    torch.testing.assert_close(seen["input"], expected_in, rtol=0, atol=1e-6)
    assert seen["mixed7c"].shape == (2, 2048, 8, 8)
    assert feats.shape == (2, 2048) and feats.dtype == torch.float32
    torch.testing.assert_close(feats, seen["mixed7c"].mean(dim=(2, 3)))
    assert torch.isfinite(feats).all() and (feats >= 0).all()
    assert feats.std() > 1e-3  # He init keeps the random network's features alive
    assert (feats[0] - feats[1]).abs().max() > 1e-4
    # each image's features do not depend on the rest of the batch
    torch.testing.assert_close(fid_net(x[1:]), feats[1:], rtol=1e-4, atol=1e-5)


def test_network_input_range(fid_net):
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        fid_net(torch.rand(1, 3, 32, 32) * 2 - 1)


# ---------------------------------------------------------------- the FID block variants

def _pool_naive(x: torch.Tensor, kind: str) -> torch.Tensor:
    """3x3 stride-1 pooling over the in-image neighbours only (what TF's SAME padding does)."""
    out = torch.empty_like(x)
    h, w = x.shape[-2:]
    for i in range(h):
        for j in range(w):
            win = x[..., max(i - 1, 0):i + 2, max(j - 1, 0):j + 2]
            out[..., i, j] = win.mean(dim=(-2, -1)) if kind == "avg" else win.amax(dim=(-2, -1))
    return out


@pytest.mark.parametrize("make_tv,make_ours,pool,pool_channels", [
    (lambda: tv_inception.InceptionA(192, pool_features=32), lambda: FIDInceptionA(192, pool_features=32), "avg", 32),
    (lambda: tv_inception.InceptionC(768, channels_7x7=128), lambda: FIDInceptionC(768, channels_7x7=128), "avg", 192),
    (lambda: tv_inception.InceptionE(1280), lambda: FIDInceptionE_1(1280), "avg", 192),
    (lambda: tv_inception.InceptionE(2048), lambda: FIDInceptionE_2(2048), "max", 192),
], ids=["A", "C", "E_avg", "E_max"])
def test_fid_blocks(make_tv, make_ours, pool, pool_channels):
    torch.manual_seed(0)
    tv_block, ours = make_tv(), make_ours()
    ours.load_state_dict(tv_block.state_dict(), strict=True)
    tv_block.eval()
    ours.eval()
    cin = tv_block.branch1x1.conv.in_channels
    x = torch.rand(1, cin, 6, 7)
    with torch.no_grad():
        out_tv, out = tv_block(x), ours(x)
        expected_pool = ours.branch_pool(_pool_naive(x, pool))
    assert out.shape == out_tv.shape
    # the non-pool branches are torchvision's
    torch.testing.assert_close(out[:, :-pool_channels], out_tv[:, :-pool_channels])
    # the pool branch follows the naive in-image pooling, and differs from torchvision's
    torch.testing.assert_close(out[:, -pool_channels:], expected_pool, rtol=1e-5, atol=1e-5)
    assert (out[:, -pool_channels:] - out_tv[:, -pool_channels:]).abs().max() > 1e-4
    if pool == "avg":  # interior windows have no padding, so there the two agree
        torch.testing.assert_close(out[..., 1:-1, 1:-1], out_tv[..., 1:-1, 1:-1])


def test_network_uses_fid_blocks():
    net = fid.FIDInceptionV3()
    assert all(isinstance(getattr(net, n), FIDInceptionA) for n in ("Mixed_5b", "Mixed_5c", "Mixed_5d"))
    assert all(isinstance(getattr(net, n), FIDInceptionC) for n in ("Mixed_6b", "Mixed_6c", "Mixed_6d", "Mixed_6e"))
    assert isinstance(net.Mixed_7b, FIDInceptionE_1) and isinstance(net.Mixed_7c, FIDInceptionE_2)
    assert net.fc.out_features == 1008 and net.AuxLogits is None


def test_features_equal_pytorch_fid(fid_home, fid_net, monkeypatch):
    # pytorch-fid's own end-to-end extractor (resize, [-1, 1], blocks, pool3) on the same weights;
    # its download is replaced by the state dict of the test weight file.
    _, state = fid_home
    monkeypatch.setattr(pytorch_fid_inception, "load_state_dict_from_url", lambda *args, **kwargs: state)
    dims = pytorch_fid_inception.InceptionV3.BLOCK_INDEX_BY_DIM[2048]
    reference = pytorch_fid_inception.InceptionV3([dims]).eval()
    x = torch.rand(3, 3, 40, 56, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        expected = reference(x)[0].flatten(1)
    torch.testing.assert_close(fid_net(x), expected, rtol=1e-5, atol=1e-5)


# ---------------------------------------------------------------- reference statistics cache

PROTO = {"name": "synthetic_test_256", "resolution": 256, "num_images": 12, "data_seed": 0, "split": "test"}


def test_protocol_hash():
    assert protocol_hash(PROTO) == protocol_hash(dict(reversed(list(PROTO.items()))))
    for key, value in [("resolution", 128), ("num_images", 13), ("data_seed", 1), ("name", "other")]:
        assert protocol_hash(dict(PROTO, **{key: value})) != protocol_hash(PROTO)
    assert protocol_hash(dict(PROTO, extra=[1, 2])) != protocol_hash(PROTO)
    with pytest.raises(ValueError, match="name"):
        protocol_hash({"resolution": 256})
    with pytest.raises(TypeError, match="JSON"):
        protocol_hash({"name": "x", "seed": np.int64(3)})


def test_stats_cache_hit_and_miss(tmp_path):
    g = torch.Generator().manual_seed(0)
    calls = []

    def compute(scale):
        def run():
            calls.append(scale)
            s = FeatureStats(dim=5)
            s.update(torch.rand(12, 5, generator=g) * scale)
            return s
        return run

    mu, sigma, n, hit = cached_reference_stats(str(tmp_path), PROTO, compute(1.0))
    assert not hit and n == 12 and calls == [1.0]
    path = stats_cache_path(str(tmp_path), PROTO)
    assert os.path.isfile(path) and protocol_hash(PROTO) in os.path.basename(path)
    mu2, sigma2, n2, hit2 = cached_reference_stats(str(tmp_path), PROTO, compute(2.0))
    assert hit2 and calls == [1.0] and n2 == 12
    np.testing.assert_array_equal(mu2, mu)
    np.testing.assert_array_equal(sigma2, sigma)
    other = dict(PROTO, data_seed=1)
    mu3, _, _, hit3 = cached_reference_stats(str(tmp_path), other, compute(2.0))
    assert not hit3 and calls == [1.0, 2.0] and not np.allclose(mu3, mu)
    # atomic writes leave no temporary files behind
    assert sorted(os.listdir(tmp_path)) == sorted([os.path.basename(path),
                                                   os.path.basename(stats_cache_path(str(tmp_path), other))])


def test_load_stats_refuses_other_protocol(tmp_path):
    path = str(tmp_path / "s.npz")
    save_stats(path, np.zeros(3), np.eye(3), 4, PROTO)
    mu, sigma, n = load_stats(path, PROTO)
    assert n == 4 and mu.dtype == np.float64 and sigma.shape == (3, 3)
    with pytest.raises(ValueError, match="another protocol"):
        load_stats(path, dict(PROTO, resolution=128))
