"""The evaluation loop: generate every test pair, score it, write the images and ``metrics.json``.

The generation is passed in as a callable, so this module needs neither the geometry pipeline nor
the inference code (``test.py`` hands it ``HOGANInference.generate`` for one method)::

    pairs, label = choose_pairs(base, seed=0, num_pairs=None, use_fixed=True)
    protocol = make_protocol("synthetic", "test", 128, len(pairs), label, seed=0)
    result = evaluate(lambda batch: model.generate(batch, method="hogan"), base, pairs, "out",
                      protocol=protocol, method="hogan", checkpoint=path, data_config=cfg["data"])

Scoring (all on the dataset's resolution):

- :class:`~hogan.metrics.suite.MetricSuite` (PSNR, SSIM, L1, their ``*_fg`` variants inside the
  target hand-object mask, LPIPS and FID when their weights are present), reference statistics for
  FID cached under ``<out>/fid_stats``;
- :class:`~hogan.metrics.regions.RegionMetrics`: pooled PSNR / L1 per region of the target
  (``fg_visible``, ``hand_unseen``, ``object_unseen``, ``hole``, ``known_bg``);
- ``period2_energy`` / ``period2_energy_target``: mean share of the generated / target images'
  spectral energy at period 2 (checkerboards); ``period2_mse_error``: mean period-2 part of the
  (per-channel mean-removed) squared error ``generated - target``, in [0, 1] units squared.

``metrics.json`` holds ``method``, ``protocol`` (its name), ``protocol_details``, ``checkpoint``,
``num_pairs``, ``metrics``, ``regions``, the three period-2 figures, ``unavailable`` (metric ->
why it has no value), ``versions``, ``data`` (the data config, for the record) and, when a
``keypoints`` function is given, ``keypoints`` (:meth:`hogan.metrics.keypoints.KeypointMetric.compute`:
landmark error and PCK@0.1 of the generated and of the ground-truth images against the target pose,
presence rates, paired differences with 95 % bootstrap intervals, with and without the thumb).
"""
from __future__ import annotations

import json
import os
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

import torch

from hogan.data.pairs import PairDataset, collate_pairs, ids_to_pairs, load_pairs, make_test_pairs
from hogan.metrics.regions import RegionMetrics, period2_energy, region_masks
from hogan.metrics.suite import DEFAULT_METRICS, MetricSuite
from hogan.utils.image import write_png
from hogan.utils.io import atomic_write_bytes

__all__ = ["DEFAULT_NUM_PAIRS", "IMAGE_KINDS", "choose_pairs", "make_protocol", "evaluate", "summary_lines"]

#: Pairs drawn when there is no fixed pair list (or a seed is given) and no count is asked for.
DEFAULT_NUM_PAIRS = 200

#: The PNGs written per pair, ``<k:04d>_<seq>_<src frame>_<tgt frame>_<kind>.png``.
IMAGE_KINDS = ("source", "target", "generated", "coarse", "mask")

#: ``generate(batch) -> {"image": (B, 3, H, W) float in [-1, 1], "maps": surface maps}``, with
#: ``batch`` from :func:`hogan.data.pairs.collate_pairs`. The maps need ``mask_fg_tgt``,
#: ``mask_hand_tgt``, ``mask_obj_tgt``, ``mask_fg_src``, ``tgt_visible`` (``(B, 1, H, W)`` in
#: ``{0, 1}``) and ``coarse_tgt`` (``(B, 3, H, W)`` in ``[-1, 1]``), as the geometry pipeline's.
GenerateFn = Callable[[Mapping[str, Any]], Mapping[str, Any]]


