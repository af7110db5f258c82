"""rafnn's own exceptions: one root, and the bad-input error the CLI turns into one line, exit 2.

A metric whose window a run does not reach (a short or diverged run) is not an error: the
metrics code reports it as unavailable (:attr:`rafnn_cli.analysis.metrics.RunMetrics.unavailable`,
``None`` values) instead of raising.
"""

from __future__ import annotations


class RafnnError(Exception):
    """The root of every exception rafnn raises on purpose."""


class InputError(RafnnError):
    """Bad usage or bad input: a file, key or option that is wrong, and why.

    ``str(error)`` is the one line the CLI prints after ``error:``; it names the place
    (``pipelines/x.toml: case.duration``) and the reason.
    """

    def __init__(self, where: str, reason: str) -> None:
        super().__init__(f"{where}: {reason}")
        self.where = where
        self.reason = reason

    def __reduce__(self) -> tuple[type[InputError], tuple[str, str]]:  # raised in a worker process
        return (type(self), (self.where, self.reason))


def print_warning(message: str) -> None:
    """``warning: message`` on stderr: output, not progress, so printed on a terminal or not and
    whatever ``--quiet`` says (the command goes on)."""
    import sys

    print(f"warning: {message}", file=sys.stderr, flush=True)
