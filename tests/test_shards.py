"""``--shard k/N`` on ``compare`` and ``report``: the shards partition the runs, their run stores
merge by copying, and a final command on the merged store reuses every log and study result."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from rafnn_cli import runner
from rafnn_cli.errors import InputError
from tests.cli_helpers import assert_one_line_error, invoke
from tests.report_helpers import write_quick_pipeline

COMPARE = ("compare", "--world", "none", "--case", "simulation", "--case", "payload", "--set", "case.duration=0.3")


def _count_made(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """From here on, every log or rate-study run made (not reused) is listed, then refused (the
    tests run with --jobs 1: in this process)."""
    from rafnn_cli.report import rate_study

    made: list[str] = []

    def refuse(request: runner.RunRequest, *args: object, **kwargs: object) -> None:
        made.append(f"{request.case.name}/{request.controller_name}")
        raise RuntimeError("a run was made: the merged store should hold every log")

    monkeypatch.setattr(runner, "_streamed_log", refuse)
    monkeypatch.setattr(rate_study, "_execute", refuse)
    return made


def _merge(stores: list[Path], into: Path) -> None:
    for store in stores:
        shutil.copytree(store, into, dirs_exist_ok=True)


@pytest.mark.parametrize("text", ["0/3", "4/3", "abc", "1/0", "/3", "2/", "-1/3", "1.5/3", "1/3/4", ""])
def test_a_bad_shard_is_one_line(text: str, tmp_path: Path) -> None:
    for command in (COMPARE, ("report", "--out", str(tmp_path / "out"))):
        result = invoke(*command, "--runs", tmp_path / "runs", "--shard", text)
        assert_one_line_error(result, "--shard", repr(text))
    assert not (tmp_path / "runs").exists() and not (tmp_path / "out").exists()


def test_parse_shard_reads_k_of_n() -> None:
    assert runner.parse_shard("2/4") == runner.Shard(2, 4)
    assert runner.parse_shard("1/1") == runner.Shard(1, 1)
    assert runner.parse_shard(None) is None
    with pytest.raises(InputError):
        runner.parse_shard("3/2")


def test_an_option_that_needs_every_run_is_refused_with_a_shard(tmp_path: Path) -> None:
    for option in (("--out", str(tmp_path / "o")), ("--samples", "2"), ("--require-claims",)):
        result = invoke(*COMPARE, "--runs", tmp_path / "runs", "--shard", "1/2", *option)
        assert_one_line_error(result, "--shard", option[0])


def test_every_configuration_is_in_exactly_one_shard() -> None:
    from rafnn_cli.analysis.worlds import load_world, world_requests
    from rafnn_cli.config import load_case

    cases = [load_case(name) for name in ("simulation", "payload", "disturbance")]
    requests = runner.requests_for(cases, runner.resolve_gain_sets(list(runner.CONTROLLER_ORDER), ()), 0)
    _, world_runs, _ = world_requests(load_world("rig"), ["simulation"], seed=0, out=Path("runs"))
    digests = {runner.config_digest(request) for request in [*requests, *world_runs]}
    assert len(digests) > 9
    for count in (1, 2, 3, 5, 7):
        shards = [runner.Shard(k, count) for k in range(1, count + 1)]
        for digest in digests:
            assert sum(shard.owns(digest) for shard in shards) == 1, (digest, count)
    halves = [sum(runner.Shard(k, 2).owns(d) for d in digests) for k in (1, 2)]
    assert min(halves) > 0  # the hash spreads these runs over both shards


def test_compare_shards_merge_into_a_store_the_full_compare_reuses(tmp_path: Path, monkeypatch) -> None:
    stores = [tmp_path / f"shard{k}" for k in (1, 2)]
    tallies = []
    for k, store in enumerate(stores, 1):
        result = invoke(*COMPARE, "--runs", store, "--shard", f"{k}/2", "--jobs", "1", "--format", "json", "-q")
        assert result.exit_code == 0, result.output
        tallies.append(json.loads(result.stdout))
    assert [t["runs"] for t in tallies] == [6, 6]
    assert sum(t["in_shard"] for t in tallies) == 6 and all(t["made"] == t["in_shard"] for t in tallies)
    again = invoke(*COMPARE, "--runs", stores[0], "--shard", "1/2", "--jobs", "1")
    assert again.exit_code == 0 and f"ran {tallies[0]['in_shard']} of 6 runs (0 made" in again.stdout
    merged = tmp_path / "merged"
    _merge(stores, merged)
    made = _count_made(monkeypatch)
    result = invoke(*COMPARE, "--runs", merged, "--jobs", "1", "--format", "json")
    assert made == [] and result.exception is None, (made, result.output)
    assert len(json.loads(result.stdout)["records"]) == 6


def test_report_shards_merge_into_a_store_the_full_report_reuses(tmp_path: Path, monkeypatch) -> None:
    pipeline = write_quick_pipeline(tmp_path)
    stores = [tmp_path / f"shard{k}" for k in (1, 2, 3)]
    tallies = []
    for k, store in enumerate(stores, 1):
        result = invoke(
            "report", "--pipeline", pipeline, "--runs", store, "--out", tmp_path / "out", "--shard", f"{k}/3",
            "--jobs", "1", "--format", "json", "-q",
        )  # fmt: skip
        assert result.exit_code == 0, result.output
        tallies.append(json.loads(result.stdout))
    assert not (tmp_path / "out").exists()  # a shard writes no page
    total = tallies[0]["runs"]
    assert [t["runs"] for t in tallies] == [total] * 3 and sum(t["in_shard"] for t in tallies) == total
    merged = tmp_path / "merged"
    _merge(stores, merged)
    made = _count_made(monkeypatch)
    result = invoke("report", "--pipeline", pipeline, "--runs", merged, "--out", tmp_path / "out", "--jobs", "1")
    assert made == [] and result.exit_code == 0, (made, result.output)
    assert (tmp_path / "out" / "index.html").is_file()
