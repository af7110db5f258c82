"""rafnn tune: search spaces, the objective, exact trial counts, resume after a kill, failures as data,
reproducibility, and bad input that exits 2 with one line and leaves the storage as it was."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState
from typer.testing import CliRunner

from rafnn_cli.cli import app
from rafnn_cli.config import load_gain_set
from rafnn_cli.errors import InputError
from rafnn_cli.runner import build_controller
from rafnn_cli.tuning import StorageSpec, open_storage
from rafnn_cli.tuning.space import load_search_space, robot_gain_set
from tests.robot_support import robots_share

REPO = Path(__file__).resolve().parents[1]
QUICK = ["--set", "case.duration=2"]  # 2-s runs: the metrics window is [1, 2) s

runner = CliRunner()


def tune(*args: str) -> object:
    return runner.invoke(app, ["tune", *QUICK, *args])


def stderr_of(result: object) -> str:
    return getattr(result, "stderr", "") or result.output  # type: ignore[attr-defined]


def journal_study(out: Path, name: str) -> optuna.Study:
    storage = open_storage(StorageSpec.parse(None, out))
    return optuna.load_study(study_name=name, storage=storage)


def complete_trials(study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
    return study.get_trials(states=(TrialState.COMPLETE,))


def write_space(path: Path, body: str, controller: str = "pid") -> Path:
    path.write_text(f'controller = "{controller}"\n{body}')
    return path


PID_FACTOR = """
[parameters.K_p]
key = "proportional"
scale = true
low = {low}
high = {high}
log = true
"""


# --------------------------------------------------------------------------- search spaces


@pytest.mark.parametrize("controller", ["rafnn", "nn", "pid"])
def test_shipped_spaces_load_and_hold_the_defaults(controller: str) -> None:
    space = load_search_space(controller)
    assert space.gain_table(space.default_params) == dict(load_gain_set(controller).table)


def test_scale_index_and_whole_vector_settings(tmp_path: Path) -> None:
    space = load_search_space(
        str(
            write_space(
                tmp_path / "s.toml",
                """
