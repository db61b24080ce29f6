"""flow sweep and flowcore.sweep: real runs as Ray tasks on a local Ray of two CPUs, started once for the module."""

from __future__ import annotations

import errno
import io
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

import flowcore
from conftest import wait_for
from flowcore import api, files, sweeps
from flowcore.pipeline import PipelineError
from flowcore.recording import channels
from flowcore.sweep_table import Progress

ray = pytest.importorskip("ray")

ROOT = Path(__file__).resolve().parent.parent
HELLO = ROOT / "pipelines" / "hello.yaml"
FAST = {"source.realtime": False, "source.count": 30, "sink.every": 1000}
METRICS = {"samples": "sink.in", "sent": "source.out", "peak": "pipelines.sweeps.hello_metrics:peak"}


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    """One local Ray of two CPUs for the module's sweeps (a cold start takes seconds), shut down after."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, _system_config=sweeps.WORKERS)
    yield
    ray.shutdown()


def test_a_sweeps_rows_are_the_metrics_of_separate_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)  # the metric's module, pipelines.sweeps.hello_metrics, is found from the repository
    grid = {"gain.gain": [0.5, 3.0], "source.waveform": ["sine", "noise"]}
    result = flowcore.sweep(HELLO, grid, overrides=FAST, metrics=METRICS, output=tmp_path / "sweep", progress=False)
    assert [row["status"] for row in result.rows] == ["ok"] * 4, result.failed
    for row, run in zip(result.rows, sweeps.runs_of(grid)):
        assert {name: row[name] for name in run} == run
        alone = flowcore.run(
            HELLO, {**FAST, **run}, record=tmp_path / f"alone{row['run']}.mcap", isolated=True, log=lambda line: None
        )
        assert {name: row[name] for name in METRICS} == sweeps.measured(alone, METRICS)
    assert len({row["peak"] for row in result.rows}) == 4
    frame = __import__("pandas").read_parquet(result.table_path)
    assert list(frame["peak"]) == [row["peak"] for row in result.rows] and list(frame["gain.gain"]) == [0.5, 0.5, 3, 3]


def test_two_runs_of_one_pipeline_at_once_do_not_meet(tmp_path):
    live = {"source.realtime": True, "source.rate_hz": 40, "source.count": 120, "sink.every": 1000}
    result = flowcore.sweep(
        HELLO,
        runs=[{"gain.gain": 1.0}, {"gain.gain": 2.0}],
        overrides=live,
        metrics={"taken": "gain.in", "printed": "sink.in", "dropped": "sink.dropped"},
        output=tmp_path / "sweep",
        progress=False,
    )
    first, second = result.rows
    assert first["status"] == second["status"] == "ok", result.failed
    assert (
        first["started"] < second["started"] + second["wall_s"]
        and second["started"] < first["started"] + first["wall_s"]
    ), "the runs did not overlap: nothing was shown"
    for row in result.rows:
        assert (row["taken"], row["printed"], row["dropped"]) == (120, 120, 0)
        counts = {channel.key: channel.count for channel in channels(row["recording"])}
        assert counts == {"hello/signal": 120, "hello/doubled": 120}


def test_a_failed_run_is_a_row_with_its_error_and_the_others_complete(tmp_path):
    runs = [{"gain.gain": 1.0}, {"gain.gain": 1e308, "source.amplitude": 10.0}, {"gain.gain": 2.0}]
    result = flowcore.sweep(
        HELLO, runs=runs, overrides=FAST, metrics={"samples": "sink.in"}, output=tmp_path / "sweep", progress=False
    )
    ok, failed, other = result.rows
    assert ok["status"] == other["status"] == "ok" and ok["samples"] == other["samples"] == 30
    assert failed["status"] == "failed" and failed["gain.gain"] == 1e308 and failed["exit_code"] == 1
    assert "operator 'gain'" in failed["error"] and "not a valid Vector" in failed["error"]
    assert "Traceback" in failed["log"] and "Traceback" not in failed["error"]  # the error a line, the log whole
    assert "samples" not in failed and result.failed == [failed]
    assert "failed" in str(result) and "1e+308" in str(result)


def test_a_bad_sweep_is_refused_with_file_and_line_before_anything_starts(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        f"pipeline: {HELLO}\ngrid:\n  gain.gian: [1, 2]\n  sourc.count: [3]\nmetric: {{x: sink.in}}\n"
        f"metrics:\n  peak: nowhere.at_all:peak\n  taken: gian.in\n"
    )
    with pytest.raises(sweeps.SweepError) as refused:
        sweeps.load(bad)
    messages = [str(problem) for problem in refused.value.problems]
    assert messages == [f"{bad}:5: unknown field 'metric'; did you mean 'metrics'?"], messages
    bad.write_text(bad.read_text().replace("metric: {x: sink.in}\n", ""))
    with pytest.raises(sweeps.SweepError) as refused:
        sweeps.load(bad)
    text = str(refused.value)
    assert (
        f"{bad}:3: grid gain.gian: operator 'gain' (map) has no parameter 'gian'; did you mean 'gain'? `flow "
        f"operators map` lists its parameters ({HELLO}:11)" in text
    )
    assert f"{bad}:4: grid sourc.count: no operator 'sourc'; did you mean 'source'?" in text
    assert f"{bad}:6: metric 'peak': No module named 'nowhere'" in text
    assert f"{bad}:7: metric 'taken': 'gian.in' names no operator of the pipeline" in text
    flow = subprocess.run(
        [sys.executable, "-m", "flowcore.cli", "sweep", str(bad), "--output", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert flow.returncode == 2 and "4 problems; nothing was started" in flow.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "arguments, said",
    [
        ({"grid": {"gain.gain": 2.0}}, "flowcore.sweep: 'grid.gain.gain': Input should be a valid list (got 2.0)"),
        ({"runs": {"gain.gain": 2}}, "flowcore.sweep: 'runs': Input should be a valid list"),
        ({"metrics": {"x": 3}}, "flowcore.sweep: 'metrics.x': Input should be a valid string (got 3)"),
        ({"overrides": [1]}, "flowcore.sweep: 'overrides': Input should be a valid dictionary"),
        (
            {"metrics": {"x": "sink.inn"}},
            "flowcore.sweep: metric 'x': operator 'sink' has no figure 'inn'; did you mean 'in'?",
        ),
    ],
    ids=["grid-of-one-value", "runs-a-mapping", "metric-a-number", "overrides-a-list", "figure-misspelt"],
)
def test_a_wrong_argument_or_figure_of_flowcore_sweep_is_refused_before_anything_starts(tmp_path, arguments, said):
    """flowcore.sweep's arguments went unchecked: a grid of one value was a bare TypeError ("'float' object is not
    iterable"), and a misspelt figure ran every run, each failed by a KeyError. Each is a SweepError naming it."""
    with pytest.raises(sweeps.SweepError) as refused:
        flowcore.sweep(HELLO, output=tmp_path / "o", progress=False, **arguments)
    assert said in str(refused.value), str(refused.value)
    assert not (tmp_path / "o").exists()


