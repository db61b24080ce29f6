"""flowcore.run, its overrides (flow run --set), and flowcore.Recording: on real runs and real recordings."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import orjson
import pytest

import flowcore
from conftest import load_text
from flowcore import Operator, cli, registry
from flowcore.pipeline import PipelineError
from flowcore.recording import RecordingWriter

ROOT = Path(__file__).resolve().parent.parent
HELLO = ROOT / "pipelines" / "hello.yaml"
FAST = {"source.realtime": False, "source.count": 12, "sink.every": 1000}


def quiet(line: str) -> None:
    pass


def test_an_unknown_operator_or_parameter_is_refused_before_anything_starts(tmp_path, namespace):
    record = tmp_path / "run.mcap"
    for overrides, said in (
        ({"gian.gain": 3}, "overrides['gian.gain']: no operator 'gian'; did you mean 'gain'?"),
        (
            {"gain.gian": 3},
            "overrides['gain.gian']: operator 'gain' (map) has no parameter 'gian'; did you mean 'gain'?",
        ),
        (
            {"source.count": "many"},
            "overrides['source.count']: operator 'source' (generator): "
            "parameter 'count': Input should be a valid integer",
        ),
    ):
        with pytest.raises(PipelineError) as refused:
            flowcore.run(HELLO, {**FAST, **overrides}, record=record, namespace=namespace, log=quiet)
        assert said in str(refused.value)
        assert not record.exists() and not Path(f"{record}.partial").exists()  # no recorder was started
    flow = subprocess.run(
        [
            sys.executable,
            "-m",
            "flowcore.cli",
            "run",
            str(HELLO),
            "--namespace",
            namespace,
            "--set",
            "gain.gian=3",
            "--set",
            "sourc.count=3",
            "--record",
            str(record),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert flow.returncode == 2
    assert (
        f"{HELLO}:11: --set gain.gian: operator 'gain' (map) has no parameter 'gian'; did you mean 'gain'?"
        in flow.stderr
    )
    assert "--set sourc.count: no operator 'sourc'; did you mean 'source'?" in flow.stderr
    assert "2 problems; nothing was started" in flow.stderr and not record.exists()


def test_overrides_set_the_run_and_flow_run_set_is_the_same_run(tmp_path, namespace):
    ours, theirs = tmp_path / "api.mcap", tmp_path / "cli.mcap"
    result = flowcore.run(HELLO, {**FAST, "gain.gain": 3.0}, record=ours, namespace=namespace, log=quiet)
    assert result.ok and result.recording == ours
    assert result.figure("gain.in") == result.figure("sink.in") == 12 and result.figure("source.out") == 12
    assert result.figure("sink.mean us") == result.figure("sink.mean_us") == result.operators["sink"].mean_us
    assert result.operators["gain"].type == "map" and result.operators["gain"].dropped == 0
    signal, doubled = (flowcore.Recording(ours)[f"{namespace}/{key}"] for key in ("signal", "doubled"))
    np.testing.assert_allclose(doubled.values, 3.0 * signal.values)
    code = cli.main(
        [
            "run",
            str(HELLO),
            "--quiet",
            "--namespace",
            namespace,
            "--record",
            str(theirs),
            *(f"--set={name}={value}" for name, value in {**FAST, "gain.gain": 3.0}.items()),
        ]
    )
    assert code == 0
    np.testing.assert_array_equal(flowcore.Recording(theirs)[f"{namespace}/doubled"].values, doubled.values)


class CountsRefusals(Operator):
    inputs = {"in": "Scalar"}
    counts = {"seen": "samples taken", "refused": "samples that were not finite"}

    def on_sample(self, port, sample) -> None:
        if np.isfinite(sample.data["value"]):
            self.count("seen")
        else:
            self.count("refused")


registry.register("test_counts_refusals", CountsRefusals)


def test_a_count_its_operator_declares_and_never_made_is_a_figure_of_zero(tmp_path, namespace):
    """A run's figure of a declared count that nothing made raised KeyError: a sweep's metric on it failed every
    run in which it stayed 0. A name not declared is still refused, with the names there are."""
    pipe = load_text(
        tmp_path,
        f"""name: counting
