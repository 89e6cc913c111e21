"""User errors of the KITTI example's commands: one line, ``error: <file>:<line>: <what>``.

A mistake in a command line or in a file the user gave (a malformed calibration, a missing frame,
a refused resume, a checkpoint that does not load) is not a bug of the program: each command
catches these error types in its ``main`` and prints one line on stderr with a non-zero exit code
(2, as ``argparse`` does for a bad argument). ``--debug`` shows the traceback instead.

The readers raise messages that already start with ``<file>:<line>:`` (for example
:class:`examples.kitti.formats.KittiFormatError`), so the line printed is ``error: `` and the
message; an ``OSError`` without its file name in the message gets it added.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["UserError", "USER_ERRORS", "describe", "report", "reported"]


class UserError(Exception):
    """A mistake in the command line or the files given; the message says what and where."""


#: What the commands report in one line. ``ValueError`` covers the format errors of every reader
#: (``KittiFormatError`` is one); ``OSError`` the missing or unreadable files.
USER_ERRORS: tuple[type[BaseException], ...] = (UserError, ValueError, OSError)


def describe(e: BaseException) -> str:
    """The one-line description of a user error (its message, newlines folded)."""
    msg = str(e)
    if isinstance(e, OSError) and e.filename is not None and e.strerror:
        # "[Errno 2] No such file or directory: 'x'" -> "x: No such file or directory"
        msg = f"{e.filename}: {e.strerror}"
    return " ".join(msg.split()) or type(e).__name__


def report(e: BaseException) -> None:
    """Print ``error: <what>`` for a user error on stderr."""
    print(f"error: {describe(e)}", file=sys.stderr)


@contextmanager
def reported(debug: bool = False, code: int = 2) -> Iterator[None]:
    """Turn a user error raised inside the block into one line and ``SystemExit(code)``.

    With ``debug`` the exception propagates unchanged (full traceback).
    """
    try:
        yield
    except USER_ERRORS as e:
        if debug:
            raise
        report(e)
        raise SystemExit(code) from None
