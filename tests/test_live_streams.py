"""Live streams in one process and across processes: a producer far faster than its consumer (``drop_oldest`` keeps
the newest samples in bounded memory and counts the rest; ``block`` slows the producer and loses nothing), and
consumers that join a stream mid-way (`flow echo`)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil

from conftest import client_of, run_within, wait_for
from flowcore import Field, Operator, Params, bus, pipeline, registry
from flowcore.runtime import Runtime
from flowcore.wire import END, received

ROOT = Path(__file__).resolve().parent.parent
FLOW = [sys.executable, "-m", "flowcore.cli"]
WITH_TEST_OPERATORS = [
    sys.executable,
    "-c",
    "import sys; sys.path.insert(0, 'tests'); import test_live_streams; "
    "from flowcore.cli import main; sys.exit(main(sys.argv[1:]))",
]
"""`flow` in a process that knows this module's operators (as a package's entry points would make them known)."""
TENSOR_CHANNELS = 32768  # float64 values per Tensor sample: 256 KiB of payload
PERIOD_NS = 1_000_000  # the generator's event-time spacing at rate_hz 1000


class Overloaded(Operator):
    """A consumer slower than its producer: holds its first sample until the file ``release`` exists, then takes
    each in ``seconds``. Keeps each sample's event time and when its handler returned (``time.monotonic()``, one
    clock for every process of the machine), its resident memory at set-up and at the release, and writes them all
    to ``report`` at its end."""

    inputs = {"in": "*"}

    class Params(Params):
        release: str = Field("", description="file whose existence ends the hold on the first sample; none: no hold")
        seconds: float = Field(0.0, ge=0, description="time each sample takes, s")
        report: str = Field("", description="JSON file written at the end; none: kept on the instance only")

    def setup(self) -> None:
        self.times: list[int] = []
        self.done: list[float] = []
        self.rss_at_setup = self.rss_at_release = psutil.Process().memory_info().rss

    def on_sample(self, port, sample) -> None:
        if not self.times and self.params.release:
            while not os.path.exists(self.params.release) and not self.wait(0.005):
                pass
            self.rss_at_release = psutil.Process().memory_info().rss  # the queue is at its fullest
        elif self.params.seconds:
            self.wait(self.params.seconds)
        self.times.append(sample.time_ns)
        self.done.append(time.monotonic())

    def on_end(self) -> None:
        if self.params.report:
            Path(self.params.report).write_text(
                json.dumps(
                    {
                        "times": self.times,
                        "done": self.done,
                        "rss_at_setup": self.rss_at_setup,
                        "rss_at_release": self.rss_at_release,
                    }
                )
            )


registry.register("test_overloaded", Overloaded)


def overload(tmp_path: Path, namespace: str, queue: str, count: int, consumer: str, tensor: bool = False) -> Path:
    """A generator at full speed, in group sensors, into an Overloaded consumer (``consumer``: its parameters) with
    ``queue``, in group sink."""
    message = f"Tensor, channels: {TENSOR_CHANNELS}" if tensor else "Scalar"
    path = tmp_path / "overload.yaml"
    path.write_text(f"""
name: overload
namespace: {namespace}
operators:
  - {{name: gen, type: generator, group: sensors, params: {{message: {message}, count: {count}, rate_hz: 1000}}, outputs: {{out: x}}}}
  - {{name: sink, type: test_overloaded, group: sink, params: {{{consumer}}}, inputs: {{in: x}}, queue: {queue}}}
