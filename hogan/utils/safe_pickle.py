"""One allow-listed unpickler for every data pickle (HO-3D meta, the synthetic set's frames, demo meta).

A pickle is a program: loading it with :func:`pickle.load` can run any code the file names. The
files this library reads as pickles hold only containers, numbers, strings and numpy arrays, so
:class:`SafeUnpickler` resolves only these globals and refuses every other one before anything
is built, naming the file and the global:

- ``numpy.core.multiarray._reconstruct`` / ``scalar`` (also under numpy 2's ``numpy._core``),
  ``numpy.ndarray``, ``numpy.dtype`` and numpy 2's ``numpy.dtypes.*DType`` classes;
- ``builtins`` ``set``, ``frozenset``, ``complex``, ``bytearray``, ``slice`` and ``range``;
- ``_codecs.encode`` (how protocol-2 pickles written by Python 3 store bytes);
- ``collections.OrderedDict``.

Callers with more needs (the MANO reader, which maps chumpy objects to inert stubs) pass
``extra_globals``. Persistent ids are refused. Python 2 pickles (HO-3D) are read with
``encoding="latin1"``, as numpy's own loaders do.
"""
from __future__ import annotations

import collections
import io
import os
import pickle
from typing import Any, Callable, Optional

import numpy as np

from hogan.utils.errors import DataError, MissingFileError, UnsafeFileError

__all__ = ["SafeUnpickler", "load_pickle", "loads_pickle", "allowed_global"]

_BUILTINS = {"set": set, "frozenset": frozenset, "complex": complex, "bytearray": bytearray, "slice": slice,
             "range": range}


def _multiarray():
    core = getattr(np, "_core", None)
    multiarray = getattr(core, "multiarray", None) if core is not None else None
    return multiarray if multiarray is not None else np.core.multiarray


def allowed_global(module: str, name: str) -> Any:
    """The object ``module.name`` resolves to when a data pickle may reference it, else None."""
    if module in ("numpy.core.multiarray", "numpy._core.multiarray") and name in ("_reconstruct", "scalar"):
        return getattr(_multiarray(), name)
    if module == "numpy" and name in ("ndarray", "dtype"):
        return getattr(np, name)
    if module == "numpy.dtypes" and name.endswith("DType"):
        value = getattr(getattr(np, "dtypes", None), name, None)
        return value if isinstance(value, type) else None
    if module in ("builtins", "__builtin__") and name in _BUILTINS:
        return _BUILTINS[name]
    if module == "_codecs" and name == "encode":
        import codecs

        return codecs.encode
    if module == "collections" and name == "OrderedDict":
        return collections.OrderedDict
    return None


class SafeUnpickler(pickle.Unpickler):
    """An unpickler that builds only allow-listed globals (see the module docstring).

    Args:
        file: a binary file object.
        source: the file's name, for messages.
        extra_globals: ``(module, name) -> object or None`` consulted after the built-in list.
        what: what the file should be (for the refusal message), e.g. ``"an HO-3D meta file"``.
    """

    def __init__(self, file: io.BufferedIOBase, source: str,
                 extra_globals: Optional[Callable[[str, str], Any]] = None, what: str = "a data file",
                 encoding: str = "ASCII"):
        super().__init__(file, encoding=encoding)
        self._source, self._extra, self._what = source, extra_globals, what

    def find_class(self, module: str, name: str) -> Any:
        obj = allowed_global(module, name)
        if obj is None and self._extra is not None:
            obj = self._extra(module, name)
        if obj is None:
            raise UnsafeFileError(f"{self._source}: refusing to load the global '{module}.{name}': {self._what} "
                                  f"holds only numbers, strings, containers and numpy arrays, so this file is "
                                  f"not one (or was made to run code when loaded)")
        return obj

    def persistent_load(self, pid: Any) -> Any:
        raise UnsafeFileError(f"{self._source}: refusing a pickle with persistent ids ({self._what} has none)")


def loads_pickle(data: bytes, source: str, what: str = "a data file",
                 extra_globals: Optional[Callable[[str, str], Any]] = None) -> Any:
    """Unpickle ``data`` (read from ``source``) through :class:`SafeUnpickler`.

    Python 3 pickles are read as written; a Python 2 pickle whose byte strings are not ASCII is
    retried with ``encoding="latin1"``.

    Raises:
        UnsafeFileError: a global outside the allow-list (nothing was built from it).
        DataError: the bytes are not a complete pickle (truncated or not a pickle at all).
    """
    last: Optional[Exception] = None
    for encoding in ("ASCII", "latin1"):
        try:
            return SafeUnpickler(io.BytesIO(data), source, extra_globals, what, encoding).load()
        except UnsafeFileError:
            raise
        except UnicodeDecodeError as exc:
            last = exc
        except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, IndexError) as exc:
            raise DataError(f"{source}: not a readable pickle ({type(exc).__name__}: {exc}); the file is "
                            f"truncated or corrupt — re-download or regenerate it") from None
    raise DataError(f"{source}: not a readable pickle ({last})") from None


def load_pickle(path: str, what: str = "a data file",
                extra_globals: Optional[Callable[[str, str], Any]] = None) -> Any:
    """Read the pickle file ``path`` through :class:`SafeUnpickler` (see :func:`loads_pickle`).

    Raises:
        MissingFileError: ``path`` does not exist.
        UnsafeFileError, DataError: as :func:`loads_pickle`.
    """
    if not os.path.isfile(path):
        raise MissingFileError(f"{path}: no such file ({what})")
    with open(path, "rb") as fh:
        data = fh.read()
    return loads_pickle(data, path, what, extra_globals)
