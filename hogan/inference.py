"""Inference: a generator plus the geometry pipeline its data needs, shared by ``test.py``, the
demo and the texture editor.

>>> from hogan.apps import load_inference
>>> model = load_inference()                  # the shipped checkpoint, CPU (reads the file)
>>> out = model.generate(pair_batch)          # collated {"src": ..., "tgt": ...}
>>> out["image"]                              # (B, 3, H, W) in [-1, 1]

This module reads no files itself: the checkpoint formats belong to
:mod:`hogan.training.checkpoint`, and :func:`hogan.apps.load_inference` joins the two.
"""
from __future__ import annotations

import os
from typing import Any, Dict, Mapping, Optional

import torch

from hogan.config import ExperimentConfig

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
        config: the experiment config (an :class:`ExperimentConfig` or a dict), normally the one the
            generator was trained with; its ``data`` section builds the geometry pipeline.
        generator: the generator (eval mode), or None for the no-learning methods only.
        device: ``"cpu"``, ``"cuda"``...; the generator is moved there.
        base: the frame dataset (lets real-data configs list their objects from it).
        checkpoint: the file the generator came from (recorded only, e.g. in ``metrics.json``).
    """

    def __init__(self, config: Any = None, generator: Optional[torch.nn.Module] = None, device="cpu", base=None,
                 checkpoint: Optional[str] = None):
        from hogan.pipeline import GeometryPipeline

        self.device = torch.device(device)
        if config is None:
            config = ExperimentConfig()
        self.config = config if isinstance(config, ExperimentConfig) else ExperimentConfig.from_dict(config)
        self.generator = None if generator is None else generator.to(self.device).eval()
        self.checkpoint = checkpoint
        self.pipeline = GeometryPipeline.from_config(self.config.data, base=base, device=self.device)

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
                raise ValueError("method 'hogan' needs a generator; this HOGANInference was built without one "
                                 "(load it with hogan.apps.load_inference(checkpoint))")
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
