"""Novel-condition data creation: new annotated hand-object images from an annotated set (HOGAN, Table 6).

::

    python -m hogan.apps.augment --source-set DIR --out DIR2 --per-frame N [--method hogan|classical|coarse|truth]
        [--checkpoint PATH] [--seed S] [--split train] [--sequences T0000,T0001 | --max-sequences 8]
        [--max-view-deg 30] [--max-inhand-deg 15] [--grasp-prob 0.5] [--finger-sigma-deg 4]
        [--max-penetration-mm 10] [--max-gap-mm 10] [--max-outside 0] [--min-hand-area 0.02] [--min-obj-area 0.01]
        [--keypoint-filter off|mediapipe|MODULE:FACTORY] [--keypoint-threshold PX]

**Source.** ``--source-set`` is a synthetic set folder (``info.json`` at its top, e.g. the cache
folder ``SyntheticDataset(split=...).root``, or an augmented set written by this tool) or one of
its split folders (``DIR/train``); ``--split`` picks the split, ``--sequences`` /
``--max-sequences`` a subset of its sequences (``--max-frames`` caps the source frames, evenly
spaced, for quick runs). Every selected frame is a source frame, and the selected frames are the
*training poses* new grasps are drawn from.

**Conditions.** For every source frame ``--per-frame`` conditions are drawn
(:class:`hogan.apps.novel_conditions.ConditionSampler`): a donor grasp of the same object from
the training poses (probability ``--grasp-prob``) with perturbed finger angles, an in-hand object
rotation and a view rotated by up to ``--max-view-deg`` about the hand-object centre. The
conditions of a frame depend only on ``--seed``, its ``(seq, frame)`` and the condition settings:
the same seed gives the same conditions for every ``--method`` (the experiment
``benchmarks/augment_hope.py`` needs all four methods on the same conditions).

**Images.** ``hogan``: the generator of ``--checkpoint`` (default the shipped
``assets/hogan_synthetic.pt``; its image size, hand model and objects must be the source's);
``classical`` / ``coarse``: the no-learning images of :data:`hogan.inference.METHODS` (with the
checkpoint's geometry settings when ``--checkpoint`` is given, else settings derived from the
source set: atlas = image side, no seam band, known background from the source, TELEA fills --
those of the shipped model); ``truth``: the ground-truth render of the condition by the synthetic
renderer (:func:`hogan.data.synthetic.render.render_frames`) with the sequence's own skin texture
(``skin.png``), background and object texture -- only possible because the data is synthetic: a
real source set (HO-3D, DexYCB) has no image of a new condition, and this tool refuses a folder
that is not a synthetic set.

**Drops** (:mod:`hogan.apps.novel_conditions`, in this order): ``out_of_frame``, ``penetration``,
``no_contact`` (pose only), ``hand_too_small``, ``object_too_small`` (the target's visible masks of
the generator inputs), ``keypoints`` (optional, the generated image). The first five do not
depend on the method, so every method keeps the same conditions; the keypoint filter does.

**Output** (``--out``, which must not exist; written to a temporary folder and renamed when
complete): the synthetic set's own HO3D-style layout, so ``SyntheticDataset(root=DIR2,
split=...)`` reads it::

    DIR2/info.json                   the source's info (config, objects, hand model) with the kept
                                     sequences, a new digest and an "augment" section (settings)
    DIR2/<split>/<SEQ>/rgb/<FID>.png the image of the condition (8-bit RGB)
    DIR2/<split>/<SEQ>/seg/<FID>.png red = visible hand, green = visible object of the target pose
    DIR2/<split>/<SEQ>/meta/<FID>.pkl the target annotations as in the source (plain dict: float32
                                     arrays handPose (48), handBeta (10), handTrans (3), objRot (3,
                                     axis-angle), objTrans (3), camMat (3x3), handJoints3D (21x3),
                                     objCorners3D (8x3); strings objName, srcSeq, srcFrame, method;
                                     int condition)
    DIR2/<split>/<SEQ>/skin.png, background.png   copied from the source sequence
    DIR2/test_pairs.json             within-sequence pairs of the written frames (when possible)
    DIR2/conditions.json             every condition drawn: its source frame, pose, angles,
                                     measurements, status (kept, or the drop reason) and output id
    DIR2/summary.json                counts kept / dropped per reason, settings, timing
    DIR2/contact_sheet.png           source | generated, one kept condition per row

A written sequence keeps its source sequence's name (the same identity, background and camera
intrinsics); its frames are the kept conditions of that sequence's frames, numbered from 0000.
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import pickle
import shutil
import sys
import tempfile
import time
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
import torch
from tqdm import tqdm

from hogan.apps.novel_conditions import (REASONS, CheckSettings, ConditionSampler, ConditionSettings, GeometryChecks,
                                         KeypointCheck, area_reason, describe, keypoint_module_available,
                                         load_keypoint_check, mask_areas)
from hogan.utils.errors import DataError, MissingFileError

__all__ = ["AUGMENT_METHODS", "resolve_source", "TruthRenderer", "target_sample", "augment", "main"]

#: What ``--method`` accepts.
AUGMENT_METHODS = ("hogan", "classical", "coarse", "truth")


# ----------------------------------------------------------------------------------------------
# source and model

def resolve_source(path: str, split: Optional[str]) -> Tuple[str, str]:
    """``(set root, split)`` of ``--source-set path`` (a set folder, or its ``train`` / ``test`` folder).

    Raises:
        MissingFileError: ``path`` does not exist.
        DataError: ``path`` is not a synthetic set (no ``info.json`` in it or, for a split folder,
            in its parent) -- e.g. real data, for which this tool cannot write a set and no ground
            truth of new conditions exists -- or ``--split`` contradicts the split folder given.
    """
    path = os.path.abspath(path)
    if not os.path.exists(path):
        raise MissingFileError(f"--source-set {path}: no such folder")
    if os.path.isfile(os.path.join(path, "info.json")):
        return path, split or "train"
    parent, name = os.path.split(path)
    if name in ("train", "test") and os.path.isfile(os.path.join(parent, "info.json")):
        if split is not None and split != name:
            raise DataError(f"--source-set {path} is the {name!r} split folder but --split is {split!r}")
        return parent, name
    raise DataError(f"--source-set {path} is not a synthetic set folder (no info.json there or in its parent). This "
                    "tool reads sets written by hogan.data.synthetic (or by itself); for real data (HO-3D, DexYCB) "
                    "there is no ground truth of new conditions (--method truth) and no writer for their layouts")


def _derived_config(ds) -> Dict[str, Any]:
    """The experiment config of the no-learning methods without ``--checkpoint`` (module docs)."""
    s = int(ds.image_size)
    return {"data": {"name": "synthetic", "args": {"root": ds.root}, "image_size": s, "atlas_size": s,
                     "obj_max_faces": int(ds.info["config"].get("obj_max_faces", 2000)), "bg_dilate": 1,
                     "bg_known": "source", "hole_fill": "telea", "hand_fill": "telea"}}


def _check_model_fits(model, ds, checkpoint: str) -> None:
    """The checkpoint's training data must match the source set (image side, hand, objects)."""
    from hogan.objects.procedural import list_procedural_objects

    data = model.config.data
    if int(data.image_size) != int(ds.image_size):
        raise DataError(f"--checkpoint {checkpoint} was trained at {data.image_size}px but --source-set {ds.root} has "
                        f"{ds.image_size}px images; use a source set of the model's size (or another checkpoint)")
    if data.name != "synthetic":
        raise DataError(f"--checkpoint {checkpoint} was trained on {data.name!r}, not the synthetic set")
    if data.args.get("root") is None:
        trained = list(data.objects) or list(data.args.get("objects") or []) or list_procedural_objects()
        if list(trained) != list(ds.info["objects"]):
            raise DataError(f"--checkpoint {checkpoint} was trained with the objects {trained}, --source-set {ds.root} "
                            f"has {ds.info['objects']} (the surface atlas layout would differ)")
        hand = data.args.get("hand_model", data.hand_model)
        if hand != ds.info.get("hand_model"):
            raise DataError(f"--checkpoint {checkpoint} uses the hand model {hand!r}, --source-set {ds.root} "
                            f"{ds.info.get('hand_model')!r}")


