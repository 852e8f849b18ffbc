"""Source/target pairs of frames from one sequence, random (training) or fixed (evaluation).

A *base* dataset is anything with ``__len__``, ``__getitem__(i) -> sample``,
``sequence_index() -> {seq: [indices]}`` and ``index_of(seq, frame) -> int`` /
``frame_ids() -> [(seq, frame)]`` (see :class:`hogan.data.sample.FrameDataset`). Both frames of
a pair come from the same ``seq``, so they share camera, background and object, as in HOGAN.

Random pairs are a pure function of ``(seed, epoch, index)``: call :meth:`PairDataset.set_epoch`
at the start of every epoch (like ``DistributedSampler.set_epoch``), before the DataLoader
iterator is created, so that DDP ranks and resumed runs draw the same pairs. With
``persistent_workers=True`` the workers keep their own copy of the dataset and do not see later
``set_epoch`` calls, so use non-persistent workers with random pairs.

Fixed pairs are saved as JSON with ``(seq, frame)`` identifiers, not indices, so a pair file
stays valid when the dataset index changes (other filters, skipped frames).
"""
from __future__ import annotations

import json
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
import torch

from hogan.data.sample import collate_samples
from hogan.utils.io import atomic_write_bytes

__all__ = [
    "PairDataset",
    "make_test_pairs",
    "save_pairs",
    "load_pairs",
    "pairs_to_ids",
    "ids_to_pairs",
    "collate_pairs",
    "PAIRS_FORMAT",
]

#: ``format`` tag and version written into pair files.
PAIRS_FORMAT = ("hogan-pairs", 1)

IndexPair = Tuple[int, int]
IdPair = Tuple[Tuple[str, str], Tuple[str, str]]


def _rng(*words: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(w) for w in words]))


def _eligible(base) -> Dict[str, List[int]]:
    groups = base.sequence_index()
    return {k: list(v) for k, v in groups.items() if len(v) >= 2}


def _is_index_pair(p: Any) -> bool:
    return len(p) == 2 and all(isinstance(x, (int, np.integer)) and not isinstance(x, bool) for x in p)


