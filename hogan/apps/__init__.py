"""The applications: the pose-transfer demo and the object texture editor (``python -m hogan.apps.<name>``),
and :func:`load_inference`, which loads a model file into a :class:`hogan.inference.HOGANInference`."""
from hogan.apps.common import load_inference

__all__ = ["load_inference"]