def choose_pairs(base, seed: Optional[int], num_pairs: Optional[int] = None,
                 use_fixed: bool = True) -> Tuple[List[Tuple[int, int]], str]:
    """The test pairs of ``base`` and their label for the protocol.

    Args:
        base: the frame dataset (see :mod:`hogan.data.pairs`); its ``test_pairs_path``, when it has
            one and the file exists, is the fixed pair list.
        seed: data seed; draws the pairs when the fixed list is not used (``None`` counts as 0).
        num_pairs: keep the first ``num_pairs`` pairs; also the number drawn
            (default :data:`DEFAULT_NUM_PAIRS`).
        use_fixed: use the fixed list when there is one (``test.py``: no ``--seed`` given).

    Returns:
        ``(pairs, label)``: index pairs ``(src, tgt)`` into ``base`` and ``"fixed"`` or
        ``"drawn-seed<seed>"``.

    Raises:
        ValueError: ``num_pairs`` is not None and not a positive int (``-1`` would drop pairs by
            negative slicing), or there are no pairs.
    """
    if num_pairs is not None and (not isinstance(num_pairs, int) or isinstance(num_pairs, bool) or num_pairs < 1):
        raise ValueError(f"num_pairs must be a positive int (or None for all), got {num_pairs!r}")
    path = getattr(base, "test_pairs_path", None)
    if use_fixed and path and os.path.isfile(path):
        ids, _ = load_pairs(path)
        pairs = ids_to_pairs(base, ids)
        label = "fixed"
    else:
        pairs = make_test_pairs(base, num_pairs or DEFAULT_NUM_PAIRS, seed=seed or 0)
        label = f"drawn-seed{seed}"
    if num_pairs is not None:
        pairs = pairs[:num_pairs]
    if not pairs:
        raise ValueError("no test pairs")
    return pairs, label


def make_protocol(dataset: str, split: str, resolution: int, num_images: int, pairs_label: str,
                  seed: Optional[int]) -> Dict[str, Any]:
    """The protocol dict that identifies an evaluation (and keys the FID reference statistics).

    ``name`` is ``<dataset>-<split>-<resolution>px-<num_images>pairs-<pairs_label>``.
    """
    return {"name": f"{dataset}-{split}-{resolution}px-{num_images}pairs-{pairs_label}",
            "dataset": dataset, "split": split, "resolution": resolution, "num_images": num_images,
            "pairs": pairs_label, "seed": seed}


def _stem(batch: Mapping[str, Any], b: int, k: int) -> str:
    return f"{k:04d}_{batch['src']['seq'][b]}_{batch['src']['frame'][b]}_{batch['tgt']['frame'][b]}"


