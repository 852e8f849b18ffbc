"""HOGAN: hand-object interaction image generation in pure PyTorch.

Subpackages, by concern (data flows top to bottom):

- ``hogan.render``  -- projection, rasterization, the unified UV surface space (paper Eq. 1-6).
- ``hogan.hand``    -- the MANO layer and the procedural MANO-compatible hand.
- ``hogan.objects`` -- YCB object loading and procedural textured objects.
- ``hogan.data``    -- the synthetic hand-object dataset and the HO3Dv3 / DexYCB loaders.
"""

__version__ = "0.1.0"
