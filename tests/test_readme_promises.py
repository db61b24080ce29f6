"""README.md and the pages it links held to their word: the defaults and the promises about faults of
docs/pipelines.md, the command tables of the README and docs/cli.md, the bus of docs/distributed.md, each seen in a real
run (their examples run in tests/test_readme.py)."""

from __future__ import annotations

import argparse
import json
import re
import sys
import textwrap
import threading
from pathlib import Path

import pytest
from test_live_streams import TENSOR_CHANNELS, overload
from test_readme import in_a_network_namespace, page, said

from conftest import load_text, run_within, wait_for
from flowcore import Operator, bus, cli, pipeline, registry
from flowcore.runtime import Runtime
from flowcore.wire import DATA, END, HEADER

ROOT = Path(__file__).resolve().parent.parent


def test_a_block_queue_holds_64_mib_of_large_samples_by_default(tmp_path, namespace):
    """docs/pipelines.md: 'a block input queues up to 4096 samples and 64 MiB of payload, whichever comes first'. Of
    samples of 256 KiB and a .npy header, 255 fit in 64 MiB: while the consumer holds its first sample, the producer
    sends those and waits."""
    assert said("pipelines.md", "a block input queues up to 4096 samples and 64 MiB of payload, whichever comes first")
    release = tmp_path / "release"
    runtime = Runtime(
        pipeline.load(overload(tmp_path, namespace, "{policy: block}", 400, f"release: '{release}'", tensor=True)),
        log=lambda line: None,
    )
    gen = runtime.runners[0]
    done = threading.Thread(target=lambda: run_within(runtime, 60, "the large run did not end"))
    done.start()
    try:
        assert wait_for(lambda: gen.outputs.held_back is not None, 30), gen.stats.emitted
        sent = gen.stats.emitted
    finally:
        release.touch()
        done.join()
    window = (64 << 20) // (TENSOR_CHANNELS * 8 + 128)
    assert window == 255 and sent == window, sent  # sample 0, taken, and a window past what it acknowledged (none)
    assert runtime.runners[1].stats.received == 400


def test_on_error_restart_allows_three_restarts_by_default(tmp_path, namespace):
    """docs/pipelines.md: '`on_error: ... restart` (with `max_restarts: 3`)'. Each instance raises on its first
    sample: three are made anew, the fourth failure stops the run."""
    assert said("pipelines.md", "`on_error: stop | skip | restart` (with `max_restarts: 3`)")
    lines: list[str] = []
    runtime = Runtime(
        load_text(
            tmp_path,
            f"""
name: restarting
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 10}}, outputs: {{out: x}}}}
  - {{name: fragile, type: test_boom, params: {{at: 0}}, inputs: {{in: x}}, outputs: {{out: y}}, on_error: restart}}
""",
        ),
        log=lines.append,
    )
    assert run_within(runtime, 30, "the restarting run did not end") == 1
    assert sum("made anew" in line for line in lines) == 3
    assert any("no restarts left (max_restarts: 3)" in line for line in lines), lines


class Failing(Operator):
    """A source that emits two samples and raises."""

    outputs = {"out": "Scalar"}

    def run(self) -> None:
        for second in range(2):
            self.emit("out", {"value": float(second)}, second * 1_000_000_000)
        raise RuntimeError("the sensor went away")


registry.register("test_failing_source", Failing)


def test_a_source_that_raises_stops_the_run(tmp_path, namespace):
    """docs/pipelines.md: 'A source that raises always stops the run'; its consumer ends rather than waiting for the
    rest."""
    assert said("pipelines.md", "A source that raises always stops the run")
    lines: list[str] = []
    runtime = Runtime(
        load_text(
            tmp_path,
            f"""
name: failing
namespace: {namespace}
operators:
  - {{name: sensor, type: test_failing_source, outputs: {{out: x}}}}
  - {{name: sink, type: test_collect, inputs: {{a: x}}}}
""",
        ),
        log=lines.append,
    )
    assert run_within(runtime, 30, "the run went on after its source raised") == 1
    assert any("operator 'sensor'" in line and "RuntimeError('the sensor went away')" in line for line in lines), lines


def commands() -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in cli.parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_every_command_has_help_and_the_readme_and_the_cli_page_list_every_command_there_is(capsys):
    """README and docs/cli.md: 'Every command has `--help`'; each lists every command, and only those."""
    for name in ("README.md", "cli.md"):
        assert said(name, "Every command has `--help`"), name
        listed = set(re.findall(r"^\| `flow (\w+)", page(name), re.M))
        assert listed == set(commands()), (name, listed ^ set(commands()))
    for name in commands():
        with pytest.raises(SystemExit) as ended:
            cli.main([name, "--help"])
        assert ended.value.code == 0, name
        assert capsys.readouterr().out.startswith(f"usage: flow {name} "), name


