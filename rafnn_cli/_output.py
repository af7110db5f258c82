"""One output vocabulary for every command: the ``--format`` enum, the helper that prints, progress.

Every command takes ``--format`` with the values it can render, all drawn from one enum:
``text`` (aligned, for a terminal), ``json`` (for machines; its shape never depends on how many
controllers, cases or logs there are), ``csv`` and ``markdown`` (tables). :func:`emit` prints
the chosen rendering on stdout; a command passes one renderer per format it offers.
"""

from __future__ import annotations

import csv as csv_module
import io
import json as json_module
import math
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from enum import StrEnum
from typing import IO, Any

import typer


class OutputFormat(StrEnum):
    text = "text"
    json = "json"
    csv = "csv"
    markdown = "markdown"


def format_option(*formats: OutputFormat) -> Any:
    """The ``--format`` option of a command offering ``formats`` (the first is the default)."""
    names = [str(value) for value in formats]

    def parse(value: str | OutputFormat) -> OutputFormat:
        if str(value) not in names:
            raise typer.BadParameter(f"expected one of {', '.join(names)}, got {str(value)!r}")
        return OutputFormat(value)

    return typer.Option("--format", parser=parse, metavar="|".join(names), help=f"Output: {', '.join(names)}.")


def plain(value: Any) -> Any:
    """JSON-safe: NaN and infinities as strings (recursively in lists and dicts)."""
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def json_text(value: Any) -> str:
    return json_module.dumps(value, indent=2, allow_nan=False, default=str)


def emit(
    output_format: OutputFormat,
    *,
    json: Callable[[], Any] | None = None,
    text: Callable[[], str] | None = None,
    csv: Callable[[], str] | None = None,
    markdown: Callable[[], str] | None = None,
) -> None:
    """Print the rendering of ``output_format`` on stdout (only the chosen one is computed)."""
    if output_format is OutputFormat.json:
        if json is None:
            raise ValueError("this command has no JSON rendering")
        typer.echo(json_text(json()))
        return
    renderer = {OutputFormat.text: text, OutputFormat.csv: csv, OutputFormat.markdown: markdown}[output_format]
    if renderer is None:
        raise ValueError(f"this command has no {output_format} rendering")
    output = renderer()
    typer.echo(output, nl=not output.endswith("\n"))


def table(output_format: OutputFormat, header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A table of strings as aligned text, Markdown or CSV."""
    if output_format is OutputFormat.csv:
        buffer = io.StringIO()
        writer = csv_module.writer(buffer, lineterminator="\n")
        writer.writerow(header)
        writer.writerows(rows)
        return buffer.getvalue()
    from rafnn_cli.analysis import text as tabulate

    if output_format is OutputFormat.markdown:
        return tabulate.markdown(header, rows)
    return tabulate.aligned(header, rows)


Counter = Callable[[int, str], None]
"""``update(done, note)``: a counted task's progress (done of its total, a short note)."""


def is_terminal(stream: IO[str]) -> bool:
    """Whether ``stream`` is a terminal (where progress is shown)."""
    return stream.isatty()


class Progress:
    """Progress on stderr through Rich, only on a terminal and unless quiet (``--quiet``).

    Calling it prints one message; :meth:`counter` follows a counted task (a bar). Off a
    terminal (a pipe, a file, CI) nothing is printed, so stderr holds only warnings and errors;
    stdout stays for the command's result.
    """

    def __init__(self, quiet: bool = False, stream: IO[str] | None = None) -> None:
        self.quiet = quiet
        self.stream = stream if stream is not None else sys.stderr
        self.shown = not quiet and is_terminal(self.stream)

    def _console(self) -> Any:
        from rich.console import Console

        return Console(file=self.stream, force_terminal=True, highlight=False)

    def __call__(self, message: str) -> None:
        if self.shown:
            self._console().print(message, style="dim", markup=False)

    @contextmanager
    def counter(self, label: str, total: int) -> Iterator[Counter]:
        if not self.shown:
            yield lambda done, note: None
            return
        from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
        from rich.progress import Progress as RichProgress

        columns = (
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[note]}"),
            TimeElapsedColumn(),
        )
        with RichProgress(*columns, console=self._console()) as bar:
            task = bar.add_task(label, total=total, note="")
            yield lambda done, note: bar.update(task, completed=min(done, total), note=note)


def warn(message: str) -> None:
    """A line on stderr that ``--quiet`` does not silence (why a command exits 1)."""
    typer.echo(message, err=True)


def warning(message: str) -> None:
    """A ``warning:`` line on stderr that ``--quiet`` does not silence (the command goes on)."""
    warn(f"warning: {message}")