def evaluate(
    generate: GenerateFn,
    base,
    pairs: Sequence[Tuple[int, int]],
    out_dir: str,
    *,
    protocol: Mapping[str, Any],
    method: str = "hogan",
    batch_size: int = 8,
    write_images: bool = True,
    device: torch.device | str = "cpu",
    checkpoint: Optional[str] = None,
    data_config: Optional[Mapping[str, Any]] = None,
    metric_names: Sequence[str] = DEFAULT_METRICS,
    progress: bool = True,
    keypoints: Optional[Callable[[Mapping[str, Any]], torch.Tensor]] = None,
) -> Dict[str, Any]:
    """Evaluate ``generate`` on ``pairs`` of ``base``; write ``<out_dir>/metrics.json`` atomically.

    Args:
        generate: see :data:`GenerateFn`; called once per batch of ``batch_size`` pairs, in order.
        base: the frame dataset the pairs index.
        pairs: ``(src, tgt)`` index pairs (:func:`choose_pairs`).
        out_dir: output folder: ``metrics.json``, ``images/`` (with ``write_images``), ``fid_stats/``.
        protocol: :func:`make_protocol`'s dict; its ``num_images`` must be ``len(pairs)``.
        method: name recorded in the results (and shown on the progress bar).
        batch_size: pairs per ``generate`` call.
        write_images: write the :data:`IMAGE_KINDS` PNGs of every pair to ``<out_dir>/images``.
        device: where the targets and the metrics go.
        checkpoint: the generator's file, recorded as an absolute path (``None``: no generator).
        data_config: the data config dict, recorded as ``data``.
        metric_names: the :class:`~hogan.metrics.suite.MetricSuite` metrics.
        progress: show a tqdm progress bar.
        keypoints: ``keypoints(batch) -> (B, 21, 2)`` the target pose's hand keypoints in image
            pixels (SNAP / MediaPipe order, continuous pixel coordinates): enables the keypoint
            metric (:class:`hogan.metrics.keypoints.KeypointMetric`: landmarks on the generated
            and the ground-truth image from the same crop). Pairs whose target has no hand pose
            (``has_hand_pose`` False) are counted and skipped. When the landmark model or its
            runtime is missing, ``keypoints`` is null and ``unavailable["keypoints"]`` says why.

    Returns:
        The dict written to ``metrics.json`` (see the module docstring).
    """
    if not pairs:
        raise ValueError("no test pairs")
    if batch_size < 1:
        raise ValueError(f"batch_size must be at least 1, got {batch_size}")
    device = torch.device(device)
    dataset = PairDataset(base, mode="fixed", pairs=list(pairs))
    suite = MetricSuite(names=metric_names, device=device, protocol=protocol,
                        stats_cache_dir=os.path.join(out_dir, "fid_stats"))
    img_dir = os.path.join(out_dir, "images")
    if write_images:
        os.makedirs(img_dir, exist_ok=True)
    from tqdm import tqdm

    regions = RegionMetrics()
    p2 = {"generated": 0.0, "target": 0.0, "error": 0.0}
    kp_metric, kp_unavailable = None, None
    if keypoints is not None:
        from hogan.metrics.keypoints import KeypointMetric, has_hand_pose

        try:
            kp_metric = KeypointMetric()
        except (ImportError, FileNotFoundError) as exc:
            kp_unavailable = str(exc)
    n = len(pairs)
    k = 0
    for start in tqdm(range(0, n, batch_size), desc=f"test ({method})", unit="batch", disable=not progress):
        batch = collate_pairs([dataset[i] for i in range(start, min(n, start + batch_size))])
        res = generate(batch)
        maps = res["maps"]
        target = batch["tgt"]["image"].to(device).float()
        fg = maps.mask_fg_tgt
        suite.update(res["image"].float(), target, fg)
        pred01, target01 = ((res["image"].float() + 1) / 2).clamp(0, 1), ((target + 1) / 2).clamp(0, 1)
        regions.update(pred01, target01, region_masks(maps.mask_hand_tgt, maps.mask_obj_tgt, maps.mask_fg_src,
                                                       maps.tgt_visible))
        p2["generated"] += float(period2_energy(pred01).sum())
        p2["target"] += float(period2_energy(target01).sum())
        err = pred01 - target01
        err_power = (err - err.mean((2, 3), keepdim=True)).square().mean((1, 2, 3)).double()
        p2["error"] += float((period2_energy(err) * err_power).sum())
        if kp_metric is not None:
            kp_metric.update(pred01, target01, keypoints(batch).to(pred01.device),
                             valid=has_hand_pose(batch["tgt"]).to(pred01.device))
        if write_images:
            for b in range(target.shape[0]):
                stem = _stem(batch, b, k + b)
                for kind, t in (("source", batch["src"]["image"][b]), ("target", target[b]),
                                ("generated", res["image"][b]), ("coarse", maps.coarse_tgt[b])):
                    write_png(os.path.join(img_dir, f"{stem}_{kind}.png"), (t.float() + 1) / 2, value_range=(0, 1))
                write_png(os.path.join(img_dir, f"{stem}_mask.png"), fg[b].float(), value_range=(0, 1))
        k += target.shape[0]
    metrics, unavailable = suite.compute()
    if kp_unavailable is not None:
        unavailable = {**unavailable, "keypoints": kp_unavailable}
    result = {"method": method, "protocol": protocol["name"], "protocol_details": dict(protocol),
              "checkpoint": os.path.abspath(checkpoint) if checkpoint else None, "num_pairs": n,
              "metrics": metrics, "regions": regions.compute(),
              "period2_energy": p2["generated"] / n, "period2_energy_target": p2["target"] / n,
              "period2_mse_error": p2["error"] / n,
              "unavailable": unavailable, "versions": suite.versions,
              **({"keypoints": kp_metric.compute() if kp_metric is not None else None} if keypoints is not None else {}),
              "data": None if data_config is None else dict(data_config)}
    atomic_write_bytes(os.path.join(out_dir, "metrics.json"), json.dumps(result, indent=1, allow_nan=True).encode())
    return result


def summary_lines(result: Mapping[str, Any]) -> List[str]:
    """The console summary of a :func:`evaluate` result: metrics, regions, unavailable metrics."""
    shown = ", ".join(f"{k}={v:.4f}" if isinstance(v, float) else f"{k}={v}" for k, v in result["metrics"].items())
    lines = [f"[hogan] {result['method']} on {result['protocol']}: {shown}",
             "[hogan] regions (pooled PSNR dB / L1 / share): " + "; ".join(
                 f"{name} {'n/a' if r['psnr'] is None else format(r['psnr'], '.2f')} / "
                 f"{'n/a' if r['l1'] is None else format(r['l1'], '.4f')} / {100 * r['fraction']:.1f}%"
                 for name, r in result["regions"].items())]
    if result.get("keypoints"):
        from hogan.metrics.keypoints import summary_lines as keypoint_lines

        lines += keypoint_lines(result["keypoints"])
    lines += [f"[hogan] {name} unavailable: {why}" for name, why in result["unavailable"].items()]
    return lines