def test_a_grid_and_runs_given_as_generators_are_each_run(tmp_path, monkeypatch):
    """The arguments' check used a generator up: the sweep then ran once, with no overrides, and replaced the
    earlier sweep with that one run."""
    checked = []
    monkeypatch.setattr(sweeps, "execute", lambda sweep, **options: checked.append(sweep))
    grid = {"gain.gain": (gain for gain in (1.0, 2.0))}
    flowcore.sweep(HELLO, grid, ({"source.count": n} for n in (5, 6)), overrides=FAST, output=tmp_path, progress=False)
    assert [(run["source.count"], run["gain.gain"]) for run in checked[0].runs] == [
        (5, 1.0),
        (5, 2.0),
        (6, 1.0),
        (6, 2.0),
    ]


def test_a_metric_on_a_count_is_checked_against_what_its_operator_declares_and_the_runtime_counts(tmp_path):
    """in_dcnn declares its counts: a misspelt one is refused before the runs, its figures listed once each, and
    restarts, which the runtime counts for any operator with on_error: restart, is taken."""
    swivel = ROOT / "pipelines" / "swivel_imitation.yaml"
    assert sweeps.check(swivel, [{}], None, {"r": "predictor.restarts", "u": "predictor.updates"}, tmp_path)
    with pytest.raises(sweeps.SweepError) as refused:
        sweeps.check(swivel, [{}], None, {"x": "predictor.refused_poses"}, tmp_path)
    said = str(refused.value)
    assert "operator 'predictor' has no figure 'refused_poses'; did you mean 'refused_pose'? (its figures: in," in said
    assert said.count("dropped") == 1, said


def test_a_sweep_of_a_pipeline_whose_record_section_names_a_users_file_is_not_refused_for_it(tmp_path):
    """A sweep's runs record to their own folders with no views, so the pipeline's record: and rerun: paths are
    none of theirs: a record: path naming a user's notes (which a run of the pipeline itself would refuse to write
    over) does not refuse the sweep, and the notes are left as they were."""
    notes = tmp_path / "notes.txt"
    notes.write_text("mine\n")
    pipeline = tmp_path / "hello.yaml"
    pipeline.write_text(HELLO.read_text() + f"record: {{path: {notes}}}\n")
    with pytest.raises(PipelineError, match="not an MCAP recording"):
        api.load(pipeline)  # the pipeline's own run would refuse it
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(f"pipeline: {pipeline}\nset: {FAST}\ngrid: {{gain.gain: [1, 2]}}\noutput: {tmp_path / 'out'}\n")
    assert len(sweeps.load(sweep).runs) == 2
    assert notes.read_text() == "mine\n"


def test_without_ray_flow_sweep_says_how_to_install_it(tmp_path):
    script = (
        "import sys; sys.modules['ray'] = None; from flowcore.cli import main; "
        f"sys.exit(main(['sweep', {str(ROOT / 'pipelines' / 'sweeps' / 'hello_sweep.yaml')!r}]))"
    )
    flow = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert flow.returncode == 2
    assert 'flow sweep runs on Ray, which is not installed: pip install -e ".[cluster]"' in flow.stderr


