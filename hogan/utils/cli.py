"""Command-line entry points: one clear line for a user's mistake, the traceback only on request.

``sys.exit(run_cli(main))`` runs ``main(argv)``; an error a user can fix (:class:`~hogan.utils.errors.
HoganError`, and the ``ValueError`` / ``TypeError`` / ``KeyError`` / ``OSError`` the library raises
for bad input) is printed as ``error: <message>`` on stderr with exit status 2. ``--debug`` anywhere
in the arguments, or ``HOGAN_DEBUG=1`` in the environment, re-raises it with the full traceback.
"""
from __future__ import annotations

import os
import sys
from typing import Callable, List, Optional, Sequence

from hogan.utils.errors import HoganError

__all__ = ["USER_ERRORS", "run_cli", "debug_requested", "error_line"]

#: What the entry points report as one line (everything else is a bug and keeps its traceback).
USER_ERRORS = (HoganError, ValueError, TypeError, KeyError, OSError)


def debug_requested(argv: Sequence[str]) -> bool:
    """``--debug`` in ``argv`` or ``HOGAN_DEBUG`` set to a true value (1 / true / yes)."""
    return "--debug" in argv or os.environ.get("HOGAN_DEBUG", "").strip().lower() in ("1", "true", "yes")


def error_line(exc: BaseException) -> str:
    """``error: <message>`` for ``exc`` (a KeyError's message without the quotes Python adds)."""
    msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
    msg = str(msg).strip() or type(exc).__name__
    return f"error: {' '.join(msg.splitlines())}"


def run_cli(main: Callable[[Optional[List[str]]], int], argv: Optional[Sequence[str]] = None) -> int:
    """Run ``main`` (which parses ``argv``, default ``sys.argv[1:]``) and turn user errors into one line.

    ``--debug`` is removed from the arguments before ``main`` sees them. Returns ``main``'s status,
    or 2 after printing the error line (a hint to use ``--debug`` follows on the same line).
    """
    args = list(sys.argv[1:] if argv is None else argv)
    debug = debug_requested(args)
    args = [a for a in args if a != "--debug"]
    try:
        return int(main(args) or 0)
    except USER_ERRORS as exc:
        if debug:
            raise
        print(f"{error_line(exc)} (--debug or HOGAN_DEBUG=1 for the traceback)", file=sys.stderr)
        return 2
