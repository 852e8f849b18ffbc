"""Shape and dtype checks used at module boundaries, with errors that say how to fix the call."""
from __future__ import annotations

from typing import Optional, Sequence, Union

import torch

Dim = Union[int, str, None]


def check_tensor(
    x: object,
    name: str,
    shape: Sequence[Dim],
    dtype: Optional[Union[torch.dtype, Sequence[torch.dtype], str]] = None,
    dims: Optional[dict] = None,
) -> dict:
    """Check that ``x`` is a tensor of the given shape pattern and dtype.

    Args:
        x: the object to check.
        name: argument name used in error messages.
        shape: expected shape; each entry is an int (exact size), ``None`` (any size) or a
            string (a named size that must agree across calls sharing ``dims``).
        dtype: a dtype, a sequence of allowed dtypes, ``"float"`` (any floating dtype) or
            ``"int"`` (any integer dtype).
        dims: dict of named sizes already bound; updated in place and returned.

    Returns:
        The (updated) ``dims`` dict.

    Raises:
        TypeError / ValueError with a message naming the argument, what was expected and what
        was given.
    """
    dims = {} if dims is None else dims
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    pattern = "(" + ", ".join("*" if d is None else str(d) for d in shape) + ")"
    if x.dim() != len(shape):
        raise ValueError(f"{name} must have shape {pattern}, got {tuple(x.shape)}")
    for i, (want, got) in enumerate(zip(shape, x.shape)):
        if want is None:
            continue
        if isinstance(want, str):
            if want in dims and dims[want] != got:
                raise ValueError(
                    f"{name} must have shape {pattern} with {want}={dims[want]}, got {tuple(x.shape)}"
                )
            dims[want] = got
        elif want != got:
            raise ValueError(f"{name} must have shape {pattern}, got {tuple(x.shape)} (dim {i})")
    if dtype is not None:
        if dtype == "float":
            ok = x.is_floating_point()
        elif dtype == "int":
            ok = not x.is_floating_point() and not x.is_complex() and x.dtype != torch.bool
        elif isinstance(dtype, torch.dtype):
            ok = x.dtype == dtype
        else:
            ok = x.dtype in tuple(dtype)
        if not ok:
            raise TypeError(f"{name} must have dtype {dtype}, got {x.dtype}")
    return dims