def _build_model(method: str, checkpoint: Optional[str], ds, device: str):
    """The :class:`~hogan.inference.HOGANInference` of ``method`` (truth: the pipeline for its masks)."""
    from hogan.apps.common import load_inference
    from hogan.inference import DEFAULT_CHECKPOINT, HOGANInference

    if method == "hogan":
        checkpoint = checkpoint or DEFAULT_CHECKPOINT
        if not os.path.isfile(checkpoint):
            raise MissingFileError(f"--checkpoint {checkpoint}: no such file (method 'hogan' needs a model)")
        model = load_inference(checkpoint, device=device, base=ds)
        _check_model_fits(model, ds, checkpoint)
        return model, checkpoint
    if checkpoint is not None:
        if not os.path.isfile(checkpoint):
            raise MissingFileError(f"--checkpoint {checkpoint}: no such file")
        model = load_inference(checkpoint, device=device, method="coarse", base=ds)
        _check_model_fits(model, ds, checkpoint)
        return model, checkpoint
    return HOGANInference(_derived_config(ds), device=device, base=ds), None


class TruthRenderer:
    """Ground-truth renders of new conditions of a synthetic set's sequences.

    Rebuilds the set's :class:`~hogan.data.synthetic.render.SyntheticContext` from its
    ``info.json`` config and renders with each sequence's ``skin.png`` (the 8-bit copy of the skin
    texture the set was rendered with) and ``background.png``, so a re-render of a source frame's
    own pose matches its ``rgb`` image up to that quantisation (a level or two).

    Raises:
        DataError: the set was made by another generator version (its truth would not match).
    """

    def __init__(self, ds):
        from hogan.data.synthetic.config import GENERATOR_VERSION, SyntheticConfig
        from hogan.data.synthetic.render import SyntheticContext

        info = ds.info
        if info.get("generator_version") != GENERATOR_VERSION:
            raise DataError(f"--method truth: {ds.root} was generated by synthetic generator version "
                            f"{info.get('generator_version')}, this code renders version {GENERATOR_VERSION}; its "
                            f"ground truth cannot be reproduced (regenerate the set)")
        names = {f.name for f in dataclasses.fields(SyntheticConfig)}
        self.cfg = SyntheticConfig(**{k: v for k, v in info["config"].items() if k in names})
        self.ctx = SyntheticContext(self.cfg)
        self.root, self.split = ds.root, ds.split
        self._identity: Dict[str, Tuple[torch.Tensor, np.ndarray]] = {}

    def _textures(self, seq: str, obj_name: str):
        from hogan.data.sample import read_image_file
        from hogan.data.synthetic.render import atlas_image

        if seq not in self._identity:
            folder = os.path.join(self.root, self.split, seq)
            skin = read_image_file(os.path.join(folder, "skin.png"), "synthetic skin texture").astype(np.float32) / 255
            bg = read_image_file(os.path.join(folder, "background.png"), "synthetic background").astype(np.float32) / 255
            self._identity[seq] = (atlas_image(self.ctx, skin, obj_name), bg)
        return self._identity[seq]

    def render(self, seq: str, obj_name: str, betas: torch.Tensor, K: np.ndarray,
               poses: Sequence[Mapping[str, np.ndarray]]) -> torch.Tensor:
        """Images ``(n, 3, S, S)`` float32 in ``[-1, 1]`` of poses (``hand_pose``, ``hand_trans``,
        ``obj_rot (3, 3)``, ``obj_trans``; camera frame) of sequence ``seq``'s identity."""
        from hogan.data.synthetic.render import render_frames

        atlas, bg = self._textures(seq, obj_name)
        frames = [{k: np.asarray(p[k], np.float64) for k in ("hand_pose", "hand_trans", "obj_rot", "obj_trans")}
                  for p in poses]
        img, _, _ = render_frames(self.ctx, self.cfg, obj_name, betas.float(), atlas, bg, np.asarray(K, np.float64), frames)
        return img * 2 - 1


