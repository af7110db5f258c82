"""Click's usage errors (unknown option, bad value, missing argument) as rafnn shows every bad
input: one line ``error: <option>: <what>`` on stderr, exit 2, a pointer to ``--help``."""

from __future__ import annotations

from typing import Any

import typer
from typer._click import exceptions as click_exceptions
from typer.core import TyperGroup


class OneLineUsageError(click_exceptions.UsageError):
    """A usage error shown as rafnn shows every bad input: one line ``error: <option>: <what>``."""

    def __init__(self, error: click_exceptions.UsageError, command: str = "rafnn") -> None:
        super().__init__(usage_error_line(error, command), error.ctx)

    def show(self, file: Any = None) -> None:
        typer.echo(f"error: {self.message}", err=True)


def usage_error_line(error: click_exceptions.UsageError, command: str) -> str:
    """``<option or argument>: <what is wrong>`` from Click's error, pointing at ``--help``."""
    command = error.ctx.command_path if error.ctx is not None else command
    see = f" (see '{command} --help')"
    if isinstance(error, click_exceptions.BadParameter) and error.param is not None:
        where = error.param.get_error_hint().replace("'", "")
        if isinstance(error, click_exceptions.MissingParameter):
            return f"{where}: missing {getattr(error.param, 'param_type_name', 'value')}{see}"
        return f"{where}: {error.message}"
    if isinstance(error, click_exceptions.NoSuchOption):
        maybe = f"; did you mean {', '.join(sorted(error.possibilities))}?" if error.possibilities else ""
        return f"{error.option_name}: no such option{maybe}{see}"
    if isinstance(error, click_exceptions.BadOptionUsage):
        reason = error.message.removeprefix(f"Option '{error.option_name}' ").rstrip(".")
        return f"{error.option_name}: {reason}{see}"
    return f"{command}: {error.format_message().rstrip('.')}{see}"


class OneLineErrorsGroup(TyperGroup):
    """Click's usage errors (unknown option, bad value, missing argument) as one line, exit 2."""

    def make_context(self, *args: Any, **kwargs: Any) -> Any:
        try:
            return super().make_context(*args, **kwargs)
        except click_exceptions.NoArgsIsHelpError:
            raise
        except click_exceptions.UsageError as error:
            raise OneLineUsageError(error) from None

    def resolve_command(self, ctx: Any, args: list[str]) -> Any:
        name, command, rest = super().resolve_command(ctx, args)
        ctx.meta["rafnn.command"] = f"{ctx.command_path} {name}"  # for errors that carry no context
        return name, command, rest

    def invoke(self, ctx: Any) -> Any:
        try:
            return super().invoke(ctx)
        except OneLineUsageError:
            raise
        except click_exceptions.UsageError as error:
            raise OneLineUsageError(error, ctx.meta.get("rafnn.command", ctx.command_path)) from None