[parameters.kp]
key = "proportional"
scale = true
low = 0.5
high = 2.0
[parameters.ki1]
key = "integral[1]"
low = 1.0
high = 1.0e7
[parameters.limit]
key = "integral_limit"
low = 0.5
high = 2.0
""",
            )
        )
    )
    base = load_gain_set("pid").table
    table = space.gain_table({"kp": 2.0, "ki1": 123.0, "limit": 1.5})
    assert table["proportional"] == [2.0 * value for value in base["proportional"]]
    assert table["integral"] == [base["integral"][0], 123.0, base["integral"][2]]
    assert table["integral_limit"] == 1.5


@pytest.mark.parametrize(
    ("body", "message"),
    [
        (PID_FACTOR.replace('"proportional"', '"proportionl"').format(low=0.5, high=2), "not a key of the gain set"),
        (PID_FACTOR.format(low=2.0, high=0.5), "empty or inverted"),
        (PID_FACTOR.format(low=1.0, high=1.0), "empty or inverted"),
        (PID_FACTOR.format(low=0.0, high=2.0), "log range needs low > 0"),
        (PID_FACTOR.format(low=2.0, high=3.0), "does not hold the default"),
        ('[parameters.x]\nkey = "derivative[7]"\nlow = 1.0\nhigh = 200.0\n', "index 7"),
        ('[parameters.x]\nkey = "proportional"\nlow = 1.0\nhigh = 9000.0\n', "entries differ"),
    ],
)
def test_bad_space_exits_2_naming_file_and_key(tmp_path: Path, body: str, message: str) -> None:
    space = write_space(tmp_path / "bad.toml", body)
    out = tmp_path / "out"
    result = tune("--controller", "pid", "--space", str(space), "--trials", "3", "--out", str(out))
    assert result.exit_code == 2, result.output
    lines = stderr_of(result).strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert "bad.toml" in lines[0] and "parameters." in lines[0] and message in lines[0]
    assert not out.exists()  # no storage, no files


@pytest.mark.parametrize(
    ("body", "where", "reason"),
    [
        (PID_FACTOR.format(low=0.5, high=2.0) + "step = 0.1\n", "parameters.K_p.step", "unknown key"),
        ('[parameters.K_p]\nkey = "proportional"\nscale = true\nhigh = 2.0\n', "parameters.K_p.low", "missing"),
        (PID_FACTOR.format(low='"small"', high=2.0), "parameters.K_p.low", "must be a number (got 'small')"),
        (PID_FACTOR.replace("log = true", 'log = "yes"').format(low=0.5, high=2.0), "parameters.K_p.log", None),
        ('base = "nonesuch"\n' + PID_FACTOR.format(low=0.5, high=2.0), "base", None),
        ("", "parameters", "missing"),
    ],
)
def test_a_space_file_is_read_against_its_declaration(
    tmp_path: Path, body: str, where: str, reason: str | None
) -> None:
    """Every key of a search-space file is declared once (type, default): the message names the
    file and the exact key, and says what is wrong."""
    space = write_space(tmp_path / "bad.toml", body)
    with pytest.raises(InputError) as caught:
        load_search_space(str(space))
    assert caught.value.where == f"{space}: {where}" or caught.value.where.endswith(f"bad.toml: {where}")
    if reason is not None:
        assert caught.value.reason == reason


def test_an_empty_parameters_table_is_refused(tmp_path: Path) -> None:
    space = write_space(tmp_path / "bad.toml", "[parameters]\n")
    with pytest.raises(InputError, match=r"bad\.toml: parameters: no parameters"):
        load_search_space(str(space))


def test_a_space_keeps_its_parameters_in_file_order(tmp_path: Path) -> None:
    body = "".join(
        f'[parameters.{name}]\nkey = "{key}"\nscale = true\nlow = 0.5\nhigh = 2.0\n'
        for name, key in (("z", "proportional"), ("a", "derivative"), ("m", "integral"))
    )
    space = load_search_space(str(write_space(tmp_path / "s.toml", body)))
    assert [p.name for p in space.parameters] == ["z", "a", "m"]
    assert [p.log for p in space.parameters] == [False] * 3  # the declared default


def test_range_ends_are_checked_by_the_controller(tmp_path: Path) -> None:
    space = write_space(
        tmp_path / "s.toml", '[parameters.rate]\nkey = "adaptation.rate"\nlow = -5.0\nhigh = 500.0\n', "nn"
    )
    with pytest.raises(InputError, match=r"parameters\.rate\.low"):
        load_search_space(str(space))


# --------------------------------------------------------------------------- a tuning run


@pytest.fixture(scope="module")
def pid_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pid")
    result = tune("--controller", "pid", "--trials", "12", "--out", str(out), "--format", "json")
    assert result.exit_code == 0, stderr_of(result)
    return out


def test_run_holds_exactly_the_requested_complete_trials(pid_run: Path) -> None:
    study = journal_study(pid_run, "pid-payload")
    complete = complete_trials(study)
    assert len(complete) == 12
    assert complete[0].number == 0 and complete[0].user_attrs["defaults"] is True
    summary = json.loads((pid_run / "pid" / "summary.json").read_text())
    assert summary["counts"]["complete"] == 12
    # trial 0 is the default, so "best <= default" would hold for any choice: check the choice
    # itself against the storage: the lowest objective among the feasible trials (torque total
    # variation no worse than the default's: constraint <= 0), ties to the lowest number
    assert summary["default"]["objective"] == pytest.approx(complete[0].value, rel=1e-12)
    feasible = [t for t in complete if float(t.user_attrs.get("constraint", 0.0)) <= 0.0]
    expected = min(feasible, key=lambda t: (t.value, t.number))
    assert summary["best"]["trial"] == expected.number
    assert summary["best"]["objective"] == pytest.approx(expected.value, rel=1e-12)
    assert summary["best"]["params"] == expected.params
    assert any(t.value > expected.value for t in complete)  # the study explored: not all trials tie
    assert set(summary) >= {"wall_time_s", "storage", "study", "default", "best", "counts"}


def test_best_gains_file_is_accepted_by_simulate(pid_run: Path) -> None:
    path = pid_run / "pid" / "best.toml"
    first_key = next(line for line in path.read_text().splitlines() if not line.startswith("#"))
    assert first_key == 'controller = "pid"'
    build_controller(load_gain_set("pid", str(path)))
    result = runner.invoke(
        app, ["simulate", "--controller", "pid", "--gains", str(path), *QUICK, "--runs", str(pid_run / "runs")]
    )
    assert result.exit_code == 0, result.output


def test_trials_table_and_no_temporary_files(pid_run: Path) -> None:
    import polars as pl

    frame = pl.read_csv(pid_run / "pid" / "trials.csv")
    assert frame.filter(pl.col("state") == "COMPLETE").height == 12
    params = {f"param.{gain}{joint}" for gain in ("K_p", "K_i", "K_d") for joint in (1, 2, 3)}  # per joint
    assert params | {"objective", "constraint", "worker"} <= set(frame.columns)
    assert pl.read_parquet(pid_run / "pid" / "trials.parquet").height == frame.height
    assert not list(pid_run.rglob("*.tmp"))


def test_rerun_resumes_and_runs_only_the_missing_trials(pid_run: Path) -> None:
    study_before = {t.number: t.params for t in complete_trials(journal_study(pid_run, "pid-payload"))}
    again = tune("--controller", "pid", "--trials", "12", "--out", str(pid_run), "--format", "json")
    assert again.exit_code == 0
    (summary,) = json.loads(again.stdout)  # a list, one summary per controller
    assert summary["counts"]["run_now"] == 0
    more = tune("--controller", "pid", "--trials", "15", "--out", str(pid_run), "--format", "json")
    assert more.exit_code == 0
    after = {t.number: t.params for t in complete_trials(journal_study(pid_run, "pid-payload"))}
    assert len(after) == 15 and all(after[n] == p for n, p in study_before.items())


def test_a_study_with_another_space_is_refused_and_left_alone(pid_run: Path, tmp_path: Path) -> None:
    other = write_space(tmp_path / "other.toml", PID_FACTOR.format(low=0.5, high=2.0))
    before = journal_study(pid_run, "pid-payload")
    count, attrs = len(before.trials), before.user_attrs
    result = tune("--controller", "pid", "--space", str(other), "--trials", "30", "--out", str(pid_run))
    assert result.exit_code == 2
    lines = stderr_of(result).strip().splitlines()
    assert len(lines) == 1 and "different search space" in lines[0] and "pid-payload" in lines[0]
    after = journal_study(pid_run, "pid-payload")
    assert len(after.trials) == count and after.user_attrs == attrs


def test_same_seed_gives_the_same_trials(tmp_path: Path) -> None:
    def params(out: Path) -> list[dict[str, float]]:
        result = tune("--controller", "rafnn", "--trials", "25", "--seed", "7", "--out", str(out))
        assert result.exit_code == 0, stderr_of(result)
        study = journal_study(out, "rafnn-payload")
        return [t.params for t in sorted(study.trials, key=lambda t: t.number)]

    first, second = params(tmp_path / "a"), params(tmp_path / "b")
    assert len(first) >= 25 and first == second
    best = [(tmp_path / d / "rafnn" / "best.toml").read_text() for d in ("a", "b")]
    assert best[0] == best[1]


@pytest.mark.parametrize(
    "extra",
    [[], ["--objective", "window.iae"]],
    ids=["batch", "processes"],  # window.iae is not a batch summary: two worker processes evaluate
)
def test_same_seed_and_jobs_give_the_same_trials_in_parallel(tmp_path: Path, extra: list[str]) -> None:
    """--jobs 2: this process samples, the batch (or two processes) evaluates, results are told in trial order."""

    def trials(out: Path) -> list[tuple[int, str, dict[str, float], tuple[float, ...] | None]]:
        result = tune("--controller", "pid", "--trials", "12", "--seed", "4", "--jobs", "2", "--out", str(out), *extra)
        assert result.exit_code == 0, stderr_of(result)
        study = journal_study(out, "pid-payload")
        return [
            (t.number, t.state.name, t.params, tuple(t.values) if t.values else None)
            for t in sorted(study.trials, key=lambda t: t.number)
        ]

    first, second = trials(tmp_path / "a"), trials(tmp_path / "b")
    assert sum(1 for _, state, _, _ in first if state == "COMPLETE") == 12
    assert first == second
    assert (tmp_path / "a" / "pid" / "best.toml").read_text() == (tmp_path / "b" / "pid" / "best.toml").read_text()


def test_divergent_gains_are_recorded_with_reasons_and_the_study_completes(tmp_path: Path) -> None:
    space = write_space(
        tmp_path / "wide.toml",
        PID_FACTOR.format(low=0.0001, high=5.0)
        + PID_FACTOR.replace("K_p", "K_d").replace("proportional", "derivative").format(low=0.0001, high=5.0),
    )
    out = tmp_path / "out"
    result = tune(
        "--controller", "pid", "--space", str(space), "--trials", "10", "--set", "case.max_position_error=0.5",
        "--out", str(out),
    )  # fmt: skip
    assert result.exit_code == 0, stderr_of(result)
    study = journal_study(out, "pid-payload")
    assert len(complete_trials(study)) == 10
    diverged = [t for t in study.trials if t.user_attrs.get("outcome") == "diverged"]
    assert diverged and all(t.state in (TrialState.PRUNED, TrialState.FAIL) for t in diverged)
    assert all("tracking error exceeded" in t.user_attrs["failure"] for t in diverged)


def test_multi_objective_writes_a_front(tmp_path: Path) -> None:
    result = tune(
        "--controller", "pid", "--multi-objective", "--trials", "8", "--out", str(tmp_path), "--format", "json"
    )
    assert result.exit_code == 0, stderr_of(result)
    (summary,) = json.loads(result.stdout)
    assert summary["direction"] == ["minimize", "minimize"] and summary["pareto_front"]


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--trials", "0"], "--trials: must be >= 1"),
        (["--jobs", "0"], "--jobs: must be >= 1"),
        (["--objective", "window.rms_errr"], "unknown metric"),
        (["--objective", "window.rms_error_joints"], "per-joint"),
        (["--storage", "redis://localhost"], "unsupported storage"),
    ],
)
def test_bad_options_exit_2_with_one_line(tmp_path: Path, args: list[str], message: str) -> None:
    result = tune("--controller", "pid", "--out", str(tmp_path / "out"), *args)
    assert result.exit_code == 2
    lines = stderr_of(result).strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines
    assert not (tmp_path / "out").exists()


def test_unreachable_storage_fails_without_secrets(tmp_path: Path) -> None:
    result = tune("--controller", "pid", "--storage", "postgresql://u:secret@127.0.0.1:1/x", "--out", str(tmp_path))
    assert result.exit_code == 2
    lines = stderr_of(result).strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --storage: cannot open") and "secret" not in lines[0]
    assert not list(tmp_path.iterdir())


# --------------------------------------------------------------------------- killed and resumed


def tune_command(out: Path, trials: int) -> list[str]:
    return [sys.executable, "-m", "rafnn_cli.cli", "tune", "--controller", "rafnn", *QUICK,
            "--trials", str(trials), "--out", str(out)]  # fmt: skip


KILL_AFTER = 15  # complete trials in the storage before the kill (the stated point)


def test_killed_run_resumes_keeping_every_completed_trial(tmp_path: Path) -> None:
    """Kill -9 once the storage holds KILL_AFTER complete trials (polled; no wall-clock point)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    process = subprocess.Popen(tune_command(tmp_path, 400), cwd=REPO, env=env, stderr=subprocess.DEVNULL)
    journal = tmp_path / "optuna-journal.log"
    kept: dict[int, dict[str, float]] = {}
    hang_guard = time.monotonic() + 900  # not a speed check: only so that a hung run cannot stall CI
    while len(kept) < KILL_AFTER:
        assert process.poll() is None, "the run ended before the kill point"
        assert time.monotonic() < hang_guard, f"no {KILL_AFTER} complete trials after 15 min: the run hangs"
        time.sleep(0.2)
        if journal.exists():
            with pytest.MonkeyPatch.context():
                try:
                    kept = {t.number: t.params for t in complete_trials(journal_study(tmp_path, "rafnn-payload"))}
                except KeyError:
                    continue
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert KILL_AFTER <= len(kept) < 400
    kept = {t.number: t.params for t in complete_trials(journal_study(tmp_path, "rafnn-payload"))}
    target = len(kept) + 10
    rerun = subprocess.run(tune_command(tmp_path, target), cwd=REPO, env=env, capture_output=True, text=True)
    assert rerun.returncode == 0, rerun.stderr
    study = journal_study(tmp_path, "rafnn-payload")
    after = {t.number: t.params for t in complete_trials(study)}
    assert len(after) == target
    assert all(after.get(number) == params for number, params in kept.items())
    assert not study.get_trials(states=(TrialState.RUNNING,))


