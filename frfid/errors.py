"""The one exception type for user mistakes.

Every error a user can cause (a bad file, a bad option, an infeasible request) raises
:class:`FrfidError` with a one-line message naming the file, the field and what was
expected. The CLI prints it without a traceback and exits with status 2; anything else
that escapes is a bug in frfid and keeps its traceback.
"""

from __future__ import annotations

__all__ = ["FrfidError"]


class FrfidError(Exception):
    """A user-facing error: bad input, bad option or an infeasible request.

    Parameters
    ----------
    message : str
        One line: the file and field concerned, what was found, what was expected.

    Examples
    --------
    >>> raise FrfidError("slave.toml: joints[1].tau_s: expected a positive number, got -1")
    Traceback (most recent call last):
    ...
    frfid.errors.FrfidError: slave.toml: joints[1].tau_s: expected a positive number, got -1
    """

    def __init__(self, message: object = "", *args: object) -> None:
        # A value quoted in a message (a numpy array's repr, a file's text) may hold line
        # breaks; the promise is one line, so they are folded here, once for every caller.
        super().__init__(" ".join(str(message).split()), *args)