namespace: {namespace}
operators:
  - {{name: source, type: generator, params: {{message: Scalar, count: 5}}, outputs: {{out: x}}}}
  - {{name: check, type: test_counts_refusals, inputs: {{in: x}}}}
""",
    )
    result = flowcore.run(pipe, log=quiet)
    assert result.ok and result.figure("check.seen") == 5 and result.figure("check.refused") == 0
    with pytest.raises(KeyError, match="operator 'check' has no figure 'refusd'; did you mean 'refused'?"):
        result.figure("check.refusd")


def test_the_recording_keeps_the_pipeline_as_it_ran(tmp_path, namespace):
    from flowcore import recording
    from flowcore.recorder import PIPELINE_ATTACHMENT

    result = flowcore.run(
        HELLO, {**FAST, "gain.gain": 3.0}, record=tmp_path / "run.mcap", namespace=namespace, log=quiet
    )
    kept = flowcore.run(
        flowcore.api.load(HELLO, {**FAST, "gain.gain": 3.0}),
        namespace=namespace,
        log=quiet,
        record=tmp_path / "again.mcap",
    )
    attached = recording.attachment(result.recording, PIPELINE_ATTACHMENT)
    assert "gain: 3.0" in attached and f"namespace: {namespace}" in attached
    again = flowcore.Recording(kept.recording)[f"{namespace}/doubled"].values
    np.testing.assert_array_equal(again, flowcore.Recording(result.recording)[f"{namespace}/doubled"].values)


def test_recording_gives_what_flow_echo_saw(tmp_path, namespace):
    echo = subprocess.Popen(
        [sys.executable, "-m", "flowcore.cli", "echo", f"{namespace}/doubled", "--count", "10"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert "nothing on" in echo.stderr.readline()  # it has subscribed, and heard nothing for a second
        result = flowcore.run(
            HELLO,
            {"source.count": 10, "source.rate_hz": 50, "sink.every": 1000},
            record=tmp_path / "run.mcap",
            namespace=namespace,
            log=quiet,
        )
        seen, _ = echo.communicate(timeout=30)
    finally:
        echo.kill()
    assert result.ok
    lines = [line.partition(": ") for line in seen.splitlines()]
    echoed = [(float(head.split(" @ ")[1].split()[0]), orjson.loads(text)["values"]) for head, _, text in lines]
    samples = flowcore.Recording(result.recording)[f"{namespace}/doubled"]
    assert samples.type == "Vector" and samples.values.shape == (10, 3)
    assert [f"{time_ns / 1e9:.6f}" for time_ns in samples.times_ns] == [f"{t:.6f}" for t, _ in echoed]
    np.testing.assert_array_equal(samples.values, np.array([values for _, values in echoed]))


def test_recording_types_and_frames(tmp_path):
    path = tmp_path / "kinds.mcap"
    with RecordingWriter(path) as writer:
        for i in range(5):  # written out of event-time order, as two producers' samples may be
            time_ns = 100 * (4 - i)
            writer.write("a/cost", "Scalar", orjson.dumps({"value": float(i)}), time_ns)
            writer.write(
                "a/joints",
                "JointState",
                orjson.dumps({"name": ["j1", "j2"], "position": [i, -i], "velocity": [0.5 * i, 0.0]}),
                time_ns,
            )
            writer.write("a/event", "Event", orjson.dumps({"kind": "step", "data": {"i": i}}), time_ns)
    recorded = flowcore.Recording(path)
    assert recorded.types == {"a/cost": "Scalar", "a/joints": "JointState", "a/event": "Event"}
    cost, joints, event = (recorded[key] for key in recorded.keys)
    assert list(cost.times_ns) == [0, 100, 200, 300, 400] and list(cost.values) == [4.0, 3.0, 2.0, 1.0, 0.0]
    assert joints.names == ["j1", "j2"] and joints.values.shape == (5, 2) and list(joints.values[0]) == [4.0, -4.0]
    assert list(joints.fields["velocity"][:, 0]) == [2.0, 1.5, 1.0, 0.5, 0.0]
    assert [sample["data"]["i"] for sample in event.values] == [4, 3, 2, 1, 0]
    frame = recorded.to_pandas("a/joints")
    assert list(frame.columns) == ["j1", "j2", "velocity.j1", "velocity.j2"] and frame.index.name == "time_ns"
    assert list(recorded.to_pandas("a/cost")["value"]) == [4.0, 3.0, 2.0, 1.0, 0.0]
    with pytest.raises(KeyError, match="no key 'a/cots'; did you mean 'a/cost'?"):
        recorded["a/cots"]
    with pytest.raises(KeyError, match="no key 'b'; its keys: a/cost, a/joints, a/event"):
        recorded["b"]


def test_a_cut_recording_reads_as_the_whole_ones_beginning(tmp_path, namespace):
    whole = flowcore.run(
        HELLO,
        {"source.realtime": False, "source.count": 20000, "sink.every": 100000},
        record=tmp_path / "whole.mcap",
        namespace=namespace,
        log=quiet,
    ).recording
    cut = tmp_path / "cut.mcap"
    data = whole.read_bytes()
    cut.write_bytes(data[: len(data) // 2])  # a few chunks whole, the rest and the summary gone
    full, part = (flowcore.Recording(path)[f"{namespace}/doubled"] for path in (whole, cut))
    assert 0 < len(part) < len(full)
    np.testing.assert_array_equal(part.values, full.values[: len(part)])
    np.testing.assert_array_equal(part.times_ns, full.times_ns[: len(part)])


def test_flow_run_set_reaches_every_group_spawn_groups_starts(tmp_path, namespace):
    split = tmp_path / "split.yaml"
    split.write_text(HELLO.read_text().replace("    type: map\n", "    type: map\n    group: gain\n"))
    record = tmp_path / "split.mcap"
    flow = subprocess.run(
        [
            sys.executable,
            "-m",
            "flowcore.cli",
            "run",
            str(split),
            "--spawn-groups",
            "--quiet",
            "--namespace",
            namespace,
            "--record",
            str(record),
            "--set",
            "gain.gain=7",
            *(f"--set={name}={value}" for name, value in FAST.items()),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert flow.returncode == 0, flow.stderr
    recorded = flowcore.Recording(record)
    np.testing.assert_allclose(recorded[f"{namespace}/doubled"].values, 7 * recorded[f"{namespace}/signal"].values)


def test_views_that_cannot_be_shown_are_refused_as_a_run_refused_before_anything_starts(
    tmp_path, namespace, monkeypatch
):
    """python_api.md: a refused run raises before anything starts, as `flow run` exits 2; views that cannot be shown
    (spawn on a machine without a display) are such a refusal, and the earlier recording at the path stays."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    spawning = tmp_path / "spawning.yaml"
    spawning.write_text(HELLO.read_text() + "rerun: {mode: spawn}\n")
    record = tmp_path / "run.mcap"
    record.write_bytes(
        flowcore.run(HELLO, FAST, record=tmp_path / "first.mcap", namespace=namespace, log=quiet).recording.read_bytes()
    )
    earlier = record.read_bytes()
    with pytest.raises(flowcore.api.RunRefused, match="rerun spawn needs a display") as refused:
        flowcore.run(spawning, FAST, record=record, namespace=namespace, log=quiet)
    assert str(refused.value).startswith(f"{spawning}: "), refused.value
    assert record.read_bytes() == earlier and not Path(f"{record}.partial").exists()
