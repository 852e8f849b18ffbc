"""hogan.metrics.evaluate: pair choice, protocol, the loop with a stand-in generator, images, metrics.json."""
import json
import math
import os
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from PIL import Image

from hogan.data.pairs import make_test_pairs, save_pairs
from hogan.metrics.evaluate import IMAGE_KINDS, choose_pairs, evaluate, make_protocol, summary_lines

H = W = 16
D, E = 0.1, 0.02  # error inside / outside the foreground square, in [0, 1] units


class _Frames:
    """Stand-in frame dataset: 2 sequences x 4 frames of random [-1, 1] images in (-0.8, 0.6)."""

    def __init__(self, pairs_path=None):
        self.ids = [(f"S{s}", f"{f:04d}") for s in range(2) for f in range(4)]
        g = torch.Generator().manual_seed(0)
        self.images = torch.rand(len(self.ids), 3, H, W, generator=g) * 1.4 - 0.8
        self.test_pairs_path = pairs_path

    def __len__(self):
        return len(self.ids)

    def __getitem__(self, i):
        seq, frame = self.ids[i]
        return {"image": self.images[i], "seq": seq, "frame": frame}

    def frame_ids(self):
        return list(self.ids)

    def index_of(self, seq, frame):
        return self.ids.index((seq, frame))

    def sequence_index(self):
        out = {}
        for i, (seq, _) in enumerate(self.ids):
            out.setdefault(seq, []).append(i)
        return out


def _mask(b):
    m = torch.zeros(b, 1, H, W)
    m[:, :, 4:12, 2:10] = 1  # 64 of 256 pixels
    return m


def _generate(batch):
    """Target + D inside the square (hand, seen in the source), + E outside ([0, 1] units)."""
    target = batch["tgt"]["image"]
    fg = _mask(target.shape[0])
    image = target + 2 * (D * fg + E * (1 - fg))
    zero = torch.zeros_like(fg)
    maps = SimpleNamespace(mask_fg_tgt=fg, mask_hand_tgt=fg, mask_obj_tgt=zero, mask_fg_src=zero,
                           tgt_visible=fg, coarse_tgt=batch["src"]["image"])
    return {"image": image, "maps": maps}


def _run(tmp_path, pairs, **kwargs):
    base = _Frames()
    protocol = make_protocol("fake", "test", H, len(pairs), "drawn-seed0", 0)
    return evaluate(_generate, base, pairs, str(tmp_path), protocol=protocol, method="stand-in",
                    progress=False, **kwargs), base


def test_choose_pairs_fixed_drawn_and_truncated(tmp_path):
    base = _Frames()
    fixed = [(0, 1), (5, 4), (2, 3)]
    path = str(tmp_path / "pairs.json")
    save_pairs(path, fixed, base=base)
    base.test_pairs_path = path
    assert choose_pairs(base, seed=0) == (fixed, "fixed")
    assert choose_pairs(base, seed=0, num_pairs=2) == (fixed[:2], "fixed")
    # a given seed (use_fixed=False) draws instead; so does a dataset without a pair file
    drawn, label = choose_pairs(base, seed=3, num_pairs=5, use_fixed=False)
    assert label == "drawn-seed3" and drawn == make_test_pairs(base, 5, seed=3)
    base.test_pairs_path = str(tmp_path / "missing.json")
    assert choose_pairs(base, seed=None, num_pairs=4) == (make_test_pairs(base, 4, seed=0), "drawn-seedNone")
    # a count that is not positive is refused (-1 would silently drop the last pair by slicing)
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match=rf"num_pairs must be a positive int .*got {bad!r}"):
            choose_pairs(_Frames(path), seed=0, num_pairs=bad)
    empty = str(tmp_path / "empty.json")
    save_pairs(empty, [], base=base)
    with pytest.raises(ValueError, match="no test pairs"):
        choose_pairs(_Frames(empty), seed=0)


def test_protocol():
    p = make_protocol("synthetic", "test", 128, 200, "fixed", 0)
    assert p == {"name": "synthetic-test-128px-200pairs-fixed", "dataset": "synthetic", "split": "test",
                 "resolution": 128, "num_images": 200, "pairs": "fixed", "seed": 0}