def target_sample(src: Mapping[str, Any], cond: Mapping[str, Any], frame: str) -> Dict[str, Any]:
    """The target sample (:mod:`hogan.data.sample` contract, required keys) of a condition of ``src``.

    Same hand shape, object, ``K``, sequence and side as ``src``; the pose of ``cond``
    (float64 numpy, see :mod:`hogan.apps.novel_conditions`) as float32 tensors; ``image`` zeros
    (the generator never reads the target image).
    """
    f32 = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float32)  # noqa: E731
    return {"image": torch.zeros_like(src["image"]), "K": src["K"].clone(), "hand_pose": f32(cond["hand_pose"]),
            "hand_betas": src["hand_betas"].clone(), "hand_trans": f32(cond["hand_trans"]),
            "obj_rot": f32(cond["obj_rot"]), "obj_trans": f32(cond["obj_trans"]), "obj_name": src["obj_name"],
            "seq": src["seq"], "frame": frame, "hand_side": src["hand_side"]}


def _select(ds, sequences: Optional[Sequence[str]], max_sequences: Optional[int], max_frames: Optional[int]) -> List[int]:
    """Dataset indices of the selected source frames (module docs)."""
    groups = ds.sequence_index()
    order = [s for s in ds.info["splits"][ds.split] if s in groups]
    if sequences:
        unknown = [s for s in sequences if s not in groups]
        if unknown:
            raise ValueError(f"--sequences {unknown} are not in the {ds.split!r} split of {ds.root}; it has {order}")
        order = [s for s in order if s in set(sequences)]
    if max_sequences is not None:
        if max_sequences < 1:
            raise ValueError(f"--max-sequences must be >= 1, got {max_sequences}")
        order = order[:max_sequences]
    idx = [i for s in order for i in groups[s]]
    if not idx:
        raise DataError(f"--source-set {ds.root}: the {ds.split!r} split has no frames")
    if max_frames is not None:
        if max_frames < 1:
            raise ValueError(f"--max-frames must be >= 1, got {max_frames}")
        if max_frames < len(idx):
            idx = [idx[int(k)] for k in np.linspace(0, len(idx) - 1, max_frames).round().astype(int)]
    return idx


