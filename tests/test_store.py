"""The run store: one log per configuration, verified before reuse, never replaced by another, pruned on request."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from rafnn_cli import runner
from rafnn_cli._atomic import STALE_AFTER, sweep_stale_temporaries, write_text
from rafnn_cli.config import load_case
from rafnn_cli.errors import InputError
from rafnn_cli.logs import store
from rafnn_cli.logs.runlog import read_log_metadata


def request(seed: int = 0, duration: float = 0.2, gains: tuple[str, ...] = ()) -> runner.RunRequest:
    case = load_case("simulation", duration=duration)
    (gain_set,) = runner.resolve_gain_sets(["pid"], gains).values()
    return runner.RunRequest(case, gain_set, seed)


def logs_in(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.glob("*.mcap"))


def test_each_configuration_has_its_own_log_and_reuse_finds_it(tmp_path: Path) -> None:
    first = runner.run_to_log(request(seed=0), tmp_path)
    second = runner.run_to_log(request(seed=1), tmp_path)
    assert first.path != second.path and first.path.parent == second.path.parent == tmp_path / "simulation" / "pid"
    assert first.path.name == f"{first.config_hash[:16]}.mcap"
    assert read_log_metadata(first.path)["config_hash"] == first.config_hash
    assert logs_in(first.path.parent) == sorted([first.path.name, second.path.name])
    assert store.latest_name(first.path.parent) == second.path.name
    before = first.path.read_bytes()
    again = runner.run_to_log(request(seed=0), tmp_path)
    assert again.reused and again.path == first.path and first.path.read_bytes() == before
    assert store.latest_name(first.path.parent) == first.path.name  # the latest used, made or reused
    for changed in (request(duration=0.3), request(seed=2)):
        assert runner.run_to_log(changed, tmp_path).path not in (first.path, second.path)
    assert len(logs_in(first.path.parent)) == 4


def _offset_in(path: Path, part: str) -> int:
    with path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    if part == "chunk":
        index = summary.chunk_indexes[0]
        return index.chunk_start_offset + index.chunk_length // 2
    if part == "attachment":
        attachment = next(a for a in summary.attachment_indexes if a.name.startswith("rafnn.frame"))
        return attachment.offset + attachment.length // 2
    return path.stat().st_size - 60  # inside the summary section


@pytest.mark.parametrize("part", ["chunk", "attachment", "summary"])
def test_a_flipped_byte_is_never_reused_nor_removed(tmp_path: Path, part: str) -> None:
    made = runner.run_to_log(request(), tmp_path)
    data = bytearray(made.path.read_bytes())
    data[_offset_in(made.path, part)] ^= 0x10
    made.path.write_bytes(bytes(data))
    warnings: list[str] = []
    fresh = runner.run_to_log(request(), tmp_path, warn=warnings.append)
    assert not fresh.reused and fresh.path.name == f"{made.config_hash[:16]}-1.mcap"
    assert made.path.read_bytes() == bytes(data)  # the damaged log is kept as it was
    assert len(warnings) == 1 and str(made.path) in warnings[0] and "damaged" in warnings[0]
    third = runner.run_to_log(request(), tmp_path, warn=warnings.append)
    assert third.reused and third.path == fresh.path


def test_a_truncated_log_is_reported_kept_and_replaced_beside_it(tmp_path: Path) -> None:
    made = runner.run_to_log(request(), tmp_path)
    cut = made.path.read_bytes()[:-100]
    made.path.write_bytes(cut)
    warnings: list[str] = []
    fresh = runner.run_to_log(request(), tmp_path, warn=warnings.append)
    assert not fresh.reused and fresh.path != made.path and made.path.read_bytes() == cut
    assert "truncated" in warnings[0] and "mcap recover" in warnings[0]


def test_a_name_holding_another_configuration_is_never_replaced(tmp_path: Path) -> None:
    other = runner.run_to_log(request(seed=5), tmp_path)
    wanted = runner.RunRequest(request().case, request().gain_set, 0)
    digest = runner.run_to_log(wanted, tmp_path / "probe").config_hash
    squatter = other.path.parent / f"{digest[:16]}.mcap"
    squatter.write_bytes(other.path.read_bytes())  # a log of seed 5 under seed 0's name
    for reuse in (True, False):
        outcome = runner.run_to_log(wanted, tmp_path, reuse=reuse)
        assert outcome.path == squatter.with_name(f"{digest[:16]}-1.mcap")
        assert read_log_metadata(squatter)["seed"] == 5
    assert read_log_metadata(outcome.path)["config_hash"] == digest


def test_force_replaces_only_its_own_configuration(tmp_path: Path) -> None:
    keep = runner.run_to_log(request(seed=1), tmp_path)
    kept = keep.path.read_bytes()
    made = runner.run_to_log(request(seed=0), tmp_path)
    forced = runner.run_to_log(request(seed=0), tmp_path, reuse=False)
    assert not forced.reused and forced.path == made.path
    assert keep.path.read_bytes() == kept
    assert logs_in(made.path.parent) == sorted([keep.path.name, made.path.name])


def test_a_second_writer_of_the_same_configuration_keeps_the_first_file(tmp_path: Path) -> None:
    made = runner.run_to_log(request(), tmp_path)
    inode = made.path.stat().st_ino

    def write(stream) -> None:
        stream.write(made.path.read_bytes())

    path = store.publish_log(tmp_path, "simulation", "pid", made.config_hash, write)
    assert path == made.path and made.path.stat().st_ino == inode  # not replaced, not torn
    assert [p.name for p in made.path.parent.iterdir() if p.name.endswith(".tmp")] == []


def test_listing_and_pruning_delete_exactly_the_selection(tmp_path: Path) -> None:
    runs = [runner.run_to_log(request(seed=seed), tmp_path) for seed in (0, 1, 2)]
    listed = store.list_logs(tmp_path)
    assert [log.path for log in listed] == sorted(r.path for r in runs)
    assert [log.latest for log in listed if log.path == runs[2].path] == [True]
    with pytest.raises(InputError, match="say what to delete"):
        store.select_for_pruning(listed, store.PruneSelection())
    with pytest.raises(InputError, match="at least 8"):
        store.select_for_pruning(listed, store.PruneSelection(hashes=("abc",)))
    by_hash = store.select_for_pruning(listed, store.PruneSelection(hashes=(runs[0].config_hash[:10],)))
    assert [log.path for log in by_hash] == [runs[0].path]
    not_latest = store.select_for_pruning(listed, store.PruneSelection(not_latest=True))
    assert sorted(log.path for log in not_latest) == sorted([runs[0].path, runs[1].path])
    assert store.select_for_pruning(listed, store.PruneSelection(cases=("payload",))) == []
    assert store.prune(by_hash) == [runs[0].path]
    assert not runs[0].path.exists() and runs[1].path.exists() and runs[2].path.exists()


def test_stale_temporaries_of_killed_writers_are_swept_and_nothing_else(tmp_path: Path) -> None:
    dead_pid = 2**22 + 12345  # above any pid_max this machine uses
    old = time.time() - STALE_AFTER - 60
    names = {
        "stale": f".log.mcap.{dead_pid}.0123abcd.tmp",
        "young": f".log.mcap.{dead_pid}.0123abce.tmp",
        "alive": f".log.mcap.{os.getppid()}.0123abcf.tmp",
        "other pattern": f".log.mcap.{dead_pid}.tmp",
        "user file": "notes.tmp",
        "user log": "run.mcap",
    }
    for key, name in names.items():
        (tmp_path / name).write_text(key)
        if key != "young":
            os.utime(tmp_path / name, (old, old))
    write_text(tmp_path / "report.json", "{}\n")  # any write into the folder sweeps it
    remaining = {p.name for p in tmp_path.iterdir()}
    assert remaining == {*names.values(), "report.json"} - {names["stale"]}
    assert sweep_stale_temporaries(tmp_path) == []


def test_latest_is_rewritten_only_when_it_would_change(tmp_path: Path) -> None:
    """Reusing the latest log again leaves ``latest.json`` as it is (no write, no fsync); pointing
    it at another log, or repairing a damaged pointer, writes it."""
    first = runner.run_to_log(request(seed=0), tmp_path)
    pointer = first.path.parent / store.LATEST_FILE
    inode = pointer.stat().st_ino
    assert runner.run_to_log(request(seed=0), tmp_path).reused
    assert pointer.stat().st_ino == inode  # an atomic rewrite would have a new inode
    second = runner.run_to_log(request(seed=1), tmp_path)
    assert pointer.stat().st_ino != inode and store.latest_name(first.path.parent) == second.path.name
    pointer.write_text("{damaged", encoding="utf-8")
    assert runner.run_to_log(request(seed=1), tmp_path).reused
    assert store.latest_name(first.path.parent) == second.path.name


def test_a_log_of_another_format_is_another_configuration(monkeypatch: pytest.MonkeyPatch) -> None:
    """A store's logs written in an older format are never reused: the format is in the hash."""
    from rafnn_cli.config import load_gain_set
    from rafnn_cli.logs import runlog

    request = runner.RunRequest(load_case("simulation"), load_gain_set("pid", "default"), 0)
    current = runner.config_digest(request)
    monkeypatch.setattr(runlog, "LOG_FORMAT", "rafnn.runlog/2")
    assert runner.config_digest(request) != current
