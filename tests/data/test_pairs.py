"""Pairs: determinism per (seed, epoch, index), fixed pair files, errors, collation."""
from __future__ import annotations

import json

import pytest
import torch

from hogan.data import FrameDataset, PairDataset, collate_pairs, load_pairs, make_test_pairs, save_pairs
from hogan.data.pairs import ids_to_pairs, pairs_to_ids


class TinyFrames(FrameDataset):
    """In-memory frames with contract samples; sequence sizes given per sequence."""

    name = "tiny"

    def __init__(self, sizes):
        super().__init__()
        for s, n in sizes.items():
            self._frames += [(s, f"{k:04d}") for k in range(n)]
        self._finalise_index()

    def __getitem__(self, index):
        i = self._check_index(index)
        seq, frame = self._frames[i]
        return {
            "image": torch.full((3, 8, 8), (i % 7) / 7.0), "K": torch.tensor([[50.0, 0, 4], [0, 50.0, 4], [0, 0, 1]]),
            "hand_pose": torch.zeros(48), "hand_betas": torch.zeros(10), "hand_trans": torch.zeros(3),
            "obj_rot": torch.eye(3), "obj_trans": torch.tensor([0.0, 0.0, 0.5]), "obj_name": "box",
            "seq": seq, "frame": frame, "hand_side": "right",
        }


@pytest.fixture()
def base():
    return TinyFrames({"A": 5, "B": 3, "C": 1, "D": 4})


def _all(pairs_ds):
    return [pairs_ds.pair_indices(k) for k in range(len(pairs_ds))]


def test_random_pairs_are_within_a_sequence_and_distinct(base):
    ds = PairDataset(base, seed=3, repeats=4)
    assert ds.skipped_sequences == 1  # C has one frame
    assert len(ds) == 3 * 4
    ids = base.frame_ids()
    for epoch in range(3):
        ds.set_epoch(epoch)
        for k, (i, j) in enumerate(_all(ds)):
            assert i != j and ids[i][0] == ids[j][0] == ["A", "B", "D"][k % 3]
    item = ds[0]
    assert set(item) == {"src", "tgt"} and item["src"]["seq"] == item["tgt"]["seq"]


def test_random_pairs_are_deterministic(base):
    a, b = PairDataset(base, seed=7, repeats=10), PairDataset(base, seed=7, repeats=10)
    a.set_epoch(2)
    b.set_epoch(2)
    assert _all(a) == _all(b)  # same seed + epoch: same pairs (DDP ranks, resumed runs)
    b.set_epoch(3)
    assert _all(a) != _all(b)  # another epoch: other pairs
    c = PairDataset(base, seed=8, repeats=10)
    c.set_epoch(2)
    assert _all(a) != _all(c)
    # Random access order does not matter.
    assert [a.pair_indices(k) for k in reversed(range(len(a)))] == _all(a)[::-1]


def test_fixed_pairs_round_trip(base, tmp_path):
    pairs = make_test_pairs(base, 10, seed=1)
    assert pairs == make_test_pairs(base, 10, seed=1) and pairs != make_test_pairs(base, 10, seed=2)
    assert len(set(pairs)) == 10
    ids = base.frame_ids()
    assert all(i != j and ids[i][0] == ids[j][0] for i, j in pairs)
    path = tmp_path / "pairs" / "test_pairs.json"
    save_pairs(str(path), pairs, meta={"dataset": "tiny", "seed": 1}, base=base)
    doc = json.loads(path.read_text())
    assert doc["format"] == "hogan-pairs" and doc["version"] == 1
    assert doc["pairs"][0] == [list(ids[pairs[0][0]]), list(ids[pairs[0][1]])]
    loaded, meta = load_pairs(str(path))
    assert meta == {"dataset": "tiny", "seed": 1}
    assert loaded == pairs_to_ids(base, pairs) and ids_to_pairs(base, loaded) == pairs
    fixed = PairDataset(base, mode="fixed", pairs=loaded)
    assert _all(fixed) == pairs
    fixed.set_epoch(5)
    assert _all(fixed) == pairs
    assert _all(PairDataset(base, mode="fixed", pairs=pairs)) == pairs
    # Identifiers survive a change of the index (another sequence in front).
    shifted = TinyFrames({"0": 2, "A": 5, "B": 3, "C": 1, "D": 4})
    again = PairDataset(shifted, mode="fixed", pairs=loaded)
    assert [(shifted.frame_ids()[i], shifted.frame_ids()[j]) for i, j in _all(again)] == loaded


def test_make_test_pairs_covers_sequences_and_capacity(base):
    pairs = make_test_pairs(base, 6, seed=0)
    seqs = {base.frame_ids()[i][0] for i, _ in pairs}
    assert seqs == {"A", "B", "D"}  # round-robin over eligible sequences
    everything = make_test_pairs(base, 20 + 6 + 12, seed=0)
    assert len(set(everything)) == 38
    with pytest.raises(ValueError, match="only 38"):
        make_test_pairs(base, 39, seed=0)


def test_fixed_pair_errors(base, tmp_path):
    with pytest.raises(ValueError, match="different sequences"):
        PairDataset(base, mode="fixed", pairs=[(0, 5)])
    with pytest.raises(ValueError, match="same frame"):
        PairDataset(base, mode="fixed", pairs=[(1, 1)])
    with pytest.raises(KeyError, match="Z"):
        PairDataset(base, mode="fixed", pairs=[(("Z", "0000"), ("Z", "0001"))])
    with pytest.raises(ValueError, match="needs pairs"):
        PairDataset(base, mode="fixed")
    with pytest.raises(ValueError, match="mode"):
        PairDataset(base, mode="shuffled")
    with pytest.raises(ValueError, match="two or more frames"):
        PairDataset(TinyFrames({"A": 1}))
    with pytest.raises(ValueError, match="epoch"):
        PairDataset(base).set_epoch(-1)
    with pytest.raises(ValueError, match="base="):
        save_pairs(str(tmp_path / "p.json"), [(0, 1)])
    (tmp_path / "bad.json").write_text(json.dumps({"pairs": []}))
    with pytest.raises(ValueError, match="not a HOGAN pair file"):
        load_pairs(str(tmp_path / "bad.json"))
    (tmp_path / "v9.json").write_text(json.dumps({"format": "hogan-pairs", "version": 9, "pairs": []}))
    with pytest.raises(ValueError, match="version"):
        load_pairs(str(tmp_path / "v9.json"))


def test_collate_pairs(base):
    ds = PairDataset(base, seed=0)
    batch = collate_pairs([ds[k] for k in range(len(ds))])
    assert batch["src"]["image"].shape == (3, 3, 8, 8) and batch["tgt"]["obj_trans"].shape == (3, 3)
    assert batch["src"]["seq"] == batch["tgt"]["seq"] == ["A", "B", "D"]
    loader = torch.utils.data.DataLoader(ds, batch_size=2, collate_fn=collate_pairs)
    first = next(iter(loader))
    assert first["src"]["image"].shape[0] == 2
    with pytest.raises(ValueError, match="'src' and 'tgt'"):
        collate_pairs([{"src": ds[0]["src"]}])
