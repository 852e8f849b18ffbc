"""Argument checks used where data enters a module, with errors that say how to fix the call.

Two kinds:

- :func:`check_tensor`: type, shape pattern and dtype. Reads only tensor metadata, so it always runs.
- :func:`check_binary`, :func:`check_range`, :func:`check_finite`: value scans over every element.
  Entry points run them only in debug mode, :func:`debug_checks_enabled`, which is off by default
  and switched on by the environment variable ``HOGAN_DEBUG_CHECKS=1``, by
  :func:`set_debug_checks` or, for a block of code, by the :func:`debug_checks` context manager.
"""
from __future__ import annotations

import contextlib
import os
from typing import Iterator, Optional, Sequence, Union

import torch

__all__ = ["check_tensor", "DEBUG_ENV", "debug_checks_enabled", "set_debug_checks", "debug_checks",
           "check_binary", "check_range", "check_finite"]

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


# --- value scans, run only in debug mode ------------------------------------------------------------

#: Environment variable that switches the debug value scans on for a whole process (and for the
#: data-loader workers it starts): ``HOGAN_DEBUG_CHECKS=1``. Read once, when this module is imported.
DEBUG_ENV = "HOGAN_DEBUG_CHECKS"

_FALSE = ("", "0", "false", "no", "off")
_debug = os.environ.get(DEBUG_ENV, "").strip().lower() not in _FALSE


def debug_checks_enabled() -> bool:
    """Whether the debug value scans run (off unless ``HOGAN_DEBUG_CHECKS`` is set to something other
    than ``0`` / ``false`` / ``no`` / ``off``, or :func:`set_debug_checks` / :func:`debug_checks` turned
    them on).

    Shape, dtype and device checks always run; they only read tensor metadata. Value scans (binary
    masks, value ranges, finiteness) read every element, and the cross-device reductions they need
    make a GPU wait, so the data-entry points (``hogan.models.inputs``) run them only in this mode.
    """
    return _debug


def set_debug_checks(enabled: bool) -> bool:
    """Switch the debug value scans on or off for this process; returns the previous setting."""
    global _debug
    if not isinstance(enabled, bool):
        raise TypeError(f"set_debug_checks expects a bool, got {type(enabled).__name__}")
    previous, _debug = _debug, enabled
    return previous


@contextlib.contextmanager
def debug_checks(enabled: bool = True) -> Iterator[None]:
    """Context manager running its body with the debug value scans on (or, ``enabled=False``, off);
    the previous setting is restored on exit, also after an exception. Process-wide, not per thread.

        with debug_checks():
            inputs = GeneratorInputs(...)   # also scans ranges, binary masks and finiteness
    """
    previous = set_debug_checks(enabled)
    try:
        yield
    finally:
        set_debug_checks(previous)


def check_binary(x: torch.Tensor, name: str) -> None:
    """Raise ``ValueError`` unless every element of ``x`` is exactly 0 or 1 (names ``name`` and shows
    up to three offending values). Scans every element; callers run it under :func:`debug_checks_enabled`."""
    if not bool(((x == 0) | (x == 1)).all()):
        bad = x[(x != 0) & (x != 1)]
        raise ValueError(f"{name} must contain only 0 and 1, found e.g. {bad.flatten()[:3].tolist()}")


def check_range(x: torch.Tensor, name: str, low: float, high: float, tol: float = 0.0) -> None:
    """Raise ``ValueError`` unless every element of ``x`` lies in ``[low - tol, high + tol]`` (a NaN
    fails too). Scans every element; callers run it under :func:`debug_checks_enabled`."""
    if x.numel() == 0:
        return
    lo, hi = float(x.min()), float(x.max())
    if not (lo >= low - tol and hi <= high + tol):
        raise ValueError(f"{name} must lie in [{low:g}, {high:g}], got values in [{lo:.4g}, {hi:.4g}]")


def check_finite(x: torch.Tensor, name: str) -> None:
    """Raise ``ValueError`` if ``x`` holds a NaN or an infinity. Scans every element; callers run it
    under :func:`debug_checks_enabled`."""
    if not bool(torch.isfinite(x).all()):
        raise ValueError(f"{name} contains NaN or inf")
