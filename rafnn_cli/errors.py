"""The error the CLI turns into one line and exit code 2."""

from __future__ import annotations


class InputError(Exception):
    """Bad usage or bad input: a file, key or option that is wrong, and why.

    ``str(error)`` is the one line the CLI prints after ``error:``; it names the place
    (``pipelines/x.toml: case.duration``) and the reason.
    """

    def __init__(self, where: str, reason: str) -> None:
        super().__init__(f"{where}: {reason}")
        self.where = where
        self.reason = reason