def test_the_cli_page_has_every_option_of_every_command():
    """README: '[docs/cli.md](docs/cli.md) has every option'; each option a command's --help lists is on a row of
    that command (--help aside, and those it hides: the supervisor's, for the processes it starts)."""
    assert said("README.md", "[docs/cli.md](docs/cli.md) has every option")
    for name, command in commands().items():
        rows = " ".join(line for line in page("cli.md").splitlines() if line.startswith(f"| `flow {name} "))
        options = [action for action in command._actions if action.option_strings and action.help != argparse.SUPPRESS]
        missing = [
            action.option_strings[-1]
            for action in options
            if not isinstance(action, argparse._HelpAction) and not set(action.option_strings) & words(rows)
        ]
        assert missing == [], (name, missing)


def words(text: str) -> set[str]:
    """The options a text names: ``--count``, ``-o``."""
    return set(re.findall(r"(?<![\w-])(--?[a-z][\w-]*)", text))


TWO_PROCESSES = textwrap.dedent("""\
    import json, subprocess, sys, time
    import psutil
    def sockets(process):
        for _ in range(2000):  # until it has opened its session (it listens, and a later one has connected)
            found = psutil.Process(process.pid).net_connections("tcp")
            listening = sorted(c.laddr.port for c in found if c.status == "LISTEN")
            connected = sorted(c.raddr.port for c in found if c.status == "ESTABLISHED")
            if listening and (process is first or connected):
                return {"listening": listening, "connected": connected}
            time.sleep(0.01)
        return None
    command = [sys.executable, "-m", "flowcore.cli", "echo", "nobody/**"]
    first = subprocess.Popen(command, stdout=subprocess.DEVNULL)
    seen = {"first": sockets(first)}
    second = subprocess.Popen(command, stdout=subprocess.DEVNULL)
    seen["second"] = sockets(second)
    for process in (second, first):
        process.kill()
    print(json.dumps(seen))
    """)


def test_the_first_process_listens_on_7447_and_a_later_one_on_a_free_port_connected_to_it():
    """docs/distributed.md: 'The first flowcore process on a machine listens on ... tcp/127.0.0.1:7447; later ones
    ... find it taken, listen on a free loopback port and connect to 7447'. In a network namespace of their own, so
    that no other run on this machine holds 7447."""
    assert said(
        "distributed.md",
        "The first flowcore process on a machine listens on Zenoh's standard port `tcp/127.0.0.1:7447`; later ones"
        " (a second group, `flow echo`) find it taken, listen on a free loopback port and connect to 7447",
    )
    result = in_a_network_namespace(f"{sys.executable} -c '{TWO_PROCESSES}'", ROOT, 60)
    assert result.returncode == 0, result.stderr
    seen = json.loads(result.stdout)
    assert seen["first"]["listening"] == [7447], seen
    assert len(seen["second"]["listening"]) == 1 and seen["second"]["listening"] != [7447], seen
    assert 7447 in seen["second"]["connected"], seen


def test_a_payload_that_does_not_decode_is_reported_with_its_key_and_event_time(tmp_path, namespace):
    """docs/pipelines.md: 'A payload that does not decode or does not match its type is counted (`invalid`) and
    reported with key and event time'."""
    assert said(
        "pipelines.md",
        "A payload that does not decode or does not match its type is counted (`invalid`) and reported with key and"
        " event time",
    )
    lines: list[str] = []
    runtime = Runtime(
        load_text(
            tmp_path,
            f"""
name: bad
namespace: {namespace}
external: {{x: Scalar}}
operators:
  - {{name: sink, type: test_collect, inputs: {{a: x}}}}
""",
        ),
        log=lines.append,
    )
    session = bus.open_session()
    publisher = session.declare_publisher(f"{namespace}/x", encoding=bus.encoding("Scalar"))
    done = threading.Thread(target=lambda: run_within(runtime, 30, "the run did not end with its input"))
    done.start()
    try:
        assert wait_for(lambda: publisher.matching_status.matching, 20), "the sink never subscribed"
        for seq, (kind, time_ns, payload) in enumerate(
            [(DATA, 123_000_000, b'{"value": "nope"}'), (DATA, 124_000_000, b'{"value": 1.0}'), (END, 124_000_000, b"")]
        ):
            publisher.put(payload, attachment=HEADER.pack(kind, time_ns, seq, time_ns))
        done.join()
    finally:
        session.close()
    sink = runtime.runners[0]
    assert sink.stats.invalid == 1 and [t for _, t, _ in sink.operator.seen] == [124_000_000]
    assert any(f"input 'a' key '{namespace}/x' at event time 123000000:" in line for line in lines), lines


def test_the_layout_names_every_module_of_the_runtime():
    """docs/methods.md, Layout: 'the runtime, a package of modules named for their jobs (...)', every one of them."""
    row = next(line for line in page("methods.md").splitlines() if line.startswith("| `flowcore/` |"))
    listed = re.findall(r"`(\w+)`", row.partition("named for their jobs (")[2].partition(")")[0])
    modules = {path.stem for path in (ROOT / "flowcore" / "runtime").glob("*.py")} - {"__init__"}
    assert sorted(listed) == sorted(modules), set(listed) ^ modules
