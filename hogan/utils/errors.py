"""The library's own error types: what a user can cause and fix (a bad file, a bad config, bad data).

Every class also derives from the built-in type that code outside the library would expect
(``ValueError``, ``FileNotFoundError``, ``pickle.UnpicklingError``), so ``except ValueError`` keeps
working. The command-line entry points (:func:`hogan.utils.cli.run_cli`) print these as one line.
"""
from __future__ import annotations

import pickle

__all__ = ["HoganError", "ConfigError", "DataError", "CheckpointError", "UnsafeFileError", "MissingFileError"]


class HoganError(Exception):
    """Base of the errors a user can fix; the message says what was wrong and how to fix it."""


class ConfigError(HoganError, ValueError):
    """A config file, key or value that is not valid (the message names the key)."""


class DataError(HoganError, ValueError):
    """A dataset file that is unreadable, incomplete or inconsistent (the message names the file)."""


class CheckpointError(HoganError, ValueError):
    """A checkpoint / export that cannot be used for what was asked (the message says why)."""


class UnsafeFileError(HoganError, pickle.UnpicklingError):
    """A file that would run code or build objects outside the allow-list when loaded: refused."""


class MissingFileError(HoganError, FileNotFoundError):
    """A file or folder the user named (or the library needs) does not exist."""