def _box_corners(verts: torch.Tensor) -> np.ndarray:
    """The 8 corners ``(8, 3)`` float64 of the model-frame bounding box (as the synthetic set stores)."""
    v = verts.double().cpu().numpy()
    lo, hi = v.min(0), v.max(0)
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def _digest(payload: Mapping[str, Any]) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:12]


# ----------------------------------------------------------------------------------------------
# the run

def augment(source: str, out: str, per_frame: int, method: str = "hogan", checkpoint: Optional[str] = None,
            seed: int = 0, split: Optional[str] = None, sequences: Optional[Sequence[str]] = None,
            max_sequences: Optional[int] = None, max_frames: Optional[int] = None,
            conditions: ConditionSettings = ConditionSettings(), checks: CheckSettings = CheckSettings(),
            penetration_relative: bool = False, keypoint_check: Optional[KeypointCheck] = None,
            batch_size: int = 8, device: str = "cpu", sheet_rows: int = 12, progress: bool = True) -> Dict[str, Any]:
    """Create the novel-condition set ``out`` from ``source`` (see the module docs); returns the summary.

    Args:
        source: ``--source-set``; ``split``, ``sequences``, ``max_sequences``, ``max_frames``: the selection.
        out: the output folder (must not exist).
        per_frame: conditions drawn per source frame (>= 1).
        method: one of :data:`AUGMENT_METHODS`; ``checkpoint``: the model file (see the module docs).
        seed: the condition seed.
        conditions, checks: :class:`ConditionSettings`, :class:`CheckSettings`.
        penetration_relative: allow the source frame's own penetration depth on top of
            ``checks.max_penetration``.
        keypoint_check: the optional keypoint step (:class:`KeypointCheck`), None for none.
        batch_size: conditions per generator call; ``device``: where the generator runs.
        sheet_rows: rows of the contact sheet (0: none).

    Returns:
        The summary dict also written to ``out/summary.json``: ``conditions``, ``kept``,
        ``dropped`` ``{reason: count}`` (the first failing check of each condition), ``failed``
        ``{reason: count}`` (how many fail each check, not exclusive: the pose checks over all
        conditions, the area and keypoint checks over those that pass the pose checks, since only
        those get images), ``source``, ``split``, ``sequences``, ``source_frames``, ``method``,
        ``seed``, the settings, ``truth_available`` (True: the source is a synthetic set, so the
        ground truth of a new condition can be rendered), ``keypoint_filter``, ``keypoint_module``,
        ``seconds``, ``out``.

    Raises:
        ValueError / DataError / MissingFileError naming the argument or file.
    """
    from hogan.data import collate_pairs
    from hogan.data.factory import build_assets
    from hogan.data.pairs import make_test_pairs, save_pairs
    from hogan.data.synthetic import SyntheticDataset
    from hogan.utils.image import write_png
    from hogan.utils.io import atomic_write_bytes, default_dir_mode

    t_start = time.time()
    if method not in AUGMENT_METHODS:
        raise ValueError(f"--method must be one of {AUGMENT_METHODS}, got {method!r}")
    if not isinstance(per_frame, int) or per_frame < 1:
        raise ValueError(f"--per-frame must be a positive integer, got {per_frame!r}")
    if batch_size < 1:
        raise ValueError(f"--batch-size must be >= 1, got {batch_size}")
    if sheet_rows < 0:
        raise ValueError(f"--sheet-rows must be >= 0, got {sheet_rows}")
    root, split = resolve_source(source, split)
    out = os.path.abspath(out)
    if os.path.exists(out):
        raise FileExistsError(f"--out {out} already exists; remove it or choose another folder")
    if out == root or out.startswith(root + os.sep):
        raise ValueError(f"--out {out} must not be inside --source-set {root}")
    ds = SyntheticDataset(root=root, split=split)
    selected = _select(ds, sequences, max_sequences, max_frames)
    model, checkpoint = _build_model(method, checkpoint, ds, device)
    truth = TruthRenderer(ds) if method == "truth" else None
    hand, objects = build_assets(model.config.data, base=ds)
    hand = hand.eval()
    sources = {i: ds[i] for i in selected}
    sampler = ConditionSampler(hand, objects, [sources[i] for i in selected], conditions)
    geo = GeometryChecks(hand, objects, checks)
    size = (int(ds.image_size), int(ds.image_size))

    # 1. Draw every condition and run the pose checks (method independent).
    records: List[Dict[str, Any]] = []
    todo: List[Tuple[int, Dict[str, Any], Dict[str, Any]]] = []
    failed = {r: 0 for r in REASONS}
    bar = tqdm(selected, desc="conditions", unit="frame", disable=not progress)
    for p, i in enumerate(bar):
        src = sources[i]
        conds = sampler.sample(p, per_frame, seed)
        own = geo.measure([{k: sampler.pool[p][k] for k in ("hand_pose", "hand_trans", "obj_rot", "obj_trans")}],
                          src["hand_betas"], src["obj_name"], src["K"].numpy(), size)[0]
        allowance = own["penetration_mm"] if penetration_relative else 0.0
        for c, m in zip(conds, geo.measure(conds, src["hand_betas"], src["obj_name"], src["K"].numpy(), size)):
            rec = {"id": f"{src['seq']}/{src['frame']}/{c['k']}", "src_seq": src["seq"], "src_frame": src["frame"],
                   **describe(c), **m, "source_penetration_mm": own["penetration_mm"]}
            s = geo.settings
            failed["out_of_frame"] += m["outside"] > s.max_outside
            failed["penetration"] += m["penetration_mm"] > s.max_penetration * 1000 + allowance
            failed["no_contact"] += m["gap_mm"] > s.max_gap * 1000
            rec["status"] = geo.reason(m, allowance) or "pending"
            records.append(rec)
            if rec["status"] == "pending":
                todo.append((i, c, rec))

    # 2. Images, area and keypoint checks, writing.
    parent = os.path.dirname(out)
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=".tmp_augment_", dir=parent)
    try:
        os.chmod(tmp, default_dir_mode())
        counters: Dict[str, int] = {}
        kept: List[Tuple[int, str, str]] = []  # (source index, out seq, out frame)
        bar = tqdm(range(0, len(todo), batch_size), desc=f"images ({method})", unit="batch", disable=not progress)
        for start in bar:
            chunk = todo[start:start + batch_size]
            batch = collate_pairs([{"src": sources[i], "tgt": target_sample(sources[i], c, f"c{c['k']}")}
                                   for i, c, _ in chunk])
            if truth is not None:
                maps = model.pipeline.surface_maps(batch)
                images = torch.zeros(len(chunk), 3, *size)
                for seq in dict.fromkeys(sources[i]["seq"] for i, _, _ in chunk):  # one render call per sequence
                    rows = [b for b, (i, _, _) in enumerate(chunk) if sources[i]["seq"] == seq]
                    s0 = sources[chunk[rows[0]][0]]
                    images[rows] = truth.render(seq, s0["obj_name"], s0["hand_betas"], s0["K"].numpy(),
                                                [chunk[b][1] for b in rows])
            else:
                res = model.generate(batch, method=method)
                maps, images = res["maps"], res["image"].float().cpu()
            mh, mo = maps.mask_hand_tgt.float().cpu(), maps.mask_obj_tgt.float().cpu()
            areas = mask_areas(mh, mo)
            kp_err = None
            if keypoint_check is not None:
                kp_err = np.asarray(keypoint_check(images, batch["tgt"], hand), np.float64).reshape(-1)
            for b, ((i, c, rec), (ah, ao)) in enumerate(zip(chunk, areas)):
                rec["hand_area"], rec["obj_area"] = ah, ao
                failed["hand_too_small"] += ah < checks.min_hand_area
                failed["object_too_small"] += ao < checks.min_obj_area
                reason = area_reason(ah, ao, checks)
                if kp_err is not None:
                    rec["keypoint_error"] = float(kp_err[b])
                    bad_kp = not kp_err[b] <= keypoint_check.threshold
                    failed["keypoints"] += bad_kp
                    if reason is None and bad_kp:
                        reason = "keypoints"
                if reason is not None:
                    rec["status"] = reason
                    continue
                src = sources[i]
                seq = src["seq"]
                fid = f"{counters.get(seq, 0):04d}"
                counters[seq] = counters.get(seq, 0) + 1
                _write_frame(os.path.join(tmp, split, seq), fid, images[b], mh[b, 0], mo[b, 0], src, c, hand,
                             objects[src["obj_name"]].verts, method)
                rec["status"], rec["seq"], rec["frame"] = "kept", seq, fid
                kept.append((i, seq, fid))

        # 3. The set's description, pairs, records, summary, contact sheet.
        seqs = [s for s in ds.info["splits"][split] if s in counters]
        for s in seqs:
            for name in ("skin.png", "background.png"):
                p = os.path.join(root, split, s, name)
                if os.path.isfile(p):
                    shutil.copy2(p, os.path.join(tmp, split, s, name))
        settings = {"per_frame": per_frame, "seed": seed, "method": method, "checkpoint": checkpoint,
                    "condition_settings": dataclasses.asdict(conditions), "check_settings": dataclasses.asdict(checks),
                    "penetration_relative": penetration_relative,
                    "keypoint_filter": getattr(keypoint_check, "name", None) if keypoint_check else None,
                    "keypoint_threshold": getattr(keypoint_check, "threshold", None) if keypoint_check else None,
                    "keypoint_unit": getattr(keypoint_check, "unit", None) if keypoint_check else None}
        info = dict(ds.info)
        info["sequences"] = {s: {"split": split, "object": ds.info["sequences"][s]["object"], "frames": counters[s]}
                             for s in seqs}
        info["splits"] = {"train": [], "test": [], split: seqs}
        info["digest"] = _digest({"source": ds.info.get("digest"), "selection": [ds.frame_ids()[i] for i in selected],
                                  **settings})
        info["augment"] = {"source": root, "source_digest": ds.info.get("digest"), "source_split": split, **settings}
        atomic_write_bytes(os.path.join(tmp, "info.json"), json.dumps(info, indent=1).encode())
        if kept:
            written = SyntheticDataset(root=tmp, split=split)
            capacity = sum(len(v) * (len(v) - 1) for v in written.sequence_index().values())
            if capacity > 0:
                pairs = make_test_pairs(written, min(200, capacity), seed=seed)
                save_pairs(os.path.join(tmp, "test_pairs.json"), pairs, base=written,
                           meta={"dataset": "synthetic-augmented", "digest": info["digest"]})
        dropped = {r: sum(1 for rec in records if rec["status"] == r) for r in REASONS}
        summary = {"out": out, "source": root, "split": split, "sequences": sorted({sources[i]["seq"] for i in selected}),
                   "source_frames": len(selected), "conditions": len(records), "kept": len(kept), "dropped": dropped,
                   "failed": failed, "truth_available": True, **settings,
                   "keypoint_module": "present" if keypoint_module_available() else "absent",
                   "seconds": round(time.time() - t_start, 2)}
        atomic_write_bytes(os.path.join(tmp, "conditions.json"),
                           json.dumps({"format": "hogan-augment-conditions", "version": 1, "conditions": records},
                                      indent=0).encode())
        if sheet_rows and kept:
            from hogan.apps.common import hstack, vstack
            from hogan.data.sample import image_to_tensor, read_image_file

            rows = []
            for k in np.linspace(0, len(kept) - 1, min(sheet_rows, len(kept))).round().astype(int):
                i, s, f = kept[int(k)]
                gen = image_to_tensor(read_image_file(os.path.join(tmp, split, s, "rgb", f + ".png"))[:, :, ::-1])
                rows.append(hstack([sources[i]["image"], gen]))
            write_png(os.path.join(tmp, "contact_sheet.png"), vstack(rows), (-1, 1))
        atomic_write_bytes(os.path.join(tmp, "summary.json"), json.dumps(summary, indent=1).encode())
        os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return summary