def test_a_per_joint_key_is_one_parameter_per_joint_of_the_base() -> None:
    """``proportional[*]``: K_p1 … K_pn at proportional[0 … n−1], n from the base gain set (the
    paper's arm: 3; the Panda's rule-derived set: 7), in file order."""
    paper = load_search_space("pid")
    assert [p.name for p in paper.parameters] == [f"{g}{j}" for g in ("K_p", "K_i", "K_d") for j in (1, 2, 3)]
    assert [p.key for p in paper.parameters][:3] == ["proportional[0]", "proportional[1]", "proportional[2]"]
    panda = load_search_space("pid", "panda")
    assert [p.name for p in panda.parameters][:7] == [f"K_p{j}" for j in range(1, 8)]
    assert panda.parameters[6].key == "proportional[6]" and panda.parameters[-1].key == "derivative[6]"
    point = {**panda.default_params, "K_d7": 2.0}
    assert panda.gain_table(point)["derivative"][6] == 2.0 * load_gain_set("pid", "panda").table["derivative"][6]


def test_a_per_joint_key_needs_a_list_in_the_base(tmp_path: Path) -> None:
    space = tmp_path / "space.toml"
    space.write_text(
        'controller = "pid"\n[parameters.L]\nkey = "integral_limit[*]"\nscale = true\nlow = 0.5\nhigh = 2.0\n'
    )
    with pytest.raises(InputError, match=r"parameters\.L\.key: 'integral_limit\[\*\]': integral_limit is not a list"):
        load_search_space(str(space))


def test_a_robots_cases_centre_the_space_on_the_gain_set_named_after_it() -> None:
    robots_share()  # the Panda's and UR5's cases read their URDFs
    assert robot_gain_set("pid", ("panda-nominal", "panda-payload")) == "panda"
    assert robot_gain_set("rafnn", ("ur5-nominal",)) == "ur5"
    assert robot_gain_set("pid", ("simulation", "payload")) is None  # the paper's arm: the space's own base
    assert robot_gain_set("pid", ("simulation", "panda-nominal")) is None  # two robots: no one set
