"""`flow ps` and `flow info` against a running pipeline of three groups, each in a process of its own.

The pipeline and the looks meet at a router of their own on a free port (`--connect`): a session that meets the
others at 7447 would meet whatever else runs on the machine too (another test's pipeline holding 7447, going away
mid-look), and learn of the pipeline's processes only through it, peer by peer."""

from __future__ import annotations

import os
import signal
import subprocess

from test_groups import FLOW, ROOT, Spawned, start_router, three_groups

from conftest import load_text, meeting_at
from flowcore import messages
from flowcore.recording import RecordingWriter
from flowcore.runtime import Runtime


def flow(*words: str) -> subprocess.CompletedProcess:
    return subprocess.run([*FLOW, *words], cwd=ROOT, capture_output=True, text=True, timeout=60)


def test_ps_and_info_show_the_groups_operators_and_keys_of_a_running_pipeline(tmp_path, namespace):
    path = three_groups(
        tmp_path, namespace, tmp_path / "seen.mcap", count=100000, every=10, source=", rate_hz: 100, realtime: true"
    )
    router, endpoint, _ = start_router()
    try:
        run = Spawned(path, "--connect", endpoint)
        try:
            pids = {group: run.pid(group) for group in ("learner", "main", "sensors")}
            run.wait_line(run.out, rf"^{namespace}/y @ ")  # the stream flows through every group
            listed = flow("ps", "--connect", endpoint)
            key = flow("info", f"{namespace}/x", "--connect", endpoint)
            every = flow("info", f"{namespace}/*", "--connect", endpoint)
        finally:
            run.process.send_signal(signal.SIGINT)
            run.finish()
    finally:
        router.kill()
        router.wait(10)
    assert listed.returncode == 0, listed.stderr
    rows = [line.split() for line in listed.stdout.splitlines() if line.split()[1:2] == [namespace]]
    run_ids = {row[2] for row in rows}
    assert len(run_ids) == 1 and next(iter(run_ids)).endswith(f"-{run.process.pid}"), listed.stdout  # one run
    assert sorted((row[0], row[3], row[4], row[6]) for row in rows) == [
        ("three", "(supervisor)", str(run.process.pid), "-"),
        ("three", "learner", str(pids["learner"]), "learner"),
        ("three", "main", str(pids["main"]), "sink"),
        ("three", "sensors", str(pids["sensors"]), "gen"),
    ], listed.stdout
    assert key.returncode == 0, key.stderr
    lines = key.stdout.splitlines()
    assert lines[:3] == [f"key: {namespace}/x", "type: Scalar", "producers (1):"], key.stdout
    assert lines[3].startswith(
        f"  operator 'gen' port 'out': pipeline three (namespace {namespace}), group sensors, "
        f"process {pids['sensors']} on "
    ), key.stdout
    assert lines[4] == "consumers (1):" and lines[5].startswith(
        f"  operator 'learner' port 'in' (Scalar): pipeline three (namespace {namespace}), group learner, process "
        f"{pids['learner']} on "
    ), key.stdout
    assert len(lines) == 6
    assert [line for line in every.stdout.splitlines() if line.startswith("key: ")] == [
        f"key: {namespace}/x",
        f"key: {namespace}/y",
    ], every.stdout
    recorded = every.stdout.splitlines()[every.stdout.splitlines().index(f"key: {namespace}/y") :]
    assert recorded[4] == "consumers (2):", every.stdout  # the pipeline records y (its record: section), in group main
    assert recorded[5].startswith("  operator 'sink' port 'in' (Scalar): pipeline three"), every.stdout
    assert recorded[6].startswith(
        f"  the recorder (Scalar): pipeline three (namespace {namespace}), group main, process {pids['main']} on "
    ), every.stdout  # after the operators


def test_info_of_a_key_nobody_has_says_so():
    result = flow("info", "nobody/here")
    assert (
        result.returncode == 1
        and "no operator of a running flowcore pipeline publishes or takes nobody/here" in result.stderr
    ), result.stderr


def test_ps_and_info_show_a_replay_which_names_its_ports_after_the_keys_it_plays(tmp_path, namespace, router):
    """`flow replay`'s pipeline, one replay operator whose outputs are the recorded keys: its port names hold a '/'
    as its keys do, and its operator was missing from `flow ps` and from the producers of the key `flow info`
    gave."""
    source = tmp_path / "played.mcap"
    with RecordingWriter(source) as recording:
        recording.write(f"{namespace}/arm/a", "Scalar", messages.encode({"value": 1}), 1)
    replay = load_text(
        tmp_path,
        f"""
name: replay
{meeting_at(router)}
operators:
  - {{name: replay, type: replay, params: {{path: {source}}}}}
""",
    )
    run = Runtime(replay, log=lambda line: None)  # announced once constructed
    try:
        listed = flow("ps", "--connect", router)
        key = flow("info", f"{namespace}/arm/a", "--connect", router)
    finally:
        run.stop()
    row = next(line.split() for line in listed.stdout.splitlines() if line.split()[:1] == ["replay"])
    assert row[3:5] == ["main", str(os.getpid())] and row[6] == "replay", listed.stdout
    assert key.returncode == 0, key.stderr
    assert key.stdout.splitlines()[:4] == [
        f"key: {namespace}/arm/a",
        "type: Scalar",
        "producers (1):",
        f"  operator 'replay' port '{namespace}/arm/a': pipeline replay (namespace -), group main, process "
        f"{os.getpid()} on {key.stdout.split(' on ')[1].split(',')[0]}, run {row[2]}",
    ], key.stdout
