"""The `flow` command as a user types it: exit codes, messages, signals, groups, plugins."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from importlib.metadata import entry_points
from pathlib import Path

import pytest

import flowcore
from conftest import client_of, pip_install, wait_for
from flowcore import bus, cli, pipeline, registry
from flowcore.cli import running
from flowcore.runtime.runs import presence_prefix

ROOT = Path(__file__).resolve().parent.parent


def flow(*args: str, timeout: float = 60, env: dict | None = None, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "flowcore.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        env=env,
        **kwargs,
    )


def flow_process(*args: str, **kwargs) -> subprocess.Popen:
    """``flow *args`` started in the background from the repository root, stdout and stderr piped as text unless
    ``kwargs`` say otherwise."""
    pipes = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, "text": True}
    return subprocess.Popen([sys.executable, "-m", "flowcore.cli", *args], cwd=ROOT, **{**pipes, **kwargs})


def pipeline_file(tmp_path, name: str, namespace: str, *operators: str) -> Path:
    """The pipeline ``name`` in ``namespace`` with ``operators`` (YAML flow mappings), written to ``<name>.yaml``."""
    path = tmp_path / f"{name}.yaml"
    path.write_text(f"name: {name}\nnamespace: {namespace}\noperators:\n" + "".join(f"  - {op}\n" for op in operators))
    return path


def test_hello_pipeline_runs_and_prints_a_summary():
    result = flow("run", "pipelines/hello.yaml")
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("hello/doubled @") == 10
    assert "operator" in result.stderr and "gain" in result.stderr and "p99 us" in result.stderr


def test_validate_reports_every_problem_and_exits_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: bad\noperators:\n  - {name: a, type: generatr}\n  - {name: b, type: print, inputs: {in: z}}\n"
    )
    result = flow("validate", str(bad), "pipelines/hello.yaml")
    assert result.returncode == 2
    assert f"{bad}:3: operator 'a': unknown operator type 'generatr'" in result.stderr
    assert "an operator of your own package is known once the package" in result.stderr  # its likely cause
    assert f"{bad}:4: operator 'b' input 'in': nothing publishes key 'z'" in result.stderr
    assert "pipelines/hello.yaml: ok" in result.stdout


def test_run_refuses_an_invalid_pipeline_with_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\noperators: [{name: a, type: generator, params: {rate_hz: 0}}]\n")
    result = flow("run", str(bad))
    assert result.returncode == 2 and "parameter 'rate_hz'" in result.stderr and "nothing was started" in result.stderr


def test_unknown_group_is_a_usage_error():
    result = flow("run", "pipelines/hello.yaml", "--group", "nope")
    assert result.returncode == 2 and "no group nope; its groups: main" in result.stderr


def test_usage_error_exits_2():
    assert flow("frobnicate").returncode == 2


@pytest.mark.parametrize(
    "args, message",
    [
        (["hz", "x/**", "--window", "0"], "argument --window: '0' is not a positive number"),
        (["echo", "x/**", "--duration", "-1"], "argument --duration: '-1' is not a positive number"),
        (
            ["record", "x/**", "-o", "x.mcap", "--count", "0"],
            "argument --count: '0' is not a whole number of at least 1",
        ),
        (
            ["replay", "x.mcap", "--rate", "nan"],
            "argument --rate: 'nan' is no rate: give a factor of real time (1.0) or max",
        ),
    ],
)
def test_numbers_that_make_no_sense_are_usage_errors(args, message, capsys):
    with pytest.raises(SystemExit) as exited:  # before: a ZeroDivisionError in a thread, a busy loop, no limit
        cli.main(args)
    assert exited.value.code == 2 and message in capsys.readouterr().err


def test_version_names_flowcore_and_its_version():
    result = flow("--version")
    assert result.returncode == 0 and result.stdout.strip() == f"flow (flowcore) {flowcore.__version__}"


@pytest.mark.parametrize(
    "flags, said",
    [
        (
            ["--spawn", "--screenshot", "x.png"],
            "--spawn sends the views to a viewer and saves no .rrd, which --screenshot",
        ),
        (
            ["--connect", "rerun+http://127.0.0.1:9/relay", "-o", "{tmp}/x.rrd"],
            "--connect sends the views to a viewer and",
        ),
    ],
    ids=["spawn and screenshot", "connect and -o"],
)
def test_view_flags_that_save_nothing_to_picture_are_refused_before_anything_is_read(tmp_path, flags, said):
    """--spawn and --connect save no .rrd, which -o names and --screenshot pictures: refused with the fix before
    the recording is read (the screenshot was refused after the whole conversion, -o ignored)."""
    missing = tmp_path / "not-there.mcap"  # read, it would be refused as missing
    result = flow("view", str(missing), *(flag.format(tmp=tmp_path) for flag in flags))
    assert result.returncode == 2, result.stderr
    assert said in result.stderr and f"leave out {flags[0]}" in result.stderr, result.stderr
    assert list(tmp_path.iterdir()) == []


def test_view_spawn_without_a_display_suggests_what_flow_view_takes(tmp_path):
    env = {name: value for name, value in os.environ.items() if name not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = flow("view", "recordings/teaching.mcap", "--spawn", env=env)
    assert result.returncode == 2 and "flow view --spawn needs a display" in result.stderr
    assert "leave --spawn out to write recordings/teaching.rrd" in result.stderr and "--connect URL" in result.stderr
    assert "save PATH" not in result.stderr and "serve" not in result.stderr  # flow run's modes, not flow view's
    assert not (ROOT / "recordings" / "teaching.rrd").exists()


def test_inspect_exits_0_on_a_complete_file_1_on_a_cut_or_damaged_one_and_2_on_an_unreadable_one(tmp_path):
    """As its --help says; before, a cut file exited 0 like a whole one."""
    data = (ROOT / "recordings" / "teaching.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    (tmp_path / "damaged.mcap").write_bytes(data[:5000] + bytes(b ^ 0xFF for b in data[5000:5100]) + data[5100:])
    (tmp_path / "notes.txt").write_text("not a recording")
    assert flow("inspect", "recordings/teaching.mcap").returncode == 0
    for name, state in (("cut.mcap", "INCOMPLETE: cut at byte"), ("damaged.mcap", "DAMAGED at byte")):
        result = flow("inspect", str(tmp_path / name))
        assert result.returncode == 1 and state in result.stdout and "messages over" in result.stdout, result
    assert flow("inspect", str(tmp_path / "notes.txt")).returncode == 2
    assert "0 the file is complete, 1 it is cut short or damaged" in " ".join(flow("inspect", "--help").stdout.split())


def test_the_operator_listing_imports_no_operator_module_nor_torch_or_mujoco():
    """`flow operators` reads each entry point's docstring from its module's source: before, it imported every
    operator, and torch, MuJoCo, Pinocchio with them (seconds)."""
    heavy = ("torch", "mujoco", "pinocchio", "scipy", "numba", "operators.swivel.in_dcnn_op")
    code = (
        f"import sys; from flowcore import cli; cli.main(['operators']); "
        f"print('imported:', [m for m in {heavy!r} if m in sys.modules], file=sys.stderr)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert result.returncode == 0 and result.stderr.strip() == "imported: []", result.stderr
    listed = dict(line.split(None, 1) for line in result.stdout.splitlines())
    assert listed.keys() == {entry.name for entry in entry_points(group=registry.GROUP)}  # (this process has more)
    for name, line in listed.items():  # the line the class itself gives
        assert line == running.first_sentence(registry.resolve(name).__doc__), name


def test_operators_lists_and_describes():
    listing = flow("operators")
    assert listing.returncode == 0 and "generator" in listing.stdout and "print" in listing.stdout
    detail = flow("operators", "generator")
    assert detail.returncode == 0
    assert "rate_hz" in detail.stdout and "default 100.0" in detail.stdout and "sample rate, Hz" in detail.stdout
    assert "outputs: out (Vector)" in detail.stdout
    assert "rate_hz: float, > 0, <= 10000000.0, default 100.0" in detail.stdout  # its limits, which it refuses past
    for line in listing.stdout.splitlines():  # each a whole sentence, or whole clauses of one: never cut mid-clause
        assert line.endswith((".", " ...")) and len(line) <= 17 + 100 + 4, line
    missing = flow("operators", "generatr")
    assert missing.returncode == 2 and "did you mean 'generator'" in missing.stderr


def live_pipeline(tmp_path, namespace: str, count: int = 100000, extra: str = "") -> Path:
    return pipeline_file(
        tmp_path,
        "live",
        namespace,
        f"{{name: gen, type: generator, params: {{message: Scalar, rate_hz: 50, count: {count}, realtime: true}}, outputs: {{out: x}}}}",
        f"{{name: sink, type: print, params: {{every: 1000}}, inputs: {{in: x}} {extra}}}",
    )


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_a_run_cleanly_within_two_seconds(tmp_path, namespace, signum):
    process = flow_process("run", str(live_pipeline(tmp_path, namespace)))
    assert process.stdout.readline().startswith(f"{namespace}/x @ ")  # it runs
    sent = time.monotonic()
    process.send_signal(signum)
    out, err = process.communicate(timeout=10)
    assert time.monotonic() - sent < 2.0
    assert process.returncode == 128 + signum, err  # 130, 143: a script can tell it from a finished run
    assert "sink" in err and "generator" in err  # the summary still prints


def closed_pipe() -> int:
    """The writing end of a pipe whose reader has already gone, as `| head` leaves it once it has its lines."""
    read, write = os.pipe()
    os.close(read)
    return write


@pytest.mark.parametrize(
    "args",
    [
        ["operators"],
        ["inspect", "recordings/swivel.mcap"],
        ["run", "pipelines/hello.yaml"],
        ["run", "pipelines/hello.yaml", "--spawn-groups"],
    ],
)
def test_a_closed_stdout_ends_a_command_quietly_with_141(args):
    write = closed_pipe()
    try:
        result = subprocess.run(
            [sys.executable, "-m", "flowcore.cli", *args],
            stdout=write,
            stderr=subprocess.PIPE,
            text=True,
            timeout=60,
            cwd=ROOT,
        )
    finally:
        os.close(write)
    assert result.returncode == 128 + signal.SIGPIPE, result.stderr
    assert "Traceback" not in result.stderr and "BrokenPipe" not in result.stderr and "Broken pipe" not in result.stderr
    if args[0] == "run":
        assert "operator" in result.stderr and "sink" in result.stderr  # its summary, on stderr


def test_echo_into_a_closed_stdout_ends_quietly_with_141(namespace):
    session = bus.open_session()
    publisher = session.declare_publisher(f"{namespace}/plain")
    write = closed_pipe()
    echo = flow_process("echo", f"{namespace}/**", stdout=write)
    os.close(write)
    try:
        assert wait_for(lambda: publisher.matching_status.matching, 20), "flow echo never subscribed"
        publisher.put(b"for nobody")
        err = echo.communicate(timeout=20)[1]
    finally:
        echo.kill()
        session.close()
    assert echo.returncode == 128 + signal.SIGPIPE and err == "", err


def test_a_recording_inside_a_file_says_that_the_parent_is_a_file(tmp_path):
    (tmp_path / "notes.txt").write_text("")
    result = flow("run", "pipelines/hello.yaml", "--record", str(tmp_path / "notes.txt" / "x.mcap"))
    assert result.returncode == 2
    assert f"{tmp_path / 'notes.txt'} is a file, not a folder; give a path in a folder" in result.stderr


@pytest.mark.parametrize("command", ["echo", "hz"])
def test_a_bad_key_expression_is_told_without_zenohs_source_path(command):
    result = flow(command, "a//b", "--duration", "1")
    assert result.returncode == 2
    assert f"flow {command}: 'a//b' is not a valid Zenoh key expression (Invalid Key Expr" in result.stderr
    assert ".rs:" not in result.stderr and "cargo" not in result.stderr


@pytest.mark.parametrize(
    "flags", [["--spawn"], ["--connect", "rerun+http://127.0.0.1:9876/relay"], ["-o", "other.rrd"]]
)
def test_view_of_an_rrd_refuses_what_only_a_recording_can_do(tmp_path, flags):
    rrd = tmp_path / "views.rrd"
    rrd.write_bytes(b"")
    result = flow("view", str(rrd), *flags)
    assert result.returncode == 2
    assert f"{flags[0]} converts a .mcap recording; an .rrd is Rerun's own file: open it with `rerun {rrd}`" in (
        result.stderr
    )
    assert not (ROOT / "other.rrd").exists()


def test_echo_and_hz_see_a_running_pipeline(tmp_path, namespace):
    process = flow_process("run", str(live_pipeline(tmp_path, namespace)))
    try:
        assert process.stdout.readline().startswith(f"{namespace}/x @ ")  # it runs
        echo = flow("echo", f"{namespace}/**", "--count", "5", timeout=30)
        assert echo.returncode == 0, echo.stderr
        lines = echo.stdout.strip().splitlines()
        assert len(lines) == 5 and all(line.startswith(f"{namespace}/x @ ") and "[Scalar]" in line for line in lines)
        hz = flow("hz", f"{namespace}/x", "--duration", "2.5", timeout=30)
        rates = [float(line.split(": ")[1].split()[0]) for line in hz.stdout.splitlines() if line.startswith(namespace)]
        assert rates and 35 < rates[-1] < 65, hz.stdout
    finally:
        process.send_signal(signal.SIGINT)
        process.communicate(timeout=10)


def publishing(namespace: str, keys: list[str], rate_hz: float | None = None, late_s: float | None = None):
    """Threads that put plain samples on ``keys`` (as fast as they can, or each at ``rate_hz`` on the wall clock)
    until the returned stop function is called, which closes the session; with ``late_s``, each begins that long
    after a subscriber matches its key (a key that begins part-way through a listener's first second).
    ``first_put`` gets each key's time (monotonic) of its first put."""
    session = bus.open_session()
    stopped = threading.Event()
    publishing.first_put = {}

    def put(key: str) -> None:
        publisher = session.declare_publisher(f"{namespace}/{key}")
        if late_s is not None:
            wait_for(lambda: stopped.is_set() or publisher.matching_status.matching, 30)
            stopped.wait(late_s)
        start = time.monotonic()
        for index in range(1_000_000):
            if stopped.is_set():
                return
            if rate_hz is not None:
                stopped.wait(max(0.0, start + index / rate_hz - time.monotonic()))
            publishing.first_put.setdefault(key, time.monotonic())
            publisher.put(b"x")

    threads = [threading.Thread(target=put, args=(key,)) for key in keys]
    for thread in threads:
        thread.start()

    def stop() -> None:
        stopped.set()
        for thread in threads:
            thread.join()
        session.close()

    return stop


def test_echo_count_on_a_wildcard_prints_exactly_that_many(namespace):
    """Three keys put as fast as they can: before, the samples that came while the count was being reached, and
    until the subscriber was undeclared, were printed too."""
    stop = publishing(namespace, ["a", "b", "c"])
    try:
        echo = flow("echo", f"{namespace}/**", "--count", "5", timeout=30)
    finally:
        stop()
    assert echo.returncode == 0, echo.stderr
    assert len(echo.stdout.splitlines()) == 5, echo.stdout


@pytest.mark.parametrize("command", ["echo", "hz"])
def test_echo_and_hz_on_a_key_nobody_publishes_say_so_and_listen_on(namespace, command):
    result = flow(command, f"{namespace}/nobody", "--duration", "1.5", timeout=30)
    assert result.returncode == 0 and result.stdout == ""
    assert "brings nothing for a second is said once on stderr" in " ".join(flow(command, "--help").stdout.split())
    assert result.stderr == (
        f"flow {command}: nothing on '{namespace}/nobody' for 1 s: nobody publishes it yet (a "
        f"pipeline's keys begin with its namespace; `flow echo '**'` shows every key); still "
        f"listening, Ctrl-C stops\n"
    )


def test_record_on_a_key_nobody_publishes_says_so_as_echo_does(namespace, tmp_path):
    """flow record heard nothing and said nothing until its end's '0 samples on 0 keys'."""
    result = flow("record", f"{namespace}/nobody", "-o", str(tmp_path / "r.mcap"), "--duration", "1.5", timeout=30)
    assert result.returncode == 0, result.stderr
    assert f"flow record: nothing on '{namespace}/nobody' for 1 s: nobody publishes it yet" in result.stderr


def test_hz_reports_a_key_once_it_was_heard_for_a_whole_window(namespace):
    """A key put at 50 Hz from half a second after `flow hz` subscribes: its first rate comes a whole window (1 s)
    after its first sample, and every rate is over a window it was heard for (before, the first came at the end of
    the window the key began in, which it had heard only in part)."""
    hz = flow_process("hz", f"{namespace}/x", "--duration", "4.5")
    stop = publishing(namespace, ["x"], rate_hz=50, late_s=0.5)
    try:
        lines = [(time.monotonic(), line) for line in hz.stdout]  # each as it comes
        hz.wait(30)
    finally:
        hz.kill()
        stop()
    assert hz.returncode == 0 and len(lines) >= 2, lines
    assert lines[0][0] >= publishing.first_put["x"] + 1.0, (lines, publishing.first_put)
    assert all(42 <= float(line.split(": ")[1].split()[0]) <= 58 for _, line in lines), lines


def test_echo_shows_a_plain_zenoh_clients_sample_at_its_zenoh_time(namespace):
    session = bus.open_session()
    publisher = session.declare_publisher(f"{namespace}/plain")
    echo = flow_process("echo", f"{namespace}/**", "--count", "1")
    try:
        assert wait_for(lambda: publisher.matching_status.matching, 20), "flow echo never subscribed"
        sent_s = time.time()
        publisher.put(b"no header")
        out, err = echo.communicate(timeout=20)
    finally:
        echo.kill()  # when it never got the sample; a no-op once it has exited
        session.close()
    key, rest = out.strip().split(" @ ")
    assert echo.returncode == 0 and key == f"{namespace}/plain", err
    assert abs(float(rest.split()[0]) - sent_s) < 5 and rest.endswith(": no header")


def test_groups_split_a_pipeline_over_two_processes(tmp_path, namespace, router):
    path = pipeline_file(
        tmp_path,
        "split",
        namespace,
        "{name: gen, type: generator, group: sensors, params: {message: Scalar, count: 500, waveform: ramp}, outputs: {out: x}}",
        "{name: triple, type: map, group: compute, params: {message: Scalar, gain: 3}, inputs: {in: x}, outputs: {out: y}}",
        "{name: sink, type: print, group: compute, params: {every: 100}, inputs: {in: y}}",
    )
    # the consumer group starts second; the source group waits for it, so nothing is lost
    sensors = flow_process("run", str(path), "--group", "sensors", "--connect", router)
    session = client_of(router)
    try:  # the source's group is up first: its operator's token says so
        ready = f"{presence_prefix(pipeline.load(path))}/ready/gen"
        assert wait_for(lambda: list(session.liveliness().get(ready, timeout=0.5)), 30), "group sensors never came up"
    finally:
        session.close()
    compute = flow("run", str(path), "--group", "compute", "--connect", router, timeout=60)
    out, err = sensors.communicate(timeout=30)
    assert sensors.returncode == 0, err
    assert compute.returncode == 0, compute.stderr
    values = [float(line.rsplit(":", 1)[1].rstrip("}")) for line in compute.stdout.splitlines()]
    assert values == pytest.approx([3 * i / 499 for i in (0, 100, 200, 300, 400)])
    summary = [line.split() for line in compute.stderr.splitlines() if line.startswith("triple")]
    assert summary and summary[0][2:5] == ["500", "500", "0"]


def test_a_group_whose_producer_is_killed_exits_1_saying_so(tmp_path, namespace, router):
    path = pipeline_file(
        tmp_path,
        "killed",
        namespace,
        "{name: gen, type: generator, group: sensors, params: {message: Scalar, count: 100000, rate_hz: 50, realtime: true}, outputs: {out: x}}",
        "{name: sink, type: print, group: compute, inputs: {in: x}}",
    )
    run = [sys.executable, "-m", "flowcore.cli", "run", str(path), "--group"]
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    sensors = subprocess.Popen(run + ["sensors", "--connect", router], cwd=ROOT, **quiet)
    compute = subprocess.Popen(
        run + ["compute", "--connect", router], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert compute.stdout.readline().startswith(f"{namespace}/x @ ")  # (it may not have seen gen's token yet)
        sensors.kill()
        out, err = compute.communicate(timeout=20)
    finally:
        sensors.kill()
        compute.kill()
    assert compute.returncode == 1
    assert f"operator 'gen': went away before the end of stream of {namespace}/x" in err


def test_a_third_party_package_adds_an_operator(tmp_path, namespace):
    package = tmp_path / "src"
    (package / "labops").mkdir(parents=True)
    (package / "labops" / "__init__.py").write_text(
        textwrap.dedent("""\
        from flowcore import Operator, Params, Field

        class NegateParams(Params):
            scale: float = Field(1.0, description="multiplies the negated value")

        class Negate(Operator):
            \"\"\"Negates a Scalar.\"\"\"
            inputs = {"in": "Scalar"}
            outputs = {"out": "Scalar"}
            Params = NegateParams

            def on_sample(self, port, sample):
                self.emit("out", {"value": -self.params.scale * sample.data["value"]})
        """)
    )
    (package / "pyproject.toml").write_text(
        textwrap.dedent("""\
        [build-system]
        requires = ["setuptools>=61"]
        build-backend = "setuptools.build_meta"
        [project]
        name = "labops"
        version = "0.0.1"
        [project.entry-points."flowcore.operators"]
        negate = "labops:Negate"
        """)
    )
    target = tmp_path / "site"
    pip_install(package, target)
    path = pipeline_file(
        tmp_path,
        "plugin",
        namespace,
        "{name: gen, type: generator, params: {message: Scalar, count: 3, waveform: ramp, amplitude: 2}, outputs: {out: x}}",
        "{name: neg, type: negate, params: {scale: 10}, inputs: {in: x}, outputs: {out: y}}",
        "{name: sink, type: print, inputs: {in: y}}",
    )
    env = {**os.environ, "PYTHONPATH": str(target)}
    assert "negate" in flow("operators", env=env).stdout
    result = flow("run", str(path), env=env)
    assert result.returncode == 0, result.stderr
    assert [line.split(": ", 1)[1] for line in result.stdout.splitlines()] == [
        '{"value":-0.0}',
        '{"value":-10.0}',
        '{"value":-20.0}',
    ]


def test_the_flow_command_run_in_a_program_puts_back_the_signal_handlers_it_set(tmp_path):
    """flow view, recover and import stop on SIGTERM and SIGHUP as on Ctrl-C; run as cli.main() inside another
    program (a test, a notebook) they left their handler, and the program's next SIGTERM raised in it."""
    import signal

    held = {signum: signal.getsignal(signum) for signum in (signal.SIGTERM, signal.SIGHUP)}
    assert cli.main(["recover", str(tmp_path / "none.mcap"), str(tmp_path / "out.mcap")]) == 2
    assert {signum: signal.getsignal(signum) for signum in held} == held
