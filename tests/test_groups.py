"""Groups on their own processes, as on machines of their own: met through `flow router`, run by one supervisor."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path
from typing import Callable

import pytest
from test_cli import flow
from test_live_streams import WITH_TEST_OPERATORS

from conftest import client_of, load_text, meeting_at, unavailable, wait_for
from flowcore import bus, pipeline, recording
from flowcore.runtime import Runtime
from flowcore.runtime.runs import presence_prefix
from flowcore.runtime.supervisor import Supervisor, restart_delay

ROOT = Path(__file__).resolve().parent.parent
FLOW = [sys.executable, "-m", "flowcore.cli"]


def three_groups(
    tmp_path: Path,
    namespace: str,
    recorded: str,
    count: int = 300,
    extra: str = "",
    source: str = "",
    every: int = 100000,
) -> Path:
    """A source, a learner-like map and a recorded sink, each in a group of its own (the sink's records y);
    ``source``: more of the generator's parameters."""
    path = tmp_path / f"{namespace}.yaml"
    path.write_text(
        textwrap.dedent(f"""\
        name: three
        namespace: {namespace}
        record: {{path: {recorded}, keys: [y]}}
        {extra}
        operators:
          - {{name: gen, type: generator, group: sensors, params: {{message: Scalar, count: {count}, waveform: ramp{source}}}, outputs: {{out: x}}}}
          - {{name: learner, type: map, group: learner, params: {{message: Scalar, gain: 3}}, inputs: {{in: x}}, outputs: {{out: y}}}}
          - {{name: sink, type: print, group: main, params: {{every: {every}}}, inputs: {{in: y}}}}
        """)
    )
    return path


def recorded(path: Path) -> list[tuple[str, int, bytes]]:
    return [(message.key, message.time_ns, message.payload) for message in recording.read(path)]


def start_router(listen: str = "tcp/127.0.0.1:0", *flags: str, within: tuple = ()) -> tuple[subprocess.Popen, str, str]:
    """`flow router` listening on ``listen`` (by default a free loopback port) with ``flags``, run by the command
    ``within`` (as `ip netns exec NAME`); the endpoint it says it listens on, and the whole line that says so (the
    router is killed when that line is not the one expected)."""
    router = subprocess.Popen(
        [*within, *FLOW, "router", "--listen", listen, *flags],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    line = router.stdout.readline()
    given = listen.removesuffix("0") if listen.endswith(":0") else listen  # port 0: whichever port it was given
    if not line.startswith(f"flow router: listening on {given}"):
        router.kill()
        raise AssertionError((line, router.stderr.read()))
    return router, line.split()[4].rstrip(";"), line


def run_alone(tmp_path: Path, namespace: str) -> list[tuple[str, int, bytes]]:
    """What the three groups record run in one process, in ``namespace``."""
    path = tmp_path / "alone.mcap"
    one = flow("run", str(three_groups(tmp_path, namespace, path)), timeout=60)
    assert one.returncode == 0, one.stderr
    return recorded(path)


def in_namespace(messages: list[tuple[str, int, bytes]], namespace: str, other: str) -> list[tuple[str, int, bytes]]:
    return [(key.replace(namespace, other), time_ns, payload) for key, time_ns, payload in messages]


def run_connected(path: Path, groups: dict[str, tuple[list[str], str]]) -> None:
    """Run each group of ``path`` behind its command prefix (none, or `ip netns exec HOST`) with ``--connect`` to its
    endpoint, side by side; every one must finish with 0."""
    processes: dict[str, subprocess.Popen] = {}
    try:
        for group, (prefix, endpoint) in groups.items():
            processes[group] = subprocess.Popen(
                [*prefix, *FLOW, "run", str(path), "--group", group, "--connect", endpoint],
                cwd=ROOT,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                text=True,
            )
        errors = {group: process.communicate(timeout=60)[1] for group, process in processes.items()}
        assert all(process.returncode == 0 for process in processes.values()), errors
    finally:
        for process in processes.values():
            process.kill()


def test_three_groups_through_the_router_record_what_one_process_records(tmp_path, namespace):
    expected = run_alone(tmp_path, namespace)
    assert len(expected) == 300
    split = tmp_path / "split.mcap"
    # gossip off: each group meets only the router, as on machines whose loopback the others cannot reach
    path = three_groups(tmp_path, namespace + "s", split, extra="zenoh: {scouting: {gossip: {enabled: false}}}")
    router, endpoint, _ = start_router()
    try:
        run_connected(path, {group: ([], endpoint) for group in ("main", "learner", "sensors")})
    finally:
        router.send_signal(signal.SIGINT)
        router_err = router.communicate(timeout=10)[1]
    assert router.returncode == 0 and "Traceback" not in router_err, router_err  # Ctrl-C is how it ends
    assert recorded(split) == in_namespace(expected, namespace, namespace + "s")


def sh(*command: str) -> None:
    subprocess.run(command, check=True, capture_output=True, timeout=30)


@pytest.fixture
def hosts():
    """Four network namespaces, each a host of its own: a router's, and three whose only link is a veth pair to the
    router's (10.77.N.2 to its 10.77.N.1), which does not forward between them; the names of the four, and the
    router's address on each link."""
    if os.geteuid() != 0:
        unavailable("network namespaces need root")
    tag = f"fc{os.getpid() % 100000}"
    names = [f"{tag}r", f"{tag}a", f"{tag}b", f"{tag}c"]
    made: list[str] = []
    try:
        for name in names:
            sh("ip", "netns", "add", name)
            made.append(name)
            sh("ip", "-n", name, "link", "set", "lo", "up")
        for index, name in enumerate(names[1:], 1):
            near, far = f"{name}x", f"{name}y"  # the router's end and the host's
            sh("ip", "link", "add", near, "netns", names[0], "type", "veth", "peer", "name", far, "netns", name)
            sh("ip", "-n", names[0], "addr", "add", f"10.77.{index}.1/24", "dev", near)
            sh("ip", "-n", name, "addr", "add", f"10.77.{index}.2/24", "dev", far)
            sh("ip", "-n", names[0], "link", "set", near, "up")
            sh("ip", "-n", name, "link", "set", far, "up")
    except (subprocess.CalledProcessError, FileNotFoundError) as error:
        for name in made:
            subprocess.run(["ip", "netns", "del", name], capture_output=True)
        unavailable(f"this machine does not allow network namespaces and veth pairs: {error}")
    yield names
    for name in made:
        subprocess.run(["ip", "netns", "del", name], capture_output=True)


def test_three_groups_on_three_hosts_meet_through_the_router_on_a_fourth(tmp_path, namespace, hosts):
    expected = run_alone(tmp_path, namespace)
    split = tmp_path / "hosts.mcap"
    path = three_groups(tmp_path, namespace + "h", split)
    router, _, said = start_router("tcp/0.0.0.0:7447", within=("ip", "netns", "exec", hosts[0]))
    try:
        assert "--connect tcp/<this machine's address>:7447`" in said  # every interface is no address to connect to
        run_connected(
            path,
            {
                group: (["ip", "netns", "exec", host], f"tcp/10.77.{index}.1:7447")
                for index, (group, host) in enumerate(zip(("main", "learner", "sensors"), hosts[1:]), 1)
            },
        )
    finally:
        router.send_signal(signal.SIGINT)
        router.communicate(timeout=10)
    assert recorded(split) == in_namespace(expected, namespace, namespace + "h")


def test_router_refuses_what_is_no_endpoint():
    result = flow("router", "--listen", "localhost", timeout=30)
    assert result.returncode == 2 and "'localhost' is no Zenoh endpoint: write PROTOCOL/HOST:PORT" in result.stderr


class Spawned:
    """`flow run --spawn-groups` in a process, its lines of output and their arrival times read as they come."""

    def __init__(self, path: Path, *more: str):
        """``more``: further words of its command line."""
        self.process = subprocess.Popen(
            [*FLOW, "run", str(path), "--spawn-groups", *more],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.out: list[tuple[float, str]] = []
        self.err: list[tuple[float, str]] = []
        self.readers = [
            threading.Thread(target=self._read, args=(stream, lines), daemon=True)
            for stream, lines in ((self.process.stdout, self.out), (self.process.stderr, self.err))
        ]
        for reader in self.readers:
            reader.start()

    @staticmethod
    def _read(stream, lines: list) -> None:
        for line in stream:
            lines.append((time.monotonic(), line.rstrip("\n")))

    def wait_line(self, lines: list, pattern: str, timeout: float = 30) -> tuple[float, str]:
        """The first line that matches ``pattern``, and when it came."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if found := next(((at, line) for at, line in lines if re.search(pattern, line)), None):
                return found
            time.sleep(0.01)
        self.process.kill()
        pytest.fail(f"no line matched {pattern!r}: {[line for _, line in self.err]}")

    def pid(self, group: str) -> int:
        return int(self.wait_line(self.err, f"^group {group}: started, pid ")[1].split()[-1])

    def finish(self) -> str:
        """Its stderr, once it has exited (within a minute)."""
        try:
            self.process.wait(60)
        finally:
            self.process.kill()
        for reader in self.readers:
            reader.join(10)
        return "\n".join(line for _, line in self.err)


def test_spawn_groups_runs_every_group_under_one_summary_and_records_what_one_process_does(tmp_path, namespace):
    expected, spawned = run_alone(tmp_path, namespace), tmp_path / "spawned.mcap"
    run = Spawned(three_groups(tmp_path, namespace + "s", spawned))
    err = run.finish()
    assert run.process.returncode == 0, err
    assert err.count("operator  type") == 1  # one table for the pipeline, its rows in the pipeline's order
    assert [line.split()[0] for line in err.splitlines() if line.split()[:1] in (["gen"], ["learner"], ["sink"])] == [
        "gen",
        "learner",
        "sink",
    ]
    assert recorded(spawned) == in_namespace(expected, namespace, namespace + "s")


def test_spawn_groups_meet_through_a_router_with_connect(tmp_path, namespace):
    spawned = tmp_path / "spawned.mcap"
    path = three_groups(tmp_path, namespace, spawned, extra="zenoh: {scouting: {gossip: {enabled: false}}}")
    router, endpoint, _ = start_router()
    try:
        result = flow("run", str(path), "--spawn-groups", "--connect", endpoint, timeout=60)
    finally:
        router.send_signal(signal.SIGINT)
        router.communicate(timeout=10)
    assert result.returncode == 0, result.stderr
    assert len(recorded(spawned)) == 300


def live_groups(
    tmp_path: Path, namespace: str, policy: str, lease_s: float = 2.0, more: str = "", count: int = 300
) -> tuple[Path, Path]:
    """The three groups at 100 Hz for ``count`` samples, the learner's group with ``policy`` (and ``more`` of its
    groups: entry); the pipeline and its recording."""
    recording_path = tmp_path / "live.mcap"
    path = three_groups(
        tmp_path,
        namespace,
        recording_path,
        count=count,
        every=10,
        source=", rate_hz: 100, realtime: true",
        extra=f"groups: {{learner: {{on_failure: {policy}, lease_s: {lease_s}{more}}}}}",
    )
    return path, recording_path


def killed_mid_stream(
    tmp_path: Path, namespace: str, policy: str, signum: int = signal.SIGKILL, lease_s: float = 2.0, count: int = 300
) -> tuple[Spawned, float, str, Path]:
    """The live groups with the learner's group killed (or stopped) once the sink has seen its samples: the run,
    when the signal went, the supervisor's stderr, the recording."""
    path, recording_path = live_groups(tmp_path, namespace, policy, lease_s, count=count)
    run = Spawned(path)
    learner = run.pid("learner")
    run.wait_line(run.out, rf"^{namespace}/y @ .*value\":0\.[1-9]")  # the stream flows through the learner
    os.kill(learner, signum)
    sent = time.monotonic()
    try:
        return run, sent, run.finish(), recording_path
    finally:
        if signum == signal.SIGSTOP:
            try:
                os.kill(learner, signal.SIGKILL)
            except ProcessLookupError:
                pass


def missed(err: str) -> int:
    return sum(int(count) for count in re.findall(r"'learner/in' missed at most (\d+) samples", err))


def test_a_group_killed_under_stop_stops_the_pipeline_within_a_second(tmp_path, namespace):
    run, sent, err, recording_path = killed_mid_stream(tmp_path, namespace, "stop")
    assert run.process.returncode == 1, err
    noticed, _ = run.wait_line(run.err, r"^group learner: killed by signal 9; the pipeline stops \(on_failure: stop\)")
    assert noticed - sent < 1.0
    report = recording.ReadReport()
    kept = list(recording.read(recording_path, report=report))
    assert report.complete and 0 < len(kept) < 300  # everything received up to the failure, in a closed file


def test_a_group_killed_under_restart_rejoins_and_what_it_missed_is_counted(tmp_path, namespace):
    # 6 s of stream: time for the group to start anew (seconds on a busy machine) before its source has finished
    run, _, err, recording_path = killed_mid_stream(tmp_path, namespace, "restart", count=600)
    assert run.process.returncode == 0, err
    assert "group learner: killed by signal 9; started anew in 0.5 s (restart 1 of 3, on_failure: restart)" in err
    assert "group learner: started, pid" in err.split("restart 1 of 3, on_failure")[1]
    kept = [message.time_ns for message in recording.read(recording_path)]
    assert kept == sorted(set(kept)) and len(kept) < 600  # each once, in order, with a gap where it was gone
    assert list(recording.read(recording_path))[-1].payload == b'{"value":3.0}'  # rejoined, it took y to its end
    # none lost without being counted: at most, since what it took after its last acknowledgement counts too
    assert len(kept) + missed(err) >= 600
    # the new learner took x from where it joined: what went by before is no drop of its, nor an error
    taken, _, dropped, invalid, errors = re.search(
        r"^learner +map +(\d+) +(\d+) +(\d+) +(\d+) +(\d+)", err, re.M
    ).groups()
    assert 0 < int(taken) < 600 and (dropped, invalid, errors) == ("0", "0", "0"), err


def test_a_group_killed_under_restart_as_its_stream_ends_is_sent_the_end_again_and_the_run_ends(tmp_path, namespace):
    """The learner is killed in the last tenth of a second of its input's stream, which ends before it is back (a
    restart waits half a second): its producer ended, did not wait for a consumer that was gone, and exited, and
    the learner started anew waited for ever for an end of stream sent before it subscribed (and the sink for it).
    The producer waits for a consumer its supervisor starts anew and sends it the end again once it is back."""
    path, recording_path = live_groups(tmp_path, namespace, "restart")
    run = Spawned(path)
    learner = run.pid("learner")
    run.wait_line(run.out, rf"^{namespace}/y @ .*value\":2\.9")  # 10 of 300 samples left, at 100 Hz
    os.kill(learner, signal.SIGKILL)
    err = run.finish()
    assert run.process.returncode == 0, err
    assert "group learner: started, pid" in err.split("restart 1 of 3, on_failure")[1]
    assert re.search(r"^learner +map +0 +0 +0 +0 +0 ", err, re.M), err  # started anew, it took only the end
    kept = [message.time_ns for message in recording.read(recording_path)]
    assert kept == sorted(set(kept)) and len(kept) < 300 and len(kept) + missed(err) >= 300, err  # none uncounted
    assert "did not come back" not in err, err
    assert "group learner: killed by signal 9, restarted 1 time (its operators' rows above count its last" in err


def test_a_group_started_anew_waits_for_no_group_that_has_finished_beside_it(tmp_path, namespace):
    """A fourth group takes the generator's stream too and has finished with it when the learner, killed as the
    stream ends, is started anew: the learner, which waits for every operator to be ready, would wait for that one
    for ever, but its own ready token, up as it waits, brings it the end of stream again, and it ends."""
    path, recording_path = live_groups(tmp_path, namespace, "restart")
    path.write_text(
        path.read_text().replace(
            "operators:\n",
            "operators:\n  - {name: tap, type: print, group: other, params: {every: 100000}, inputs: {in: x}}\n",
        )
    )
    run = Spawned(path)
    learner = run.pid("learner")
    run.wait_line(run.out, rf"^{namespace}/y @ .*value\":2\.9")  # 10 of 300 samples left: the tap ends meanwhile
    os.kill(learner, signal.SIGKILL)
    err = run.finish()
    assert run.process.returncode == 0, err
    assert re.search(r"^tap +print +300 ", err, re.M) and re.search(r"^learner +map +0 +0 +0 +0 +0 ", err, re.M), err
    assert "waiting for operators tap" not in err, err


def test_a_group_is_started_anew_after_another_has_failed_under_continue(tmp_path, namespace):
    """A group with on_failure: continue fails, and the run goes on without it; then the learner is killed. Its
    restart waited for no failure at all to have happened, so it never came, and the run waited for it for ever."""
    path, _ = live_groups(tmp_path, namespace, "restart", count=600)
    text = path.read_text().replace("groups: {learner:", "groups: {other: {on_failure: continue}, learner:")
    path.write_text(
        text.replace(
            "operators:\n",
            "operators:\n  - {name: tap, type: print, group: other, params: {every: 100000}, inputs: {in: x}}\n",
        )
    )
    run = Spawned(path)
    tap, learner = run.pid("other"), run.pid("learner")
    run.wait_line(run.out, rf"^{namespace}/y @ .*value\":0\.[1-9]")
    os.kill(tap, signal.SIGKILL)
    run.wait_line(run.err, r"^group other: killed by signal 9; the others run on without it")
    os.kill(learner, signal.SIGKILL)
    err = run.finish()
    assert run.process.returncode == 1, err  # the tap's group did not run to its end
    assert re.search(r"^group learner: started, pid \d+ \(restart 1 of 3\)", err, re.M), err
    assert re.search(r"^sink +print +\d+ ", err, re.M), err


def test_a_group_refused_as_it_starts_anew_is_not_started_again_and_the_run_is_refused(tmp_path, namespace):
    """The learner, killed, is started anew from its pipeline file, which has been edited meanwhile and no longer
    loads: it exits 2, as any refused run. That was taken for a failure and started anew until no restarts were
    left (each refused the same way), and the run said it failed; it is not started again, and the run is refused."""
    path, _ = live_groups(tmp_path, namespace, "restart", count=3000)
    run = Spawned(path)
    learner = run.pid("learner")
    run.wait_line(run.out, rf"^{namespace}/y @ ")
    path.write_text(path.read_text().replace("type: map", "type: no_such_operator"))
    os.kill(learner, signal.SIGKILL)
    err = run.finish()
    assert run.process.returncode == 2, err
    assert "group learner: refused (exit 2, why is said above); not started anew, the pipeline stops" in err, err
    assert "no_such_operator" in err, err  # why, in the group's own words
    assert len(re.findall(r"^group learner: started, pid", err, re.M)) == 2, err  # the first, and one anew


def test_a_group_that_fails_more_often_than_max_restarts_stops_the_pipeline(tmp_path, namespace):
    path, _ = live_groups(tmp_path, namespace, "restart", more=", max_restarts: 1")
    run = Spawned(path)
    os.kill(run.pid("learner"), signal.SIGKILL)
    restarted = run.wait_line(run.err, r"^group learner: started, pid \d+ \(restart 1 of 1\)")[1]
    os.kill(int(restarted.split()[4]), signal.SIGKILL)
    err = run.finish()
    assert run.process.returncode == 1, err
    assert "group learner: killed by signal 9; no restarts left (max_restarts: 1); the pipeline stops" in err


def test_a_group_killed_under_continue_has_its_streams_ended_by_its_consumers(tmp_path, namespace):
    run, _, err, recording_path = killed_mid_stream(tmp_path, namespace, "continue")
    assert run.process.returncode == 1, err  # part of the pipeline did not run to its end
    assert "group learner: killed by signal 9; the others run on without it (on_failure: continue)" in err
    assert f"went away before the end of stream of {namespace}/y; group learner has on_failure: continue" in err
    assert "stopped before the end of stream" not in err  # the recorder saw y end
    report = recording.ReadReport()
    kept = list(recording.read(recording_path, report=report))
    assert report.complete and 0 < len(kept) < 300
    assert re.search(r"^gen +generator +0 +300 ", err, re.M)  # the source ran to its end


def test_a_stopped_group_is_taken_as_hung_within_its_lease(tmp_path, namespace):
    run, sent, err, _ = killed_mid_stream(tmp_path, namespace, "stop", signal.SIGSTOP, lease_s=0.5)
    assert run.process.returncode == 1, err
    noticed, _ = run.wait_line(run.err, r"^group learner: hung: its operators went silent for its lease of 0.5 s")
    assert noticed - sent < 0.5 + 1.0  # its lease, and the time the supervisor takes to see it and say so


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_to_the_supervisor_stops_every_group_cleanly(tmp_path, namespace, signum):
    path, recording_path = live_groups(tmp_path, namespace, "restart")
    run = Spawned(path)
    run.wait_line(run.out, rf"^{namespace}/y @ ")
    run.process.send_signal(signum)
    err = run.finish()
    assert run.process.returncode == 128 + signum, err
    assert err.count("operator  type") == 1 and "started anew" not in err  # a stop, not a failure
    report = recording.ReadReport()
    assert list(recording.read(recording_path, report=report)) and report.complete


def test_groups_section_names_groups_of_the_pipeline(tmp_path, namespace):
    path, _ = live_groups(tmp_path, namespace, "restart")
    path.write_text(path.read_text().replace("groups: {learner:", "groups: {lerner:"))
    result = subprocess.run([*FLOW, "validate", str(path)], cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    assert "group 'lerner' has no operators; its groups: learner, main, sensors" in result.stderr


def test_the_group_that_records_cannot_be_restarted(tmp_path, namespace):
    path, _ = live_groups(tmp_path, namespace, "restart")
    path.write_text(path.read_text().replace("groups: {learner:", "groups: {main:"))
    result = flow("run", str(path), "--spawn-groups", timeout=30)
    assert result.returncode == 2 and "group main records the run" in result.stderr


def test_restarts_back_off_by_doubling_up_to_a_cap():
    assert [restart_delay(restart) for restart in (1, 2, 3, 4, 5, 50, 1000)] == [0.5, 1.0, 2.0, 4.0, 4.0, 4.0, 4.0]


def test_an_operator_that_said_it_ended_is_no_hang_when_its_tokens_go_in_either_order(tmp_path, namespace):
    """A group's process closing its session takes its ready and ended tokens away together; on a busy machine the
    ended one's going can come first, and the process may take more than a second to exit after it: the supervisor
    took that group as hung and stopped the pipeline."""
    pipe = pipeline.load(three_groups(tmp_path, namespace, tmp_path / "unused.mcap"))
    supervisor = Supervisor(pipe)
    watching, group = bus.open_session(), bus.open_session()
    try:
        for state in ("ready", "ended"):
            watching.liveliness().declare_subscriber(f"{presence_prefix(pipe)}/{state}/*", supervisor._token)
        tokens = {
            name: group.liveliness().declare_token(f"{presence_prefix(pipe)}/{name}")
            for name in ("ready/learner", "ended/learner", "ready/gen")
        }
        assert wait_for(lambda: "learner" in supervisor._ended, 10)
        for name in ("ended/learner", "ready/learner", "ready/gen"):  # gen, which never said it ended, last
            tokens[name].undeclare()
        assert wait_for(lambda: supervisor.groups["sensors"].silent_since is not None, 10)  # all three seen
        assert supervisor.groups["learner"].silent_since is None
    finally:
        group.close()
        watching.close()
        supervisor.folder.cleanup()


def sensors_and_slow(path, namespace: str, router: str, count: int, slow_extra: str = ""):
    """Write at ``path`` a pipeline meeting at ``router``: group sensors' generator of ``count`` Scalars feeds
    group compute's slow consumer (10 ms a sample; ``slow_extra`` adds to its entry)."""
    path.write_text(
        textwrap.dedent(f"""\
        name: {path.stem}
        namespace: {namespace}
        {meeting_at(router)}
        operators:
          - {{name: gen, type: generator, group: sensors, params: {{message: Scalar, count: {count}}}, outputs: {{out: x}}}}
          - {{name: slow, type: test_sleepy, group: compute, params: {{seconds: 0.01}}, inputs: {{in: x}}{slow_extra}}}
        """)
    )
    return path


def test_a_producer_held_back_by_a_consumer_group_killed_by_kill_9_runs_to_its_end(tmp_path, namespace, router):
    """The consumer's group, in a process of its own, is there before the producer's (its operator's token came
    before the producer listened for it), and is killed while the producer waits for its credit: the producer hears
    the token go (a router tells a listener of a token's going only if it told it of its coming), says what the
    consumer missed and runs to its end."""
    path = sensors_and_slow(tmp_path / "held.yaml", namespace, router, 3000, ", queue: {size: 32}")
    pipe = pipeline.load(path)
    command = [*WITH_TEST_OPERATORS, "run", str(path), "--group", "compute"]
    consumer = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        with client_of(router) as outside:
            ready = f"{presence_prefix(pipe)}/ready/slow"
            assert wait_for(lambda: list(outside.liveliness().get(ready, timeout=1.0)), 30), "the consumer never came"
        lines: list[str] = []
        sensors = Runtime(pipe, ["sensors"], log=lines.append)
        gen, codes = sensors.runners[0], []
        producer = threading.Thread(target=lambda: codes.append(sensors.run()))
        producer.start()
        assert wait_for(lambda: gen.outputs.held_back is not None, 30), "the consumer never held the producer back"
        consumer.kill()
        producer.join(10)
        if producer.is_alive():
            sensors.stop()
            pytest.fail(f"the producer waited for ever on a consumer killed by kill -9 (it sent {gen.stats.emitted})")
    finally:
        consumer.kill()
        consumer.wait()
    assert codes == [0] and gen.stats.emitted == 3000, lines
    said = sensors.summary_lines()
    assert any("'slow/in' missed at most" in line and "(it did not come back)" in line for line in said), said


def started_anew_slowly(tmp_path: Path, namespace: str, count: int, shared: bool, set_up: Callable[[Runtime], bool]):
    """A producer group (run here) at 1 kHz and a consumer group (``shared``: its operator on a thread it shares
    with a printer) in a process of its own, killed once it has taken 100 samples and started anew (as the
    supervisor does, `--rejoin`); the new one's setup lasts until ``set_up(producer's runtime)`` comes true. The
    producer's runtime and exit codes, the new consumer's exit code and stderr, and the event times of the samples
    that either consumer took."""
    files = {name: tmp_path / name for name in ("setups", "release", "log")}
    path = tmp_path / "rejoin.yaml"
    thread = ", thread: both" if shared else ""
    printer = f"- {{name: show, type: print, group: compute, params: {{every: 100000}}, inputs: {{in: x}}{thread}}}"
    path.write_text(
        textwrap.dedent(f"""\
        name: rejoin
        namespace: {namespace}
        operators:
          - {{name: gen, type: generator, group: sensors, params: {{message: Scalar, count: {count}, rate_hz: 1000, realtime: true}}, outputs: {{out: x}}}}
          - {{name: slow, type: test_slow_to_rejoin, group: compute, params: {{setups: {files["setups"]}, release: {files["release"]}, log: {files["log"]}}}, inputs: {{in: x}}, queue: {{size: 32}}{thread}}}
          {printer if shared else ""}
        """)
    )

    def compute(*more: str) -> subprocess.Popen:
        command = [*WITH_TEST_OPERATORS, "run", str(path), "--group", "compute", *more]
        return subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

    def taken() -> list[int]:
        return [int(line) for line in files["log"].read_text().split()] if files["log"].exists() else []

    first = compute()
    sensors, codes = Runtime(pipeline.load(path), ["sensors"], log=lambda line: None), []
    producer = threading.Thread(target=lambda: codes.append(sensors.run()))
    producer.start()
    again = None
    try:
        assert wait_for(lambda: len(taken()) >= 100, 30), "the first consumer took nothing"
        first.kill()
        first.wait()
        again = compute("--rejoin")
        assert wait_for(lambda: len(files["setups"].read_text().split()) == 2, 30), "the group never started anew"
        assert wait_for(lambda: set_up(sensors), 30)
        files["release"].touch()
        try:
            _, err = again.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            again.kill()
            pytest.fail(f"the group started anew never ended: {again.communicate()[1]}")
        producer.join(30)
    finally:
        for process in (first, again):
            if process is not None:
                process.kill()
        if producer.is_alive():
            sensors.stop()
    return sensors, codes, again.returncode, err, taken()


@pytest.mark.parametrize("shared", [False, True], ids=["its own thread", "a shared thread"])
def test_a_group_started_anew_with_a_slow_setup_has_what_it_missed_counted_once_by_its_producer(
    tmp_path, namespace, shared
):
    """While the consumer's operator is set up anew, its producer runs on: what goes by meanwhile is the producer's
    to count (from what the gone consumer had acknowledged until its ready token is back), not also the consumer's.
    A subscriber declared before the setup filled its queue during it, lost the rest on its side and counted them
    as drops too."""
    count, began = 8000, []

    def set_up(sensors: Runtime) -> bool:  # many queues' worth go by in the setup
        emitted = sensors.runners[0].stats.emitted
        began.append(emitted)
        return emitted >= began[0] + 2500

    sensors, codes, code, err, taken = started_anew_slowly(tmp_path, namespace, count, shared, set_up)
    assert began[-1] < count - 1000, "the stream ended before the group could rejoin it: nothing tested"
    assert codes == [0] and code == 0, err
    row = re.search(r"^slow +test_slow_to_rejoin +(\d+) +(\d+) +(\d+)", err, re.M)
    assert row is not None and int(row[1]) > 0, err
    said = " ".join(sensors.summary_lines())
    producer_count = sum(int(n) for n in re.findall(r"'slow/in' missed at most (\d+) samples", said))
    lost = count - len(set(taken))
    assert row[3] == "0", f"the consumer counted {row[3]} drops too; its producer: {said}; really lost {lost}"
    assert not shared or re.search(r"^show +print +\d+ +\d+ +0 ", err, re.M), err  # nor the printer, its thread's
    assert lost <= producer_count, f"{lost} lost, the producer said {said}"
    # and it counts what really went by, but for what was sent between the consumer's subscribing and its
    # token's coming back, and what the consumer that went took after its last acknowledgement (a few samples)
    assert producer_count - lost < 100, f"{lost} lost, the producer said {said}"


@pytest.mark.parametrize("shared", [False, True], ids=["its own thread", "a shared thread"])
def test_a_group_started_anew_whose_stream_ended_during_its_setup_ends_too(tmp_path, namespace, shared):
    """The producer runs to its end and exits while the consumer's operator is set up anew (it does not wait for a
    consumer that is gone): the end of stream, sent before the consumer subscribed, is kept for it, and it ends
    cleanly rather than waiting for ever."""
    ended = []  # whether the producer had ended, each time the setup looked

    def set_up(sensors: Runtime) -> bool:
        ended.append(sensors.runners[0].ended.is_set())
        return ended[-1]

    sensors, codes, code, err, taken = started_anew_slowly(tmp_path, namespace, 3000, shared, set_up)
    assert not ended[0], "the stream ended before the group started anew: nothing tested"
    assert codes == [0] and code == 0, err
    assert re.search(r"^slow +test_slow_to_rejoin +0 +0 +0 ", err, re.M), err  # it took the end, and nothing else


@pytest.mark.filterwarnings("error::pytest.PytestUnhandledThreadExceptionWarning")
def test_a_group_started_anew_stopped_during_its_setup_stops_quietly(tmp_path, namespace):
    """Ctrl-C while the operator of a group started anew is set up, before its inputs subscribe: the run stops with
    130, and once the setup returns (its session closed under it) no fault of the operator's is said and nothing
    is raised on its thread."""
    setups = tmp_path / "setups"
    setups.write_text("0\n")  # set up before: this setup waits for the release
    pipe = load_text(
        tmp_path,
        textwrap.dedent(f"""\
        name: stopped
        namespace: {namespace}
        operators:
          - {{name: gen, type: generator, group: sensors, params: {{message: Scalar, count: 10}}, outputs: {{out: x}}}}
          - {{name: slow, type: test_slow_to_rejoin, group: compute, params: {{setups: {setups}, release: {tmp_path / "release"}, log: {tmp_path / "log"}}}, inputs: {{in: x}}}}
        """),
    )
    lines: list[str] = []
    compute, codes = Runtime(pipe, ["compute"], log=lines.append, rejoin=True), []
    thread = threading.Thread(target=lambda: codes.append(compute.run()))
    thread.start()
    assert wait_for(lambda: len(setups.read_text().split()) == 2, 10), "the setup never began"
    compute.stop(signal.SIGINT)
    thread.join(10)
    assert codes == [130], lines
    (tmp_path / "release").touch()
    compute.runners[0].thread.join(10)
    assert not compute.runners[0].thread.is_alive(), "the setup never returned"
    assert lines == []


def test_a_group_sees_the_token_of_a_consumer_of_another_group_up_until_it_goes_through_a_router(
    tmp_path, namespace, router
):
    """The source's group, a client of a router, looks for its consumer's ready token while it waits for it to end,
    right after saying it has ended itself: each look sees the token as long as it is up, in each of twenty fresh
    sessions, and none once it has gone. (A liveliness get asked anew at each look came back without it.)"""
    path = sensors_and_slow(tmp_path / "looks.yaml", namespace, router, 10)
    pipe = pipeline.load(path)
    prefix = presence_prefix(pipe)
    with client_of(router) as consumer:
        token = consumer.liveliness().declare_token(f"{prefix}/ready/slow")
        missed = []
        for session in range(20):
            sensors = Runtime(pipe, ["sensors"], log=lambda line: None)
            try:
                came_by = time.monotonic() + 10
                while "slow" not in sensors.presence.present("ready"):  # once seen, each look counts
                    assert time.monotonic() < came_by, "the consumer's token never came"
                    time.sleep(0.01)
                for look in range(5):  # each right after a token of its own, as a group that has ended says so
                    ended = sensors.session.liveliness().declare_token(f"{prefix}/ended/gen")
                    if "slow" not in sensors.presence.present("ready"):
                        missed.append((session, look))
                    time.sleep(0.02)
                    ended.undeclare()
                if session == 19:
                    token.undeclare()
                    assert wait_for(lambda: "slow" not in sensors.presence.present("ready"), 10), "its going unseen"
            finally:
                sensors.stop()
    assert not missed, f"(session, look) where the consumer's token, up, was not seen: {missed}"
