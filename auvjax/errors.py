"""Errors a user can cause (bad files, bad input, a failed run): the CLI reports them in one line.
"""

from __future__ import annotations

__all__ = ["UserError"]


class UserError(ValueError):
    """Base of every auvjax error caused by input; the message names the file, key or column.

    ``exit_code`` is the CLI's exit status for it: 2 for bad input, 1 for a run that failed.
    """

    exit_code = 2