class PairDataset(torch.utils.data.Dataset):
    """Pairs ``{"src": sample, "tgt": sample}`` of two distinct frames of one sequence.

    Args:
        base: the frame dataset (see the module docstring).
        mode: ``"random"``: item ``k`` takes sequence ``k % num_sequences`` and draws two distinct
            frames of it from ``(seed, epoch, k)``; the length is ``num_sequences * repeats``
            (sequences with fewer than two frames are left out and counted in
            ``skipped_sequences``). ``"fixed"``: item ``k`` is ``pairs[k]``.
        pairs: fixed mode only: index pairs ``[(i, j), ...]`` into ``base`` or identifier pairs
            ``[((seq, frame), (seq, frame)), ...]`` as returned by :func:`load_pairs`.
        seed: random mode seed.
        repeats: random mode epoch length multiplier (HOGAN used 20 for HO3D, 10 for DexYCB).
        require_hand_pose: refuse a base dataset whose ``has_hand_pose`` is ``False`` (the
            generator needs target hand poses).

    Raises:
        ValueError: bad mode / arguments, no sequence with two frames, or a fixed pair whose two
            frames are equal or come from different sequences.
    """

    def __init__(self, base, mode: str = "random", pairs: Optional[Sequence] = None, seed: int = 0,
                 repeats: int = 1, require_hand_pose: bool = True) -> None:
        if mode not in ("random", "fixed"):
            raise ValueError(f"mode must be 'random' or 'fixed', got {mode!r}")
        if require_hand_pose and not getattr(base, "has_hand_pose", True):
            raise ValueError(
                f"{getattr(base, 'name', type(base).__name__)} has no hand poses (has_hand_pose=False, e.g. the HO3D "
                "evaluation split); pairs need them. Pass require_hand_pose=False to pair it anyway."
            )
        self.base, self.mode, self.seed, self.epoch = base, mode, int(seed), 0
        self.skipped_sequences = 0
        if mode == "random":
            if pairs is not None:
                raise ValueError("pairs is only used with mode='fixed'")
            if not isinstance(repeats, int) or repeats < 1:
                raise ValueError(f"repeats must be a positive int, got {repeats!r}")
            groups = base.sequence_index()
            self._groups = [v for _, v in sorted(_eligible(base).items())]
            self.skipped_sequences = len(groups) - len(self._groups)
            if not self._groups:
                raise ValueError("no sequence has two or more frames; random pairs are impossible")
            self.repeats = repeats
        else:
            if pairs is None:
                raise ValueError("mode='fixed' needs pairs (index pairs or (seq, frame) pairs from load_pairs)")
            self._pairs = self._resolve(pairs)

    def _resolve(self, pairs: Sequence) -> List[IndexPair]:
        out = []
        n = len(self.base)
        ids = self.base.frame_ids()
        for k, p in enumerate(pairs):
            if _is_index_pair(p):
                i, j = int(p[0]), int(p[1])
                if not (0 <= i < n and 0 <= j < n):
                    raise ValueError(f"pair {k}: indices {(i, j)} out of range for {n} frames")
            else:
                (s1, f1), (s2, f2) = p
                i, j = self.base.index_of(str(s1), str(f1)), self.base.index_of(str(s2), str(f2))
            if i == j:
                raise ValueError(f"pair {k}: source and target are the same frame ({i})")
            if ids[i][0] != ids[j][0]:
                raise ValueError(f"pair {k}: frames {ids[i]} and {ids[j]} come from different sequences")
            out.append((i, j))
        if not out:
            raise ValueError("the fixed pair list is empty")
        return out

    def set_epoch(self, epoch: int) -> None:
        """Select the random pairs of ``epoch`` (a non-negative int)."""
        if not isinstance(epoch, (int, np.integer)) or epoch < 0:
            raise ValueError(f"epoch must be a non-negative int, got {epoch!r}")
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self._groups) * self.repeats if self.mode == "random" else len(self._pairs)

    def pair_indices(self, index: int) -> IndexPair:
        """The base indices ``(src, tgt)`` of item ``index`` (for the current epoch)."""
        n = len(self)
        if not 0 <= int(index) < n:
            raise IndexError(f"pair index {index} out of range for {n} pairs")
        if self.mode == "fixed":
            return self._pairs[int(index)]
        group = self._groups[int(index) % len(self._groups)]
        a, b = _rng(self.seed, self.epoch, int(index)).choice(len(group), size=2, replace=False)
        return group[int(a)], group[int(b)]

    def __getitem__(self, index: int) -> Dict[str, Dict[str, Any]]:
        """``{"src": sample, "tgt": sample}`` for item ``index``."""
        i, j = self.pair_indices(index)
        return {"src": self.base[i], "tgt": self.base[j]}


def collate_pairs(items: Sequence[Mapping[str, Mapping[str, Any]]]) -> Dict[str, Dict[str, Any]]:
    """Batch pair items: ``{"src": collate_samples(srcs), "tgt": collate_samples(tgts)}``."""
    if len(items) == 0:
        raise ValueError("collate_pairs needs at least one item")
    for k, it in enumerate(items):
        if set(it) != {"src", "tgt"}:
            raise ValueError(f"item {k} must have exactly the keys 'src' and 'tgt', got {sorted(it)}")
    return {"src": collate_samples([it["src"] for it in items]), "tgt": collate_samples([it["tgt"] for it in items])}


def make_test_pairs(base, num_pairs: int, seed: int = 0) -> List[IndexPair]:
    """A reproducible list of distinct ``(src, tgt)`` index pairs within sequences.

    Sequences (with two or more frames) are visited round-robin in a seeded random order, so
    pairs spread evenly over sequences; in each, two distinct frames are drawn, avoiding pairs
    already taken.

    Args:
        base: the frame dataset.
        num_pairs: how many pairs (positive); at most the number of ordered pairs available.
        seed: the random seed; the result depends only on it and on the base's frame list.

    Raises:
        ValueError: ``num_pairs`` not positive or larger than the number of possible pairs.
    """
    if not isinstance(num_pairs, int) or num_pairs < 1:
        raise ValueError(f"num_pairs must be a positive int, got {num_pairs!r}")
    groups = [v for _, v in sorted(_eligible(base).items())]
    capacity = sum(len(g) * (len(g) - 1) for g in groups)
    if num_pairs > capacity:
        raise ValueError(f"asked for {num_pairs} pairs but only {capacity} distinct within-sequence pairs exist")
    rng = _rng(seed, 0x5EED)
    order = [int(k) for k in rng.permutation(len(groups))]
    used = set()
    per_group_used = [0] * len(groups)
    out: List[IndexPair] = []
    turn = 0
    while len(out) < num_pairs:
        g = order[turn % len(order)]
        turn += 1
        frames = groups[g]
        if per_group_used[g] >= len(frames) * (len(frames) - 1):
            continue
        while True:
            a, b = rng.choice(len(frames), size=2, replace=False)
            pair = (frames[int(a)], frames[int(b)])
            if pair not in used:
                break
        used.add(pair)
        per_group_used[g] += 1
        out.append(pair)
    return out


