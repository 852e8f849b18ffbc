"""Inference from an exported model: the path shared by ``test.py``, the demo and the texture editor.

>>> model = HOGANInference()                  # the shipped checkpoint, CPU
>>> out = model.generate(pair_batch)          # collated {"src": ..., "tgt": ...}
>>> out["image"]                              # (B, 3, H, W) in [-1, 1]
"""
from __future__ import annotations

import os
from typing import Any, Dict, Mapping, Optional

import torch

from hogan.training.config import ExperimentConfig

__all__ = ["DEFAULT_CHECKPOINT", "HOGANInference", "METHODS"]

#: The model trained on the embedded synthetic set and shipped with the repository.
DEFAULT_CHECKPOINT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "assets",
                                  "hogan_synthetic.pt")
#: ``hogan``: the generator; ``coarse``: the rasterizer's coarse target over the source background
#: (no learning); ``classical``: the coarse target with the hand's unseen texels completed by TELEA
#: in atlas space, over the source background with its hole inpainted by TELEA from the known
#: background (no learning, see :meth:`hogan.pipeline.GeometryPipeline.classical_image`);
#: ``copy_source``: the source image itself.
METHODS = ("hogan", "coarse", "classical", "copy_source")


class HOGANInference:
    """A generator plus the geometry pipeline its data needs.

    Args:
        checkpoint: an ``export.pt`` / training checkpoint (default: the shipped model). May be
            None for the no-learning methods, which then use ``config``.
        device: ``"cpu"``, ``"cuda"``...
        config: override the experiment config stored in the checkpoint (a dict or
            :class:`ExperimentConfig`).
        need_generator: load the generator (False for the baselines).
    """

    def __init__(self, checkpoint: Optional[str] = DEFAULT_CHECKPOINT, device="cpu",
                 config: Optional[Any] = None, need_generator: bool = True, base=None):
        from hogan.pipeline import GeometryPipeline
        from hogan.training.export import load_export
        from hogan.training.trainer import build_assets

        self.device = torch.device(device)
        self.generator = None
        info: Dict[str, Any] = {}
        if checkpoint is not None and need_generator:
            self.generator, info = load_export(checkpoint, device=self.device)
        elif checkpoint is not None and os.path.isfile(checkpoint):
            info = {"config": torch.load(checkpoint, map_location="cpu", weights_only=False)["config"]}
        if isinstance(config, ExperimentConfig):
            self.config = config
        elif config is not None:
            self.config = ExperimentConfig.from_dict(config)
        elif info.get("config") is not None:
            self.config = ExperimentConfig.from_dict(info["config"])
        else:
            self.config = ExperimentConfig()
        if need_generator and self.generator is None:
            raise ValueError("method 'hogan' needs a checkpoint")
        self.checkpoint = checkpoint
        hand, objects = build_assets(self.config, base)
        d = self.config.data
        self.pipeline = GeometryPipeline(hand, objects, device=self.device, **d.pipeline_kwargs())

    @torch.no_grad()
    def generate(self, batch: Mapping[str, Mapping[str, Any]], method: str = "hogan",
                 object_texture: Optional[torch.Tensor] = None) -> Dict[str, Any]:
        """Generate the target images of a collated pair batch.

        Args:
            batch: ``{"src": samples, "tgt": samples}`` (see :mod:`hogan.data.pairs`); only the
                target's pose annotations (and ``K``) are used from ``tgt``, never its image.
            method: one of :data:`METHODS`.
            object_texture: optional ``(B, 3, Ht, Wt)`` in ``[0, 1]`` replacing the object texture.

        Returns:
            ``{"image": (B, 3, H, W) in [-1, 1], "inputs": GeneratorInputs, "maps": SurfaceMaps,
            "output": GeneratorOutput or None}``.
        """
        if method not in METHODS:
            raise ValueError(f"unknown method {method!r}; choose from {METHODS}")
        inputs, maps = self.pipeline.generator_inputs(batch, object_texture=object_texture)
        output = None
        if method == "hogan":
            if self.generator is None:
                raise ValueError("this HOGANInference has no generator (need_generator=False)")
            output = self.generator(inputs, with_source=False)
            image = output.image.float().clamp(-1, 1)
        elif method == "coarse":
            fg = maps.mask_fg_tgt
            image = maps.coarse_tgt.clamp(-1, 1) * fg + inputs.src_image * (1 - fg)
        elif method == "classical":
            image = self.pipeline.classical_image(inputs.src_image, maps, inputs)
        else:
            image = inputs.src_image.clone()
        return {"image": image, "inputs": inputs, "maps": maps, "output": output}