def _write_frame(folder: str, fid: str, image: torch.Tensor, mask_hand: torch.Tensor, mask_obj: torch.Tensor,
                 src: Mapping[str, Any], cond: Mapping[str, Any], hand, obj_verts: torch.Tensor, method: str) -> None:
    """Write one kept condition: ``rgb`` (``image (3, H, W)`` in [-1, 1]), ``seg`` (masks ``(H, W)``
    {0, 1}) and the ``meta`` pickle (a plain dict, module docs)."""
    from hogan.data.synthetic.grasp import axis_angle
    from hogan.utils.image import write_png
    from hogan.utils.io import atomic_write_bytes

    for d in ("rgb", "seg", "meta"):
        os.makedirs(os.path.join(folder, d), exist_ok=True)
    write_png(os.path.join(folder, "rgb", fid + ".png"), image, (-1, 1))
    seg = torch.stack([mask_hand, mask_obj, torch.zeros_like(mask_hand)], -1).numpy().astype(np.float32)
    write_png(os.path.join(folder, "seg", fid + ".png"), seg, (0, 1))
    hp = torch.as_tensor(cond["hand_pose"], dtype=torch.float32)[None]
    with torch.no_grad():
        joints = hand(global_orient=hp[:, :3], hand_pose=hp[:, 3:], betas=src["hand_betas"][None].float(),
                      transl=torch.as_tensor(cond["hand_trans"], dtype=torch.float32)[None]).joints[0]
    R, t = np.asarray(cond["obj_rot"], np.float64), np.asarray(cond["obj_trans"], np.float64)
    meta = {"handPose": np.asarray(cond["hand_pose"], np.float32), "handBeta": src["hand_betas"].numpy().astype(np.float32),
            "handTrans": np.asarray(cond["hand_trans"], np.float32), "objRot": axis_angle(R).astype(np.float32),
            "objTrans": t.astype(np.float32), "objName": str(src["obj_name"]),
            "camMat": src["K"].numpy().astype(np.float32), "handJoints3D": joints.double().numpy().astype(np.float32),
            "objCorners3D": (_box_corners(obj_verts) @ R.T + t).astype(np.float32),
            "srcSeq": str(src["seq"]), "srcFrame": str(src["frame"]), "condition": int(cond["k"]), "method": method}
    atomic_write_bytes(os.path.join(folder, "meta", fid + ".pkl"), pickle.dumps(meta, protocol=4))