""")
    return path


class Tap:
    """A plain subscriber on the producer's key, in the test's own session: when each sequence number went by, and
    whether the end of stream has; connected to ``router`` if one is given."""

    def __init__(self, key: str, router: str | None = None):
        self.session = client_of(router) if router else bus.open_session()
        self.seen: dict[int, float] = {}
        self.ended = threading.Event()
        self.subscriber = self.session.declare_subscriber(key, self._take)

    def _take(self, zsample) -> None:
        kind, _, seq, _ = received(zsample, 0)
        self.seen[seq] = time.monotonic()
        if kind == END:
            self.ended.set()

    def close(self) -> None:
        self.session.close()


def run_two_groups(path: Path, router: str | None = None, seconds: float = 60) -> dict[str, str]:
    """The pipeline's two groups in processes of their own (which know this module's operators), side by side, met at
    ``router`` if one is given; their stderr, once both have exited with 0."""
    processes = {
        group: subprocess.Popen(
            [*WITH_TEST_OPERATORS, "run", str(path), "--group", group, *(["--connect", router] if router else [])],
            cwd=ROOT,
            stderr=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            text=True,
        )
        for group in ("sensors", "sink")
    }
    try:
        errors = {group: process.communicate(timeout=seconds)[1] for group, process in processes.items()}
    finally:
        for process in processes.values():
            process.kill()
    assert all(process.returncode == 0 for process in processes.values()), errors
    return errors


def dropped_by(summary: str, operator: str) -> int:
    """The dropped column of ``operator``'s row in a run summary (in, out, dropped, ...)."""
    row = next(line.split() for line in summary.splitlines() if line.split()[:1] == [operator])
    return int(row[4])