def pairs_to_ids(base, pairs: Sequence[IndexPair]) -> List[IdPair]:
    """Index pairs -> ``((seq, frame), (seq, frame))`` pairs using ``base.frame_ids()``."""
    ids = base.frame_ids()
    return [(tuple(ids[int(i)]), tuple(ids[int(j)])) for i, j in pairs]


def ids_to_pairs(base, id_pairs: Sequence[IdPair]) -> List[IndexPair]:
    """``((seq, frame), (seq, frame))`` pairs -> index pairs of ``base`` (KeyError if a frame is absent)."""
    return [(base.index_of(s1, f1), base.index_of(s2, f2)) for (s1, f1), (s2, f2) in id_pairs]


def save_pairs(path: str, pairs: Sequence, meta: Optional[Mapping[str, Any]] = None, base=None) -> None:
    """Write a pair list as JSON (atomically), with ``(seq, frame)`` identifiers.

    Args:
        path: output file.
        pairs: identifier pairs ``((seq, frame), (seq, frame))``, or index pairs together with
            ``base`` (converted with :func:`pairs_to_ids`).
        meta: JSON-serialisable description (dataset, split, seed, ...), stored as is.
        base: the dataset the index pairs refer to.

    File format: ``{"format": "hogan-pairs", "version": 1, "meta": {...},
    "pairs": [[[seq, frame], [seq, frame]], ...]}``.
    """
    pairs = list(pairs)
    if pairs and _is_index_pair(pairs[0]):
        if base is None:
            raise ValueError("index pairs need base= to be converted to (seq, frame) identifiers")
        pairs = pairs_to_ids(base, pairs)
    rows = []
    for k, p in enumerate(pairs):
        try:
            (s1, f1), (s2, f2) = p
        except (TypeError, ValueError) as e:
            raise ValueError(f"pair {k} is not ((seq, frame), (seq, frame)): {p!r}") from e
        rows.append([[str(s1), str(f1)], [str(s2), str(f2)]])
    doc = {"format": PAIRS_FORMAT[0], "version": PAIRS_FORMAT[1], "meta": dict(meta or {}), "pairs": rows}
    atomic_write_bytes(path, (json.dumps(doc, indent=1) + "\n").encode("utf-8"))


def load_pairs(path: str) -> Tuple[List[IdPair], Dict[str, Any]]:
    """Read a file written by :func:`save_pairs`.

    Returns:
        ``(pairs, meta)``: ``[((seq, frame), (seq, frame)), ...]`` (strings) and the meta dict.

    Raises:
        ValueError: not a pair file of a supported version, or malformed rows.
    """
    with open(path, "r", encoding="utf-8") as f:
        doc = json.load(f)
    if not isinstance(doc, dict) or doc.get("format") != PAIRS_FORMAT[0]:
        raise ValueError(f"{path}: not a HOGAN pair file (missing format={PAIRS_FORMAT[0]!r})")
    if doc.get("version") != PAIRS_FORMAT[1]:
        raise ValueError(f"{path}: unsupported pair file version {doc.get('version')!r} (supported: {PAIRS_FORMAT[1]})")
    out = []
    for k, row in enumerate(doc.get("pairs", [])):
        try:
            (s1, f1), (s2, f2) = row
        except (TypeError, ValueError) as e:
            raise ValueError(f"{path}: pair {k} is malformed: {row!r}") from e
        out.append(((str(s1), str(f1)), (str(s2), str(f2))))
    return out, dict(doc.get("meta", {}))
