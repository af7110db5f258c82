"""Every read verifies the whole log: damaged chunks, attachments, metadata, summary and cut-off
files are one-line input errors (exit 2), never numbers; streamed writing equals whole-run writing."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from polars.testing import assert_frame_equal

from rafnn_cli.controllers.pid import PidController
from rafnn_cli.errors import InputError
from rafnn_cli.logs import runlog
from rafnn_cli.logs.integrity import verify_log
from rafnn_cli.sim import arm, loop, specs
from tests.cli_helpers import assert_one_line_error, invoke

PID_GAINS = {
    "controller": "pid",
    "proportional": [2000, 1500, 600],
    "integral": [4000, 3000, 1000],
    "derivative": [150, 100, 40],
    "output_limit": 300,
    "integral_limit": 1.0,
}


@pytest.fixture(scope="module")
def run() -> loop.Run:
    plant = arm.ArmParameters(
        (5.4, 4.4, 2.0), (0.52, 0.42, 0.26), 9.8, (5, 5, 5), (0.3, 0.3, 0.3), (10, 10, 10), (-10, -10, -10)
    )
    spec = loop.SimulationSpec(
        arm=plant,
        reference=specs.SineReference((0.5,) * 3, (1.0,) * 3),
        duration=1.5,
        control_rate=1000.0,
        torque_limit=(300.0,) * 3,
        max_position_error=3.0,
        max_desired_torque=1e4,
    )
    return loop.run_closed_loop(spec, PidController.from_gains(PID_GAINS, "test").kernel(3, 1e-3, 0))


def _write(tmp_path: Path, run: loop.Run, compression: str = "zstd") -> Path:
    return runlog.write_run_log(tmp_path / "run.mcap", run, {"case": "unit"}, compression=compression)


def _summary(path: Path):
    with path.open("rb") as stream:
        return make_reader(stream).get_summary()


def _flip(path: Path, offset: int) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x5A
    path.write_bytes(bytes(data))


def _damage_inside(path: Path, where: str) -> None:
    summary = _summary(path)
    assert summary is not None
    if where == "chunk":
        index = summary.chunk_indexes[0]
        _flip(path, index.chunk_start_offset + index.chunk_length - 100)  # inside the records
    elif where == "attachment":
        (index,) = [a for a in summary.attachment_indexes if runlog.is_frame_part(a.name)]
        _flip(path, index.offset + index.length // 2)  # inside the Arrow data
    elif where == "metadata":
        (index,) = summary.metadata_indexes
        _flip(path, index.offset + index.length - 20)  # inside a metadata value
    elif where == "summary":
        data = path.read_bytes()
        summary_start = int.from_bytes(data[-8 - 20 : -8 - 12], "little")
        _flip(path, summary_start + 20)  # inside the first schema's name
    else:  # pragma: no cover
        raise AssertionError(where)


EXPECTED = {
    "chunk": r"damaged MCAP file: chunk 1 \(byte \d+\) (fails its CRC check|does not decompress)",
    "attachment": r"damaged MCAP file: attachment 'rafnn\.frame/00000\.cols' \(byte \d+\) fails its CRC check",
    "metadata": r"damaged MCAP file: the data section fails its CRC check",
    "summary": r"damaged MCAP file: the summary fails its CRC check",
}


def test_a_good_log_passes(tmp_path: Path, run: loop.Run) -> None:
    scan = verify_log(_write(tmp_path, run))

    assert scan.chunk_count >= 1 and scan.has_summary
    assert [name for name in scan.attachment_names if runlog.is_frame_part(name)] == ["rafnn.frame/00000.cols"]


@pytest.mark.parametrize("compression", ["zstd", ""])
@pytest.mark.parametrize("where", sorted(EXPECTED))
def test_one_flipped_byte_is_an_input_error_on_every_read(
    tmp_path: Path, run: loop.Run, where: str, compression: str
) -> None:
    path = _write(tmp_path, run, compression)
    _damage_inside(path, where)

    for read in (
        verify_log,
        runlog.read_log_metadata,
        runlog.read_run_log,
        lambda p: runlog.read_run_log(p, use_columnar=False),
    ):
        with pytest.raises(InputError, match=EXPECTED[where]) as error:
            read(path)
        assert str(error.value).startswith(f"{path}: ") and "\n" not in str(error.value)


@pytest.mark.parametrize("where", ["chunk", "attachment"])
def test_metrics_on_a_damaged_log_exits_2_without_numbers(tmp_path: Path, run: loop.Run, where: str) -> None:
    path = _write(tmp_path, run)
    _damage_inside(path, where)

    result = invoke("metrics", path)

    assert_one_line_error(result, str(path), "damaged MCAP file")
    assert result.stdout == ""


@pytest.mark.parametrize("keep", [0.3, 0.9, 0.999])
def test_metrics_on_a_truncated_log_says_mcap_recover_can_salvage_it(
    tmp_path: Path, run: loop.Run, keep: float
) -> None:
    path = _write(tmp_path, run)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])

    result = invoke("metrics", path)

    assert_one_line_error(result, str(path), "truncated MCAP file", "mcap recover")
    assert result.stdout == ""


# ---------------------------------------------------------------------------------------------- streaming


def _pieces(run: loop.Run, edges: list[int]):
    for start, stop in itertools.pairwise(edges):
        yield dataclasses.replace(
            run,
            **{f.name: getattr(run, f.name)[start:stop] for f in dataclasses.fields(run) if f.type == "np.ndarray"},
        )


def test_a_run_streamed_in_uneven_pieces_gives_the_same_bytes(tmp_path: Path, run: loop.Run) -> None:
    whole = runlog.write_run_log(tmp_path / "whole.mcap", run, {"case": "unit"})
    streamed = runlog.write_run_log_stream(
        tmp_path / "streamed.mcap", _pieces(run, [0, 1, 333, 334, 1200, 1500]), {"case": "unit"}
    )

    assert whole.read_bytes() == streamed.read_bytes()


def test_columnar_parts_split_over_many_attachments_read_back_identically(
    tmp_path: Path, run: loop.Run, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(runlog, "FRAME_PART_ROWS", 400)
    path = runlog.write_run_log(tmp_path / "run.mcap", run, {"case": "unit"})

    scan = verify_log(path)
    assert [n for n in scan.attachment_names if runlog.is_frame_part(n)] == [
        f"rafnn.frame/{k:05d}.cols" for k in range(4)
    ]
    columnar = runlog.read_run_log(path).frame
    assert_frame_equal(columnar, runlog.read_run_log(path, use_columnar=False).frame, check_exact=True)
    np.testing.assert_array_equal(columnar["position_2"].to_numpy(), run.position[:, 1])


def test_the_last_piece_gives_the_status(tmp_path: Path, run: loop.Run) -> None:
    pieces = list(_pieces(run, [0, 700, 1500]))
    pieces[-1] = dataclasses.replace(pieces[-1], status="diverged", failure="test", failure_time=1.499)

    metadata = runlog.read_log_metadata(runlog.write_run_log_stream(tmp_path / "r.mcap", pieces, {}))

    assert (metadata["status"], metadata["failure"], metadata["samples"]) == ("diverged", "test", 1500)