def test_evaluate_values_and_metrics_json(tmp_path):
    pairs = [(0, 1), (1, 2), (4, 7), (6, 5), (3, 0)]
    result, _ = _run(tmp_path, pairs, batch_size=2, write_images=False, checkpoint="some/model.pt",
                     data_config={"name": "fake", "image_size": H})
    with open(tmp_path / "metrics.json") as f:
        written = json.load(f)
    assert written == json.loads(json.dumps(result))
    assert list(written) == ["method", "protocol", "protocol_details", "checkpoint", "num_pairs", "metrics",
                             "regions", "period2_energy", "period2_energy_target", "period2_mse_error",
                             "unavailable", "versions", "data"]
    assert written["method"] == "stand-in" and written["num_pairs"] == 5
    assert written["protocol"] == "fake-test-16px-5pairs-drawn-seed0"
    assert written["protocol_details"]["num_images"] == 5
    assert written["checkpoint"] == os.path.abspath("some/model.pt")
    assert written["data"] == {"name": "fake", "image_size": H}
    assert not os.path.exists(tmp_path / "images")
    frac = 64 / 256
    m = written["metrics"]
    assert m["l1"] == pytest.approx(frac * D + (1 - frac) * E, abs=1e-6)
    assert m["psnr"] == pytest.approx(-10 * math.log10(frac * D * D + (1 - frac) * E * E), abs=1e-4)
    assert m["psnr_fg"] == pytest.approx(-10 * math.log10(D * D), abs=1e-4)
    r = written["regions"]
    assert r["fg_visible"]["l1"] == pytest.approx(D, abs=1e-6) and r["fg_visible"]["fraction"] == frac
    assert r["known_bg"]["l1"] == pytest.approx(E, abs=1e-6)
    assert r["hand_unseen"]["pixels"] == 0 and r["hand_unseen"]["psnr"] is None
    # a constant offset per region has no period-2 energy of its own beyond the square's edges
    assert 0 <= written["period2_mse_error"] < 1e-4
    assert set(written["unavailable"]) <= {"lpips", "fid"}
    lines = summary_lines(result)
    assert lines[0].startswith("[hogan] stand-in on fake-test-16px-5pairs-drawn-seed0: psnr=")
    assert "fg_visible" in lines[1] and "25.0%" in lines[1]


def test_evaluate_writes_the_images(tmp_path):
    pairs = [(0, 1), (6, 5), (3, 2)]
    result, base = _run(tmp_path, pairs, batch_size=2)
    names = sorted(os.listdir(tmp_path / "images"))
    stems = ["0000_S0_0000_0001", "0001_S1_0002_0001", "0002_S0_0003_0002"]
    assert names == sorted(f"{s}_{k}.png" for s in stems for k in IMAGE_KINDS)
    # generated image of pair 1: round-half-up of the [0, 1] value, 8 bits per channel
    target01 = (base.images[5] + 1) / 2
    gen01 = (target01 + D * _mask(1)[0] + E * (1 - _mask(1)[0])).clamp(0, 1)
    expected = np.floor(gen01.permute(1, 2, 0).numpy().astype(np.float64) * 255 + 0.5)
    got = np.asarray(Image.open(tmp_path / "images" / "0001_S1_0002_0001_generated.png"))
    assert got.shape == (H, W, 3) and np.abs(got.astype(np.float64) - expected).max() <= 1
    mask = np.asarray(Image.open(tmp_path / "images" / "0001_S1_0002_0001_mask.png"))
    assert mask.shape == (H, W) and set(np.unique(mask)) == {0, 255} and (mask == 255).sum() == 64
    source = np.asarray(Image.open(tmp_path / "images" / "0001_S1_0002_0001_source.png"))
    coarse = np.asarray(Image.open(tmp_path / "images" / "0001_S1_0002_0001_coarse.png"))
    assert np.array_equal(source, coarse)  # the stand-in's coarse image is the source


def test_evaluate_checks(tmp_path):
    with pytest.raises(ValueError, match="no test pairs"):
        _run(tmp_path, [])
    with pytest.raises(ValueError, match="batch_size"):
        _run(tmp_path, [(0, 1)], batch_size=0)
    # the protocol's image count must match the pairs evaluated
    with pytest.raises(ValueError, match="num_images=2"):
        evaluate(_generate, _Frames(), [(0, 1)], str(tmp_path), progress=False,
                 protocol=make_protocol("fake", "test", H, 2, "fixed", 0))
