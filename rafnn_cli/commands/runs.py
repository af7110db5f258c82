"""``rafnn runs``: list the run store's logs, or prune exactly the ones selected."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rafnn_cli._output import OutputFormat, Progress, emit, table, warning
from rafnn_cli.errors import InputError


def runs(
    *,
    runs: Path,
    cases: list[str] | None,
    controllers: list[str] | None,
    hashes: list[str] | None,
    not_latest: bool,
    damaged: bool,
    prune: bool,
    yes: bool,
    output_format: OutputFormat,
    quiet: bool,
) -> None:
    """List the run store's logs, or (--prune) delete exactly the ones selected."""
    from rafnn_cli.logs import store

    selection = store.PruneSelection(
        hashes=tuple(hashes or ()),
        cases=tuple(cases or ()),
        controllers=tuple(controllers or ()),
        not_latest=not_latest,
        damaged=damaged,
    )
    if prune:
        selection.check()
    elif yes:
        raise InputError("--yes", "only means something with --prune")
    if runs.exists() and not runs.is_dir():
        raise InputError("--runs", f"{runs} is not a folder")
    Progress(quiet)(f"runs: verifying the logs in {runs}")
    logs = store.list_logs(runs)
    chosen = store.select_for_pruning(logs, selection) if prune else [log for log in logs if selection.selects(log)]
    removed = store.prune(chosen) if prune and yes else []
    for log in chosen:
        if log.damage:
            warning(f"{log.path}: damaged: {log.damage}")
    emit(
        output_format,
        json=lambda: {
            "runs": str(runs),
            "logs": [_stored_log_json(log) for log in chosen],
            "pruned": [str(path) for path in removed],
            "dry_run": prune and not yes,
        },
        text=lambda: _runs_text(runs, chosen, removed, prune=prune, yes=yes),
    )


def _runs_text(runs: Path, chosen: list[Any], removed: list[Path], *, prune: bool, yes: bool) -> str:
    from rafnn_cli.logs.store import HASH_DIGITS

    if not chosen:
        return f"{runs}: no logs selected"
    header = ["case", "controller", "gain set", "seed", "status", "hash", "MB", "latest", "log"]
    rows = [
        [
            log.case,
            log.controller,
            str(log.metadata.get("gain_set", "?")),
            str(log.metadata.get("seed", "?")),
            log.status,
            (log.config_hash or "?")[:HASH_DIGITS],
            f"{log.size / 1e6:.2f}",
            "*" if log.latest else "",
            str(log.path),
        ]
        for log in chosen
    ]
    lines = [table(OutputFormat.text, header, rows)]
    if prune and yes:
        lines.append(f"pruned {len(removed)} log(s), {sum(log.size for log in chosen) / 1e6:.2f} MB")
    elif prune:
        lines.append(f"dry run: these {len(chosen)} log(s) would be deleted; add --yes to delete them")
    return "\n".join(lines)


def _stored_log_json(log: Any) -> dict[str, Any]:
    return {
        "log": str(log.path),
        "case": log.case,
        "controller": log.controller,
        "gain_set": log.metadata.get("gain_set"),
        "seed": log.metadata.get("seed"),
        "status": log.status,
        "config_hash": log.config_hash,
        "bytes": log.size,
        "latest": log.latest,
        "damage": log.damage,
    }