def _long_sweep_recording(tmp_path: Path) -> tuple[subprocess.Popen, Path]:
    """`flow sweep` of four runs of a minute each, started with SIGINT ignored (as a script's background job starts
    it), once a run records; and its output folder."""
    sweep = tmp_path / "long.yaml"
    output = tmp_path / "out"
    sweep.write_text(
        f"pipeline: {HELLO}\nset: {{source.realtime: true, source.rate_hz: 10, source.count: 600, "
        f"sink.every: 1000}}\ngrid: {{gain.gain: [1, 2, 3, 4]}}\noutput: {output}\n"
    )
    flow = subprocess.Popen(
        [sys.executable, "-m", "flowcore.cli", "sweep", str(sweep)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    deadline = time.monotonic() + 90
    while not list(output.glob("runs.partial/*/recording.mcap.partial")) and time.monotonic() < deadline:
        time.sleep(0.1)  # until a run records: it has started
    if not list(output.glob("runs.partial/*/recording.mcap.partial")):
        flow.kill()
        pytest.fail(f"no run started within 90 s: {flow.communicate()[1]}")
    return flow, output


def test_a_sweep_cut_short_leaves_the_earlier_sweep_in_its_folder_whole(tmp_path):
    """Ctrl-C of a second sweep into an earlier's folder replaced the earlier's table with one of cancelled rows:
    the cut sweep replaces nothing, its table beside its runs in runs.partial, where the next sweep says to look."""
    output = tmp_path / "out"
    earlier = flowcore.sweep(HELLO, runs=[{"gain.gain": 1.0}], overrides=FAST, output=output, progress=False)
    assert [row["status"] for row in earlier.rows] == ["ok"]
    before = _listing(output)
    flow, output = _long_sweep_recording(tmp_path)
    try:
        flow.send_signal(signal.SIGINT)
        out, err = flow.communicate(timeout=60)
    finally:
        flow.kill()
    assert flow.returncode == 130, err
    assert "sweep: replaces the earlier sweep in" in err and "(1 run and its table)" in err, err
    assert f"sweep: cut short, it replaces nothing: {output / 'runs.partial'} holds its runs and table" in err, err
    assert f"table: {output / 'runs.partial' / 'results.parquet'}; recordings: {output / 'runs.partial'}" in out, out
    assert f"recording is {output / 'runs.partial'}/RUN/recording.mcap.partial" in err, err
    _assert_nothing_writes_into(output)
    assert {name: data for name, data in _listing(output).items() if not name.startswith("runs.partial/")} == before
    cut = __import__("pandas").read_parquet(output / "runs.partial" / "results.parquet")
    assert set(cut["status"]) == {"cancelled"} and len(cut) == 4, cut
    with pytest.raises(files.WriteRefused, match=f"{output / 'runs.partial'}: holds the runs of a sweep cut short"):
        flowcore.sweep(HELLO, runs=[{}], overrides=FAST, output=output, progress=False)


def _assert_nothing_writes_into(output: Path) -> None:
    deadline = time.monotonic() + 30
    while _writing_into(output) and time.monotonic() < deadline:
        time.sleep(0.1)  # a killed run's process is gone once the kernel has reaped it
    assert not _writing_into(output), f"processes still write into the sweep's folder: {_writing_into(output)}"


CTRL_C_AND_SIGTERM = pytest.mark.parametrize(  # SIGTERM: how a cluster's scheduler (SLURM, Kubernetes) ends a job
    "signum, said, code", [(signal.SIGINT, "Ctrl-C", 130), (signal.SIGTERM, "SIGTERM", 143)], ids=["ctrl-c", "sigterm"]
)


@CTRL_C_AND_SIGTERM
def test_ctrl_c_or_sigterm_cancels_every_run_and_exits_128_plus_its_number(tmp_path, signum, said, code):
    flow, output = _long_sweep_recording(tmp_path)
    try:
        flow.send_signal(signum)
        out, err = flow.communicate(timeout=60)
    finally:
        flow.kill()
    assert flow.returncode == code, err
    assert "cancelled" in out and said in out  # the table says which runs were cut short, and by what
    assert f"flow sweep: {said} cancelled the runs not done" in err, err
    assert f"recording is {output / 'runs'}/RUN/recording.mcap.partial" in err, err
    frame = __import__("pandas").read_parquet(output / "results.parquet")
    assert set(frame["status"]) == {"cancelled"} and set(frame["error"]) == {said}, frame  # minute-long runs
    _assert_nothing_writes_into(output)


@CTRL_C_AND_SIGTERM
def test_a_second_ctrl_c_or_sigterm_while_the_runs_are_cancelled_stops_the_sweep_at_once(tmp_path, signum, said, code):
    flow, output = _long_sweep_recording(tmp_path)
    try:
        flow.send_signal(signum)
        lines = []
        while not lines or "cancelling the runs" not in lines[-1]:
            lines.append(flow.stderr.readline())
            assert lines[-1], f"flow sweep ended before it said it cancels: {lines}"
        flow.send_signal(signum)
        out, err = flow.communicate(timeout=60)
    finally:
        flow.kill()
    assert flow.returncode == code, err
    assert f"{said} while the runs were cancelled: stopped at once" in err, err
    assert f"recording is {output / 'runs.partial'}/RUN/recording.mcap.partial" in err, err  # where they are
    assert not out, out  # no table: it did not wait for one
    _assert_nothing_writes_into(output)


def _writing_into(folder: Path) -> dict[int, list[str]]:
    """The processes with a file under ``folder`` open, each with those files (Linux's /proc)."""
    holders: dict[int, list[str]] = {}
    for fd_dir in Path("/proc").glob("[0-9]*/fd"):
        try:
            opened = [os.readlink(fd) for fd in fd_dir.iterdir()]
        except OSError:  # gone, or not ours to look into
            continue
        inside = [name for name in opened if name.startswith(f"{folder}/")]
        if inside:
            holders[int(fd_dir.parent.name)] = inside
    return holders


def test_the_progress_line_counts_the_runs_done_failed_and_running(tmp_path):
    slow = {"source.realtime": True, "source.rate_hz": 20, "source.count": 200, "sink.every": 1000}  # 10 s each
    runs = [
        {"gain.gain": 1e308, "source.amplitude": 10.0, "source.realtime": False},  # fails at its first sample
        {"gain.gain": 1.0},
        {"gain.gain": 2.0},  # starts when the failed one has ended: two slow runs at once on the two CPUs
    ]
    stream = io.StringIO()
    result = sweeps.execute(sweeps.check(HELLO, runs, slow, {}, tmp_path / "sweep"), progress=True, stream=stream)
    assert [row["status"] for row in result.rows] == ["failed", "ok", "ok"], result.rows
    drawn = [re.sub(r", \d+ s$", "", line.strip()) for line in stream.getvalue().split("\r") if line.strip()]
    assert drawn[-1] == f"sweep |{'#' * 22}| 3/3 done (1 failed), 0 running", drawn
    assert f"sweep |{'#' * 7}{' ' * 15}| 1/3 done (1 failed), 2 running" in drawn, drawn
    assert stream.getvalue().endswith(" s\n") and stream.getvalue().count("\n") == 1  # one line, redrawn


def test_flow_sweep_runs_on_a_cluster_started_apart_with_its_token(tmp_path):
    """``ray start --head`` in a folder of its own (its processes stopped with it, not ``ray stop``, which stops
    every Ray on the machine); the sweep's client has the cluster's token and runs there; without it, a one-line
    refusal."""
    folder = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))  # Ray's socket paths must stay short
    env = {**os.environ, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32)}
    head = subprocess.Popen(
        ["ray", "start", "--head", "--block", "--port=0", "--num-cpus=2", "--include-dashboard=false",
         "--disable-usage-stats", f"--temp-dir={folder}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, start_new_session=True,
    )  # fmt: skip
    try:
        address = None
        for line in head.stdout:  # until Ray says how to join it: the cluster is up
            if found := re.search(r"ray start --address='([^']+)'", line):
                address = found[1]
                break
        assert address, "ray start --head did not come up"
        sweep = tmp_path / "sweep.yaml"
        sweep.write_text(
            f"pipeline: {HELLO}\nset: {{source.realtime: false, source.count: 30, sink.every: 1000}}\n"
            f"grid: {{gain.gain: [1.0, 2.0]}}\nmetrics: {{samples: sink.in, peak: 'pipelines.sweeps.hello_metrics:peak'}}\n"
            f"output: {tmp_path / 'out'}\n"
        )
        command = [sys.executable, "-m", "flowcore.cli", "sweep", str(sweep), "--address", address]
        flow = subprocess.run(command, capture_output=True, text=True, timeout=180, cwd=ROOT, env=env)
        assert flow.returncode == 0, flow.stderr
        assert "Connected to Ray cluster" in flow.stderr and "Started a local Ray" not in flow.stderr
        frame = __import__("pandas").read_parquet(tmp_path / "out" / "results.parquet")
        assert list(frame["status"]) == ["ok", "ok"] and list(frame["peak"]) == [1.0, 2.0]
        assert list(frame["samples"]) == [30, 30]
        wrong = {**env, "RAY_AUTH_TOKEN": secrets.token_hex(32)}
        flow = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=ROOT, env=wrong)
        assert flow.returncode == 2 and "Traceback" not in flow.stderr, flow.stderr
        assert f"flow sweep: cannot connect to Ray at {address}: " in flow.stderr and "token" in flow.stderr
    finally:
        head.terminate()  # ray start --block stops the processes it started
        head.wait(timeout=60)
        shutil.rmtree(folder, ignore_errors=True)