def format_summary(summary: Mapping[str, Any]) -> str:
    """The summary as printed by the command line (a few lines)."""
    drops = ", ".join(f"{r} {n}" for r, n in summary["dropped"].items() if n) or "none"
    fails = ", ".join(f"{r} {n}" for r, n in summary["failed"].items() if n) or "none"
    kp = summary["keypoint_filter"] or ("off (hogan/metrics/keypoints.py not in this checkout)"
                                        if summary["keypoint_module"] == "absent" else "off")
    return (f"[augment] {summary['conditions']} conditions ({summary['per_frame']} per frame) from "
            f"{summary['source_frames']} source frames of {len(summary['sequences'])} {summary['split']} sequences, "
            f"method {summary['method']}, seed {summary['seed']}\n"
            f"[augment] kept {summary['kept']}, dropped {summary['conditions'] - summary['kept']} ({drops})\n"
            f"[augment] failing each check (not exclusive): {fails}; keypoint filter: {kp}\n"
            f"[augment] wrote {summary['out']} in {summary['seconds']:.1f} s "
            f"(summary.json, conditions.json, contact_sheet.png)")


def main(argv: Optional[Sequence[str]] = None) -> int:
    """CLI: ``python -m hogan.apps.augment --source-set DIR --out DIR2 --per-frame N [...]`` (module docs)."""
    from hogan.inference import DEFAULT_CHECKPOINT

    cd, ck = ConditionSettings(), CheckSettings()
    p = argparse.ArgumentParser(prog="python -m hogan.apps.augment", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--source-set", required=True, help="a synthetic set folder (or its train/test folder)")
    p.add_argument("--out", required=True, help="output folder (must not exist)")
    p.add_argument("--per-frame", type=int, required=True, help="conditions drawn per source frame")
    p.add_argument("--method", default="hogan", choices=AUGMENT_METHODS, help="how images are made (default: %(default)s)")
    p.add_argument("--checkpoint", default=None, help=f"model file (method hogan: default {DEFAULT_CHECKPOINT}; the "
                   "other methods: its geometry settings, default derived from the source set)")
    p.add_argument("--seed", type=int, default=0, help="condition seed: the same seed gives the same conditions")
    p.add_argument("--split", default=None, choices=["train", "test"], help="source split (default train)")
    p.add_argument("--sequences", default=None, help="comma-separated source sequences (default: all of the split)")
    p.add_argument("--max-sequences", type=int, default=None, help="only the first N sequences of the split")
    p.add_argument("--max-frames", type=int, default=None, help="at most N source frames, evenly spaced")
    p.add_argument("--grasp-prob", type=float, default=cd.grasp_prob, help="probability of a donor grasp (%(default)s)")
    p.add_argument("--finger-sigma-deg", type=float, default=cd.finger_sigma_deg, help="finger angle noise (%(default)s)")
    p.add_argument("--max-inhand-deg", type=float, default=cd.max_inhand_deg, help="in-hand rotation (%(default)s)")
    p.add_argument("--max-view-deg", type=float, default=cd.max_view_deg, help="view rotation (%(default)s)")
    p.add_argument("--max-outside", type=float, default=ck.max_outside,
                   help="largest fraction of vertices outside the image (%(default)s)")
    p.add_argument("--max-penetration-mm", type=float, default=ck.max_penetration * 1000,
                   help="deepest hand penetration into the object, mm (%(default)s)")
    p.add_argument("--penetration-relative", action="store_true",
                   help="allow the source frame's own penetration on top of --max-penetration-mm")
    p.add_argument("--max-gap-mm", type=float, default=ck.max_gap * 1000, help="largest hand-object gap, mm (%(default)s)")
    p.add_argument("--min-hand-area", type=float, default=ck.min_hand_area, help="smallest visible hand area (%(default)s)")
    p.add_argument("--min-obj-area", type=float, default=ck.min_obj_area, help="smallest visible object area (%(default)s)")
    p.add_argument("--keypoint-filter", default="off",
                   help="off | mediapipe (MediaPipe hand landmarks, hogan/metrics/keypoints.py) | MODULE:FACTORY "
                        "(default: %(default)s)")
    p.add_argument("--keypoint-threshold", type=float, default=0.25,
                   help="keypoint filter threshold; mediapipe: mean landmark error (no thumb) as a fraction of the "
                        "target keypoints' box size (%(default)s)")
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--device", default="cpu")
    p.add_argument("--sheet-rows", type=int, default=12, help="contact sheet rows (0: none)")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    summary = augment(
        a.source_set, a.out, a.per_frame, method=a.method, checkpoint=a.checkpoint, seed=a.seed, split=a.split,
        sequences=[s for s in a.sequences.split(",") if s] if a.sequences else None, max_sequences=a.max_sequences,
        max_frames=a.max_frames,
        conditions=ConditionSettings(grasp_prob=a.grasp_prob, finger_sigma_deg=a.finger_sigma_deg,
                                     max_inhand_deg=a.max_inhand_deg, max_view_deg=a.max_view_deg),
        checks=CheckSettings(max_outside=a.max_outside, max_penetration=a.max_penetration_mm / 1000,
                             max_gap=a.max_gap_mm / 1000, min_hand_area=a.min_hand_area, min_obj_area=a.min_obj_area),
        penetration_relative=a.penetration_relative, keypoint_check=load_keypoint_check(a.keypoint_filter,
                                                                                        a.keypoint_threshold),
        batch_size=a.batch_size, device=a.device, sheet_rows=a.sheet_rows, progress=not a.no_progress)
    print(format_summary(summary))
    return 0


if __name__ == "__main__":
    from hogan.utils.cli import run_cli

    sys.exit(run_cli(main))