def assert_newest_kept(times: list[int], count: int, dropped: int, kept_at_most: int) -> None:
    """The consumer held sample 0, the producer ran to its end meanwhile: what it took after it is the stream's
    newest samples, in order, with none skipped, at most ``kept_at_most`` of them (its queue), and every other one is
    counted as dropped."""
    after = [time_ns // PERIOD_NS for time_ns in times[1:]]
    assert times[0] == 0 and after, times
    assert after == list(range(count - len(after), count)), after  # the newest, up to the stream's last
    assert len(after) <= kept_at_most
    assert len(times) + dropped == count


def test_drop_oldest_keeps_the_newest_samples_in_bounded_memory_and_counts_the_drops(tmp_path, namespace):
    """In one process: 400 samples of 256 KiB (100 MiB) while the consumer holds its first; its queue of 32 keeps
    the newest (31 and the end of stream) and the memory of no more."""
    release, count = tmp_path / "release", 400
    runtime = Runtime(
        pipeline.load(
            overload(
                tmp_path, namespace, "{size: 32, policy: drop_oldest}", count, f"release: '{release}'", tensor=True
            )
        ),
        log=lambda line: None,
    )
    gen, sink = (next(runner for runner in runtime.runners if runner.name == name) for name in ("gen", "sink"))
    done = threading.Thread(target=lambda: run_within(runtime, 60, "the overloaded run did not end"))
    done.start()
    assert wait_for(lambda: gen.stats.emitted == count, 30), gen.stats.emitted  # it ran to its end, never held back
    release.touch()
    done.join()
    assert_newest_kept(sink.operator.times, count, sink.stats.dropped, kept_at_most=31)
    assert sink.operator.rss_at_release - sink.operator.rss_at_setup < 40 << 20  # 100 MiB went by


def test_drop_oldest_across_processes_keeps_the_newest_samples_in_bounded_memory(tmp_path, namespace):
    """The consumer's group in a process of its own, the producer's in another: 100 MiB go by while it holds its
    first sample; what it takes then is the newest, its process holds a few queues' worth, the rest is counted."""
    release, report, count = tmp_path / "release", tmp_path / "report.json", 400
    path = overload(
        tmp_path,
        namespace,
        "{size: 32, policy: drop_oldest}",
        count,
        f"release: '{release}', report: '{report}'",
        tensor=True,
    )
    tap = Tap(f"{namespace}/x")
    try:
        releaser = threading.Thread(target=lambda: tap.ended.wait(60) and release.touch(), daemon=True)
        releaser.start()
        errors = run_two_groups(path)  # peers, as by default: through a router its sink holds more than asserted
    finally:
        tap.close()
    said = json.loads(report.read_text())
    # samples still on their way when the tap saw the end come after the release, taken as they come: the newest
    assert_newest_kept(said["times"], count, dropped_by(errors["sink"], "sink"), kept_at_most=count // 4)
    assert said["rss_at_release"] - said["rss_at_setup"] < 40 << 20


def assert_producer_held_within(tap: Tap, done: list[float], window: int) -> None:
    """Block's promise, seen from outside: the producer sent sample ``n`` only once its consumer had taken sample
    ``n - window`` (which it takes after its handler of sample ``n - window - 1`` returned)."""
    early = [seq for seq in range(window + 1, len(done)) if tap.seen[seq] < done[seq - window - 1]]
    assert not early, f"sent before the consumer had room for them: {early[:10]}"


def test_block_slows_a_producer_ten_times_faster_than_its_consumer_and_loses_nothing(tmp_path, namespace):
    count = 300
    pipe = pipeline.load(overload(tmp_path, namespace, "{size: 32}", count, "seconds: 0.002"))
    tap = Tap(f"{namespace}/x")
    try:
        runtime = Runtime(pipe, log=lambda line: None)
        assert run_within(runtime, 60, "the blocked run did not end") == 0
        assert wait_for(tap.ended.is_set)
    finally:
        tap.close()
    sink = next(runner for runner in runtime.runners if runner.name == "sink")
    assert [time_ns // PERIOD_NS for time_ns in sink.operator.times] == list(range(count))
    assert sink.stats.dropped == 0
    assert_producer_held_within(tap, sink.operator.done, window=32)


def test_block_across_processes_slows_the_producer_and_loses_nothing(tmp_path, namespace, router):
    count, report = 300, tmp_path / "report.json"
    path = overload(tmp_path, namespace, "{size: 32}", count, f"seconds: 0.002, report: '{report}'")
    tap = Tap(f"{namespace}/x", router)
    try:
        errors = run_two_groups(path, router)
        assert wait_for(tap.ended.is_set)
    finally:
        tap.close()
    said = json.loads(report.read_text())
    assert [time_ns // PERIOD_NS for time_ns in said["times"]] == list(range(count))
    assert dropped_by(errors["sink"], "sink") == 0
    assert_producer_held_within(tap, said["done"], window=32)


def test_flow_echo_started_mid_stream_shows_it_from_where_it_joins(tmp_path, namespace):
    """Each sample's value is its index (a ramp to count - 1): what flow echo shows follows what the pipeline's own
    sink printed before it started, one index after another. Told by the values, not the wall-clock event times,
    which a generator running late on a loaded machine stamps closer together, catching up."""
    count = 100000
    path = tmp_path / "live.yaml"
    path.write_text(f"""
name: live
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, rate_hz: 100, count: {count}, waveform: ramp,
                                           amplitude: {count - 1}, realtime: true}}, outputs: {{out: x}}}}
  - {{name: sink, type: print, inputs: {{in: x}}}}
""")
    run = subprocess.Popen(
        [*FLOW, "run", str(path)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    printed: list[float] = []  # the indices the pipeline's own sink has printed

    def read() -> None:
        for line in run.stdout:
            printed.append(json.loads(line.split(" s: ", 1)[1])["value"])

    threading.Thread(target=read, daemon=True).start()
    try:
        assert wait_for(lambda: len(printed) >= 20, 30), run.stderr.read()  # the stream is flowing
        joined_after = printed[-1]
        echo = subprocess.run(
            [*FLOW, "echo", f"{namespace}/x", "--count", "5"], cwd=ROOT, capture_output=True, text=True, timeout=30
        )
    finally:
        run.send_signal(signal.SIGINT)
        run.communicate(timeout=10)
    assert echo.returncode == 0, echo.stderr
    assert not [line for line in echo.stderr.splitlines() if not line.startswith("flow echo: nothing on ")], echo.stderr
    shown = [json.loads(line.split("]: ", 1)[1])["value"] for line in echo.stdout.splitlines()]
    assert len(shown) == 5 and shown[0] > joined_after, (joined_after, shown)  # none of what went by before it joined
    assert shown == [shown[0] + step for step in range(5)], shown  # no gaps