def test_flow_sweep_at_an_address_where_no_cluster_runs_says_so_at_once(tmp_path):
    """docs/python_api.md: a cluster that 'cannot be reached' is exit 2, `flow sweep: cannot connect to Ray at
    HOST:PORT: ...`, one line. The README's command with nothing listening there (a port held, not listened on):
    Ray itself retries its connection 20 times, about 40 s each, printing a warning each time."""
    cluster = next(line for line in re.findall(r"```bash\n(.*?)```", readme_section(), re.S) if "--address" in line)
    with socket.socket() as held:
        held.bind(("", 0))
        address = f"127.0.0.1:{held.getsockname()[1]}"
        command = [sys.executable, "-m", "flowcore.cli", *cluster.replace("127.0.0.1:6379", address).split()[1:]]
        flow = subprocess.run(command, capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert flow.returncode == 2 and flow.stdout == "", flow.stderr
    assert flow.stderr.startswith(f"flow sweep: cannot connect to Ray at {address}: nothing answers at "), flow.stderr
    assert "Connection refused" in flow.stderr and len(flow.stderr.splitlines()) == 1, flow.stderr
    assert sweeps._answers("ray://127.0.0.1:1") is None  # Ray Client's address: Ray's own to reach or refuse


def readme_section() -> str:
    text = (ROOT / "README.md").read_text()
    return text[text.index("## From Python") : text.index("## Writing an operator")]


def in_a_folder_of_its_own(tmp_path, monkeypatch) -> Path:
    """A working directory where the README's relative paths hold (pipelines/), and its out/ is the test's."""
    (tmp_path / "pipelines").symlink_to(ROOT / "pipelines")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_the_readmes_python_example_runs(tmp_path, monkeypatch, capsys):
    in_a_folder_of_its_own(tmp_path, monkeypatch)
    block = next(
        block for block in __import__("re").findall(r"```python\n(.*?)```", readme_section(), __import__("re").S)
    )
    scope: dict = {}
    exec(compile(block, "README.md", "exec"), scope)
    assert scope["result"].exit_code == 0 and scope["doubled"].values.shape == (40, 3)
    assert [row["status"] for row in scope["table"].rows] == ["ok", "ok"]
    assert [row["peak"] for row in scope["table"].rows] == [1.0, 2.5]  # the gain times the sine's peak
    assert list(scope["frame"].columns) == ["0", "1", "2"] and len(scope["frame"]) == 40
    printed = capsys.readouterr().out
    assert "{'hello/signal': 'Vector', 'hello/doubled': 'Vector'}" in printed


def test_the_readmes_sweep_commands_print_its_table(tmp_path, monkeypatch):
    import re

    in_a_folder_of_its_own(tmp_path, monkeypatch)
    section = readme_section()
    commands = [line for block in re.findall(r"```bash\n(.*?)```", section, re.S) for line in block.splitlines()]
    shown = re.findall(r"```\n(run .*?)```", section, re.S)[0].splitlines()
    here, cluster = commands
    assert here == "flow sweep pipelines/sweeps/hello_sweep.yaml" and "--address" in cluster
    address = ray.get_runtime_context().gcs_address  # the module's Ray, as an existing cluster
    for command in (here, cluster.replace("127.0.0.1:6379", address)):
        flow = subprocess.run(
            [sys.executable, "-m", "flowcore.cli", *command.split()[1:]], capture_output=True, text=True, timeout=300
        )
        assert flow.returncode == 0, flow.stderr + failed_logs(tmp_path / "out" / "sweeps" / "hello")
        printed = flow.stdout.splitlines()
        assert [line.rsplit(maxsplit=1)[0] for line in printed[:5]] == [
            line.rsplit(maxsplit=1)[0] for line in shown[:5]
        ]  # all but wall_s
        assert printed[5] == shown[5]


def failed_logs(output: Path) -> str:
    """Every failed run's log from a sweep's table, for an assertion's message (a run's traceback is there)."""
    table = output / sweeps.RESULTS
    if not table.exists():
        return ""
    frame = __import__("pandas").read_parquet(table)
    return "".join(f"\nrun {row.run}'s log:\n{row.log}" for row in frame.itertuples() if row.status != "ok")


def test_the_python_api_pages_sweep_file_is_the_shipped_one():
    import re

    page = (ROOT / "docs" / "python_api.md").read_text()
    assert re.findall(r"```(\w*)\n.*?```", page, re.S) == ["yaml"]  # its one block: held to the shipped file
    block = re.findall(r"```yaml\n(.*?)```", page, re.S)[0]
    assert block == (ROOT / "pipelines" / "sweeps" / "hello_sweep.yaml").read_text()


def test_the_progress_line_counts_as_running_the_cpus_in_use_at_most_the_runs_left():
    class Cluster:  # Ray's view: 2 CPUs, one of them free
        def is_initialized(self):
            return True

        def cluster_resources(self):
            return {"CPU": 2.0}

        def available_resources(self):
            return {"CPU": 1.0}

    bar = Progress(io.StringIO(), 3, Cluster(), wanted=False)
    assert "1/3 done (0 failed), 1 running" in bar.line([{"status": "ok"}, {}, {}])
    assert "2/3 done (1 failed), 1 running" in bar.line([{"status": "ok"}, {"status": "failed"}, {}])
    assert "3/3 done (1 failed), 0 running" in bar.line([{"status": "ok"}, {"status": "failed"}, {"status": "ok"}])


def test_a_second_sweep_into_the_folder_of_one_going_on_is_refused_at_its_start(tmp_path):
    """Two sweeps into one folder at once: the second's runs replaced the first's recordings under the first's
    table (and the last table written won); it is refused before it starts, the first's runs and table its own."""
    output, done = tmp_path / "sweep", {}
    live = {"source.realtime": True, "source.rate_hz": 40, "source.count": 120, "sink.every": 1000}
    first = threading.Thread(
        target=lambda: done.update(
            result=flowcore.sweep(HELLO, runs=[{"gain.gain": 1.0}], overrides=live, output=output, progress=False)
        )
    )
    first.start()
    try:
        assert wait_for(lambda: (output / "runs.partial").is_dir(), 60)
        with pytest.raises(files.WriteRefused, match=f"{output}: another sweep is writing into it now"):
            flowcore.sweep(HELLO, runs=[{"gain.gain": 7.0}], overrides=FAST, output=output, progress=False)
        assert first.is_alive()  # refused while the first went on, not after it
    finally:
        first.join(120)
    (row,) = done["result"].rows
    assert row["status"] == "ok" and row["gain.gain"] == 1.0, row
    assert {channel.key: channel.count for channel in channels(row["recording"])}["hello/signal"] == 120
    assert list(__import__("pandas").read_parquet(output / "results.parquet")["gain.gain"]) == [1.0]
    again = flowcore.sweep(HELLO, runs=[{"gain.gain": 7.0}], overrides=FAST, output=output, progress=False)
    assert [row["status"] for row in again.rows] == ["ok"]  # once it has finished, the folder is free


def test_a_sweep_whose_output_is_a_file_is_refused_at_its_start(tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    with pytest.raises(files.WriteRefused, match=f"{notes}: is a file, not a folder; give the folder"):
        flowcore.sweep(HELLO, runs=[{}], overrides=FAST, output=notes, progress=False)
    assert notes.read_text() == "my notes\n"


def _listing(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (hidden ones too), by its path in it, with its bytes."""
    return {str(path.relative_to(folder)): path.read_bytes() for path in sorted(folder.rglob("*")) if path.is_file()}


def test_a_sweep_into_the_folder_of_an_earlier_one_replaces_it_whole_once_its_runs_are_done(tmp_path, monkeypatch):
    """A second sweep into an earlier's folder wrote its runs over the earlier's one by one: the earlier's third run
    stayed beside the later's two (and a failed run's folder kept the earlier's recording) under the later's table.
    The later's runs record apart, the earlier untouched meanwhile, and take its place whole at the end."""
    monkeypatch.chdir(ROOT)
    output, done = tmp_path / "sweep", {}
    earlier = flowcore.sweep(HELLO, runs=[{"gain.gain": g} for g in (1.0, 2.0, 3.0)], overrides=FAST, output=output)
    assert [row["status"] for row in earlier.rows] == ["ok"] * 3
    before = _listing(output)
    assert sorted(name for name in before if name.endswith(".mcap")) == [f"runs/{n}/recording.mcap" for n in "012"]
    live = {"source.realtime": True, "source.rate_hz": 40, "source.count": 80, "sink.every": 1000}
    said = io.StringIO()
    later = threading.Thread(
        target=lambda: done.update(
            result=sweeps.execute(
                sweeps.check(HELLO, [{"gain.gain": 7.0}], live, {"peak": METRICS["peak"]}, output), stream=said
            )
        )
    )
    later.start()
    try:
        assert wait_for(lambda: list(output.glob("runs.partial/0/recording.mcap.partial")), 60)
        assert _listing(output / "runs") == {
            name.removeprefix("runs/"): data for name, data in before.items() if name.startswith("runs/")
        }  # the earlier sweep whole while the later goes on
        assert (output / "results.parquet").read_bytes() == before["results.parquet"]
    finally:
        later.join(120)
    assert f"sweep: replaces the earlier sweep in {output} (3 runs and its table) once" in said.getvalue()
    (row,) = done["result"].rows
    assert row["status"] == "ok" and row["peak"] == pytest.approx(7.0), row
    assert row["recording"] == str((output / "runs" / "0" / "recording.mcap").resolve())
    assert sorted(path.name for path in output.iterdir()) == ["results.parquet", "runs"]  # the earlier removed
    assert [path.name for path in (output / "runs").iterdir()] == ["0"]
    assert {channel.key: channel.count for channel in channels(row["recording"])}["hello/signal"] == 80
    assert list(__import__("pandas").read_parquet(output / "results.parquet")["gain.gain"]) == [7.0]


@pytest.mark.parametrize(
    "left, named, said",
    [
        ("runs.partial/0/recording.mcap.partial", "runs.partial", "holds the runs of a sweep cut short, which did"),
        (
            "runs/1/recording.mcap.partial",
            None,
            "a run of the earlier sweep was cut short there; save what it recorded",
        ),
        ("runs/1/notes.md", None, "is not what a sweep made"),
        ("runs/analysis.ipynb", None, "is not what a sweep made"),
        ("runs/1/recording.mcap", None, "is not what a sweep made"),  # not an MCAP recording
    ],
    ids=["killed-sweep", "cut-short-run", "user-file-in-a-run", "user-file-in-runs", "not-mcap"],
)
def test_a_sweep_refuses_at_its_start_a_folder_holding_what_it_would_lose(tmp_path, left, named, said):
    """What an earlier sweep left to recover, and a user's own file among its runs, would be lost when the new
    sweep's runs take the place of the earlier's: refused before anything starts, naming it, nothing there touched."""
    output = tmp_path / "sweep"
    (output / "runs" / "0").mkdir(parents=True)
    (output / "runs" / "0" / "recording.mcap").write_bytes(files.MCAP.magic + b"0\r\n")
    (output / left).parent.mkdir(parents=True, exist_ok=True)
    (output / left).write_bytes(files.MCAP.magic + b"0\r\n" if left.endswith(".partial") else b"my own words\n")
    before = _listing(output)
    with pytest.raises(files.WriteRefused, match=re.escape(f"{output / (named or left)}: {said}")):
        flowcore.sweep(HELLO, runs=[{}], overrides=FAST, output=output, progress=False)
    assert _listing(output) == before


@pytest.mark.parametrize("theirs", ["results.parquet", "runs/0/recording.mcap"], ids=["users-table", "ros2-bag"])
def test_a_sweep_refuses_at_its_start_a_table_or_recording_another_program_wrote(tmp_path, theirs):
    """A Parquet file was taken for the earlier sweep's table by its first bytes alone, and any MCAP file for a run's
    recording: a user's results.parquet, or a ROS 2 bag put in a run's folder, was removed with the earlier sweep.
    A sweep's table carries a mark in its metadata, a recording its writer in its header: refused, nothing touched."""
    from mcap.writer import Writer

    output = tmp_path / "sweep"
    (output / "runs" / "0").mkdir(parents=True)
    (output / "runs" / "0" / "recording.mcap").write_bytes(files.MCAP.magic + b"0\r\n")
    if theirs == "results.parquet":
        __import__("pandas").DataFrame({"subject": [1, 2], "score": [0.5, 0.7]}).to_parquet(output / theirs)
        said = "exists and is a Parquet table that flowcore did not write (its metadata has no mark of a flowcore sweep"
    else:
        with open(output / theirs, "wb") as file:
            bag = Writer(file)
            bag.start(profile="ros2", library="rosbag2")
            bag.finish()
        said = "is not what a sweep made"
    before = _listing(output)
    with pytest.raises(files.WriteRefused, match=re.escape(f"{output / theirs}: {said}")):
        flowcore.sweep(HELLO, runs=[{}], overrides=FAST, output=output, progress=False)
    assert _listing(output) == before


def test_a_file_put_among_the_earlier_runs_while_a_sweep_replaces_them_is_kept(tmp_path, monkeypatch):
    """The earlier sweep's runs were checked at the start and removed at the end: notes written into one of them
    meanwhile went with them. They are looked at again before they go; with the notes, they are kept aside."""
    monkeypatch.chdir(ROOT)
    output, done = tmp_path / "sweep", {}
    flowcore.sweep(HELLO, runs=[{"gain.gain": 1.0}], overrides=FAST, output=output, progress=False)
    live = {"source.realtime": True, "source.rate_hz": 40, "source.count": 40, "sink.every": 1000}
    said = io.StringIO()
    later = threading.Thread(
        target=lambda: done.update(result=sweeps.execute(sweeps.check(HELLO, [{}], live, {}, output), stream=said))
    )
    later.start()
    try:
        assert wait_for(lambda: list(output.glob("runs.partial/0/recording.mcap.partial")), 60)
        (output / "runs" / "0" / "notes.md").write_text("my notes\n")
    finally:
        later.join(120)
    assert [row["status"] for row in done["result"].rows] == ["ok"]
    (kept,) = output.glob("runs.replaced-*/runs/0/notes.md")
    assert kept.read_text() == "my notes\n" and f"are kept in {kept.parents[2]}, not removed" in said.getvalue()


def test_a_sweep_whose_table_cannot_be_written_puts_the_earlier_sweep_back(tmp_path, monkeypatch):
    """The earlier runs and table move aside before the new table is written: a table that fails (a full disk)
    left the earlier sweep put aside and the new runs without a table; everything goes back where it was."""
    monkeypatch.chdir(ROOT)
    output = tmp_path / "sweep"
    flowcore.sweep(HELLO, runs=[{"gain.gain": 1.0}, {"gain.gain": 2.0}], overrides=FAST, output=output, progress=False)
    before = _listing(output)

    def full_disk(rows, target):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(sweeps, "write_table", full_disk)
    with pytest.raises(OSError, match="No space left"):
        flowcore.sweep(HELLO, runs=[{"gain.gain": 7.0}], overrides=FAST, output=output, progress=False)
    assert {name: data for name, data in _listing(output).items() if not name.startswith("runs.partial/")} == before
    assert sorted(path.name for path in output.iterdir()) == ["results.parquet", "runs", "runs.partial"]
    assert [path.name for path in (output / "runs.partial").iterdir()] == ["0"]  # the new run, as a cut sweep's


def test_a_sweep_that_cannot_write_a_table_is_refused_where_it_would_replace_one(tmp_path, monkeypatch):
    """Without pandas or pyarrow a sweep writes no table: into the folder of an earlier sweep it removed the earlier
    table and left the new runs without one; it is refused at its start, the earlier sweep untouched."""
    monkeypatch.chdir(ROOT)
    output = tmp_path / "sweep"
    flowcore.sweep(HELLO, runs=[{"gain.gain": 1.0}], overrides=FAST, output=output, progress=False)
    before = _listing(output)
    monkeypatch.setattr(sweeps, "table_writer", lambda: None)
    with pytest.raises(files.WriteRefused, match=r"results\.parquet: .*cannot write a table without pandas"):
        flowcore.sweep(HELLO, runs=[{"gain.gain": 7.0}], overrides=FAST, output=output, progress=False)
    assert _listing(output) == before and sorted(path.name for path in output.iterdir()) == ["results.parquet", "runs"]


def test_a_sweep_that_replays_a_run_of_the_sweep_it_replaces_is_refused_at_its_start(tmp_path):
    """A sweep whose runs replay an earlier sweep's run from the same output replaced that recording with its own run
    0 (exit 0), and a second sweep then replayed its own output (review). Refused before anything starts, at the
    line of the override that names it."""
    output = tmp_path / "sweep"
    earlier = output / "runs" / "0" / "recording.mcap"
    earlier.parent.mkdir(parents=True)
    for path in (earlier, tmp_path / "elsewhere.mcap"):
        with flowcore.recording.RecordingWriter(path) as writer:
            writer.write("lab/x", "Scalar", b'{"value": 1.0}', 0)
    pipeline = tmp_path / "replay.yaml"
    pipeline.write_text(
        f"name: replay\noperators:\n  - {{name: replay, type: replay, params: {{path: '{tmp_path}/elsewhere.mcap', "
        f"rate: max}}}}\n"
    )
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(f"pipeline: {pipeline}\noutput: {output}\nruns:\n  - {{replay.path: '{earlier}'}}\n")
    before = _listing(output)
    with pytest.raises(sweeps.SweepError) as refused:
        sweeps.load(sweep)
    assert str(refused.value).startswith(
        f"{sweep}:4: runs replay.path: {earlier} is among the runs in {output}, which this sweep replaces"
    )
    assert _listing(output) == before


def test_a_sweep_puts_the_earlier_table_aside_before_its_runs(tmp_path, monkeypatch):
    """Killed between the two, the earlier table was left without its runs, the paths it holds pointing at nothing
    (review); the table goes first, so a kill there leaves runs without a table, which a table never describes."""
    monkeypatch.chdir(ROOT)
    output = tmp_path / "sweep"
    flowcore.sweep(HELLO, runs=[{"gain.gain": 1.0}], overrides=FAST, output=output, progress=False)
    renamed, rename = [], os.rename
    monkeypatch.setattr(
        sweeps.os, "rename", lambda source, target: (renamed.append(Path(source)), rename(source, target))
    )
    flowcore.sweep(HELLO, runs=[{"gain.gain": 2.0}], overrides=FAST, output=output, progress=False)
    assert [path.name for path in renamed] == ["results.parquet", "runs", "runs.partial"]


def test_a_ctrl_c_as_a_sweep_removes_the_one_it_replaced_leaves_it_done_and_the_rest_named(tmp_path, monkeypatch):
    """A Ctrl-C in the last step, the removal of the earlier sweep once this one is in place: the sweep said it was
    stopped, printed no table, and left the earlier sweep's remains where no later sweep named them (review)."""
    monkeypatch.chdir(ROOT)
    output, said = tmp_path / "sweep", io.StringIO()
    flowcore.sweep(HELLO, runs=[{"gain.gain": 1.0}], overrides=FAST, output=output, progress=False)

    def interrupted(path, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweeps.shutil, "rmtree", interrupted)
    result = sweeps.execute(sweeps.check(HELLO, [{"gain.gain": 2.0}], FAST, {}, output), stream=said)
    (aside,) = output.glob("runs.replaced-*")
    assert [row["status"] for row in result.rows] == ["ok"] and result.table_path == output / "results.parquet"
    assert f"what is left of it is in {aside}" in said.getvalue()
    with pytest.raises(files.WriteRefused, match=re.escape(f"{aside}: holds what a sweep put aside")):
        flowcore.sweep(HELLO, runs=[{}], overrides=FAST, output=output, progress=False)


def test_a_ctrl_c_while_a_sweeps_table_is_written_leaves_its_table_beside_its_runs(tmp_path, monkeypatch):
    """The earlier sweep is put back; the new sweep's table, lost before, is written beside its runs as a sweep cut
    short writes it, their paths in runs.partial."""
    monkeypatch.chdir(ROOT)
    output, said = tmp_path / "sweep", io.StringIO()
    flowcore.sweep(HELLO, runs=[{"gain.gain": 1.0}], overrides=FAST, output=output, progress=False)
    before, write_table = _listing(output), sweeps.write_table

    def ctrl_c_in_place(rows, target):
        if Path(target).parent == output:
            raise KeyboardInterrupt
        return write_table(rows, target)

    monkeypatch.setattr(sweeps, "write_table", ctrl_c_in_place)
    with pytest.raises(KeyboardInterrupt):
        sweeps.execute(sweeps.check(HELLO, [{"gain.gain": 2.0}], FAST, {}, output), stream=said)
    assert {name: data for name, data in _listing(output).items() if not name.startswith("runs.partial/")} == before
    table = __import__("pandas").read_parquet(output / "runs.partial" / "results.parquet")
    assert list(table["recording"]) == [str((output / "runs.partial" / "0" / "recording.mcap").resolve())]
    assert f"this sweep's runs and table are in {(output / 'runs.partial').resolve()}" in said.getvalue()


def test_a_ctrl_c_as_the_earlier_runs_move_aside_leaves_a_table_that_names_the_runs_where_they_are(
    tmp_path, monkeypatch
):
    """Stopped before the rows' paths were moved to runs/, the rollback moved them back all the same: runs.partial
    became runs.partial.partial in the table kept beside the runs (review)."""
    monkeypatch.chdir(ROOT)
    output, said = tmp_path / "sweep", io.StringIO()
    flowcore.sweep(HELLO, runs=[{"gain.gain": 1.0}], overrides=FAST, output=output, progress=False)
    renames, rename = [], os.rename

    def ctrl_c_at_the_second(source, target):
        renames.append(source)
        if len(renames) == 2:  # the earlier runs, after the earlier table
            raise KeyboardInterrupt
        rename(source, target)

    monkeypatch.setattr(sweeps.os, "rename", ctrl_c_at_the_second)
    with pytest.raises(KeyboardInterrupt):
        sweeps.execute(sweeps.check(HELLO, [{"gain.gain": 2.0}], FAST, {}, output), stream=said)
    table = __import__("pandas").read_parquet(output / "runs.partial" / "results.parquet")
    assert list(table["recording"]) == [str((output / "runs.partial" / "0" / "recording.mcap").resolve())]
    assert "the earlier sweep is as it was" in said.getvalue()


def test_a_file_put_at_the_table_while_a_sweep_writes_it_is_kept_and_so_is_the_earlier_table(tmp_path, monkeypatch):
    """The table's commit refuses a file that came to its path meanwhile and keeps it; the rollback then renamed the
    earlier table over it (review). The earlier table stays put aside, said, and the earlier runs come back."""
    monkeypatch.chdir(ROOT)
    output, said = tmp_path / "sweep", io.StringIO()
    flowcore.sweep(HELLO, runs=[{"gain.gain": 1.0}], overrides=FAST, output=output, progress=False)
    earlier_runs, write_table = _listing(output / "runs"), sweeps.write_table
    theirs = b"PAR1 a user's own table"

    def theirs_put_there(rows, target):
        if Path(target).parent == output:
            Path(target).write_bytes(theirs)
        return write_table(rows, target)

    monkeypatch.setattr(sweeps, "write_table", theirs_put_there)
    with pytest.raises(files.WriteRefused, match="it was put there while this command wrote"):
        sweeps.execute(sweeps.check(HELLO, [{"gain.gain": 2.0}], FAST, {}, output), stream=said)
    (aside,) = output.glob("runs.replaced-*")
    assert (output / "results.parquet").read_bytes() == theirs and (aside / "results.parquet").is_file()
    assert _listing(output / "runs") == earlier_runs
    assert f"the earlier sweep's results.parquet stay in {aside}" in said.getvalue()
