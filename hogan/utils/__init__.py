"""Small shared helpers: argument checks and atomic file writes."""
from hogan.utils.checks import check_tensor
from hogan.utils.io import atomic_write_bytes, atomic_torch_save

__all__ = ["check_tensor", "atomic_write_bytes", "atomic_torch_save"]
