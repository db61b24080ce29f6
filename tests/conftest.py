"""Shared helpers: unique namespaces, pipelines from text, in-process test operators."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh
from hypothesis import settings

from flowcore import Field, Operator, Params, bus, pipeline, registry
from flowcore.runtime import Runtime

_counter = itertools.count()

# Hypothesis profiles for the fuzz tests (tests/test_fuzz.py). ``ci``, the default, runs a bounded and fixed set of
# examples, the same on every run; ``long`` (``--hypothesis-profile long``, or FLOWCORE_HYPOTHESIS_PROFILE=long)
# explores many random ones. Neither keeps a database: nothing is written into the repository.
settings.register_profile("ci", max_examples=40, deadline=None, database=None, derandomize=True, print_blob=True)
settings.register_profile("long", max_examples=1000, deadline=None, database=None, print_blob=True)
settings.load_profile(os.environ.get("FLOWCORE_HYPOTHESIS_PROFILE", "ci"))


def pytest_configure(config) -> None:
    config.addinivalue_line(
        "markers",
        "fuzz: hypothesis-generated input (pipelines, recordings, samples); "
        "`-m fuzz --hypothesis-profile long` runs many more examples",
    )


@pytest.fixture
def namespace() -> str:
    """A namespace no other test (or leftover process) publishes on."""
    return f"t{os.getpid()}x{next(_counter)}x{time.monotonic_ns() % 100000}"


@pytest.fixture
def router() -> str:
    """The endpoint of a Zenoh router of the test's own (what `flow router` runs) on a free loopback port: a
    pipeline whose zenoh: line is ``meeting_at(endpoint)`` meets only the sessions that connect there (its groups,
    a plain session of the test's), not another run on the machine, as through the rendezvous on 7447."""
    session, [endpoint] = bus.open_router([bus.LOOPBACK])
    yield endpoint
    session.close()


def meeting_at(endpoint: str) -> str:
    """The zenoh: line of a pipeline whose groups meet only at ``endpoint``, as `flow run --connect` makes them."""
    return f"zenoh: {{mode: client, connect: {{endpoints: ['{endpoint}']}}}}"


def client_of(endpoint: str) -> zenoh.Session:
    """A Zenoh session of the test's own that meets the others only at ``endpoint`` (a :func:`router`'s)."""
    return bus.open_session({"mode": "client", "connect": {"endpoints": [endpoint]}})


def unavailable(reason: str) -> None:
    """Skip a test this machine cannot run, saying why; under CI (``.ci/run`` sets CI, on a machine it has set up
    to run everything: root, network namespaces, a Vulkan driver) fail instead, so nothing is skipped unseen."""
    if os.environ.get("CI"):
        pytest.fail(f"CI cannot run this test: {reason}")
    pytest.skip(reason)


def load_text(tmp_path, text: str, name: str = "p.yaml") -> pipeline.Pipeline:
    path = tmp_path / name
    path.write_text(text)
    return pipeline.load(path)


def run_within(runtime: Runtime, seconds: float, hung: str) -> int:
    """``runtime.run()``'s exit code; a run still going after ``seconds`` is stopped, and the test fails saying
    ``hung``."""
    codes = []
    thread = threading.Thread(target=lambda: codes.append(runtime.run()))
    thread.start()
    thread.join(seconds)
    if thread.is_alive():
        runtime.stop()
        pytest.fail(hung)
    return codes[0]


def run_groups(*runtimes: Runtime, seconds: float, hung: str) -> list[int]:
    """Run the groups side by side (each its own Zenoh session, as in processes of their own); their exit codes,
    which they must all give within ``seconds``."""
    codes: dict[int, int] = {}
    threads = [threading.Thread(target=lambda i=i, r=r: codes.__setitem__(i, r.run())) for i, r in enumerate(runtimes)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(seconds)
    if any(thread.is_alive() for thread in threads):
        for runtime in runtimes:
            runtime.stop()
        pytest.fail(hung)
    return [codes[i] for i in range(len(runtimes))]


def pip_install(package: Path, target: Path) -> None:
    """Install the package in folder ``package`` (no dependencies, no build isolation) into folder ``target``, as a
    user's operator package would be: the test fails with pip's words if it cannot."""
    installed = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation", "--target"]
        + [str(target), "."],
        cwd=package,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert installed.returncode == 0, installed.stderr


def wait_for(condition, seconds: float = 5.0) -> bool:
    """Whether ``condition()`` comes true within ``seconds`` (polled every 10 ms)."""
    deadline = time.monotonic() + seconds
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.01)
    return condition()


def subscribed_outside(runtime: Runtime, operator: str, port: str) -> bool:
    """Whether a Zenoh subscriber of another session (a test's own) has reached the publisher of ``operator``'s
    output ``port``: what it publishes from now on reaches it."""
    runner = next(runner for runner in runtime.runners if runner.name == operator)
    return runner.outputs.outputs[port].publisher.matching_status.matching


CLOSED_LOOP = Path(__file__).resolve().parent.parent / "pipelines" / "closed_loop.yaml"


def closed_loop_text(namespace: str, duration_s: float, live: bool = False) -> str:
    """pipelines/closed_loop.yaml for ``duration_s`` of targets in ``namespace``, recording nothing; ``live``: as its
    comment says to run it live (the arm on the wall clock, the targets in real time, the controller taking what
    arrives)."""
    text = (
        CLOSED_LOOP.read_text()
        .replace("duration_s: 10", f"duration_s: {duration_s}")
        .replace("namespace: closed_loop", f"namespace: {namespace}")
    )
    if live:
        text = (
            text.replace("amplitude: 0.4}", "amplitude: 0.4, realtime: true}")
            .replace("initial_state: true}", "initial_state: true, mode: wallclock}")
            .replace("    type: joint_pd\n", "    type: joint_pd\n    order: arrival\n")
        )
    return "\n".join(line for line in text.splitlines() if not line.startswith(("record:", "rerun:")))


def run(pipe: pipeline.Pipeline) -> tuple[int, dict[str, Operator], Runtime]:
    runtime = Runtime(pipe, log=lambda line: None)
    code = runtime.run()
    return code, {r.name: r.operator for r in runtime.runners}, runtime


class Collect(Operator):
    """Keeps every sample it receives, in order, with its port."""

    inputs = {"a": "*"}

    class Params(Params):
        ports: int = Field(1, ge=1, le=2, description="how many inputs: a, or a and b")

    @classmethod
    def ports(cls, params):
        return ({"a": "*", "b": "*"} if params.ports == 2 else {"a": "*"}), {}

    def setup(self) -> None:
        self.seen: list = []
        self.ended = False

    def on_sample(self, port, sample) -> None:
        self.seen.append((port, sample.time_ns, sample.data))

    def on_end(self) -> None:
        self.ended = True


class Boom(Operator):
    """Raises on the sample with index ``at``; passes the others through."""

    inputs = {"in": "Scalar"}
    outputs = {"out": "Scalar"}

    class Params(Params):
        at: int = 3

    def setup(self) -> None:
        self.index = 0

    def on_sample(self, port, sample) -> None:
        self.index += 1
        if self.index - 1 == self.params.at:
            raise ValueError("boom")
        self.emit("out", sample.data)


class Sleepy(Operator):
    """Blocks for ``seconds`` on every sample, like a training step."""

    inputs = {"in": "*"}

    class Params(Params):
        seconds: float = 0.2

    def setup(self) -> None:
        self.handled = 0

    def on_sample(self, port, sample) -> None:
        time.sleep(self.params.seconds)
        self.handled += 1


class SlowToRejoin(Operator):
    """A consumer whose setup, started anew (``setups`` already holds a line: it was set up before), waits until
    the file ``release`` exists, as a model loaded from disk would take its time (nor does it look whether the
    run stops meanwhile); each setup appends a line to ``setups`` as it begins, and each sample's event time is
    appended to ``log`` as it is taken."""

    inputs = {"in": "*"}

    class Params(Params):
        setups: str = ""
        release: str = ""
        log: str = ""

    def setup(self) -> None:
        again = os.path.exists(self.params.setups)
        with open(self.params.setups, "a") as setups:
            setups.write(f"{os.getpid()}\n")
        while again and not os.path.exists(self.params.release):
            time.sleep(0.01)

    def on_sample(self, port, sample) -> None:
        with open(self.params.log, "a") as log:
            log.write(f"{sample.time_ns}\n")


class Burst(Operator):
    """Emits ``factor`` samples on ``fine`` for each one it takes, and nothing on ``idle``."""

    inputs = {"in": "Scalar"}
    outputs = {"fine": "Scalar", "idle": "Scalar"}

    class Params(Params):
        factor: int = 100

    def on_sample(self, port, sample) -> None:
        for _ in range(self.params.factor):
            self.emit("fine", sample.data)


class Split(Operator):
    """Passes each sample on ``busy``, and every ``every``-th on ``sparse`` too."""

    inputs = {"in": "Scalar"}
    outputs = {"busy": "Scalar", "sparse": "Scalar"}

    class Params(Params):
        every: int = 50

    def setup(self) -> None:
        self.taken = 0

    def on_sample(self, port, sample) -> None:
        self.emit("busy", sample.data)
        if self.taken % self.params.every == 0:
            self.emit("sparse", sample.data)
        self.taken += 1


class Ticker(Operator):
    """A thread of its own emits the instance's number every 10 ms; the third sample it takes raises. Every
    instance made is kept in ``Ticker.made``."""

    inputs = {"in": "Scalar"}
    outputs = {"out": "Scalar"}
    made: list = []

    def setup(self) -> None:
        self.number, self.taken = len(Ticker.made), 0
        Ticker.made.append(self)
        self.thread = threading.Thread(target=self._tick, daemon=True)
        self.thread.start()

    def _tick(self) -> None:
        while not self.wait(0.01):
            self.emit("out", {"value": float(self.number)}, time.time_ns())

    def on_sample(self, port, sample) -> None:
        self.taken += 1
        if self.taken == 3:
            raise ValueError("tick")


class Clock(Operator):
    """Takes an input it never hears from; a thread of its own emits event times 0 s, 1 s, 2 s ... every
    ``period_s`` of wall time, the first after ``first_s``, ``ticks`` times (default: until the run stops)."""

    inputs = {"in": "Scalar"}
    outputs = {"out": "Scalar"}

    class Params(Params):
        first_s: float = 0.3
        period_s: float = 1.5
        ticks: int | None = None

    def setup(self) -> None:
        threading.Thread(target=self._tick, daemon=True).start()

    def _tick(self) -> None:
        second, pause = 0, self.params.first_s
        while second != self.params.ticks and not self.wait(pause):
            self.emit("out", {"value": float(second)}, second * 1_000_000_000)
            second, pause = second + 1, self.params.period_s


class Lingering(Operator):
    """Holds the first sample until the run stops, then raises as an emit on the closed session does. Counts its
    set-ups in ``Lingering.setups``."""

    inputs = {"in": "*"}
    setups: list = []

    def setup(self) -> None:
        Lingering.setups.append(self)

    def on_sample(self, port, sample) -> None:
        self.wait(30)
        raise zenoh.ZError("session closed")


class Halver(Operator):
    """A controller that halves the error: on each measured state x it commands (target - x) / 2, under the latest
    target; a state that comes before any target waits for the first one."""

    inputs = {"target": "Scalar", "state": "Scalar"}
    outputs = {"command": "Scalar"}

    def setup(self) -> None:
        self.target = self.unanswered = None

    def on_sample(self, port, sample) -> None:
        if port == "target":
            self.target = sample.data["value"]
        else:
            self.unanswered = sample.data["value"]
        if self.target is not None and self.unanswered is not None:
            self.emit("command", {"value": (self.target - self.unanswered) / 2})
            self.unanswered = None


class Integrator(Operator):
    """A plant that integrates: it starts at ``initial`` at event time 0 and adds each command to its state,
    emitting the new state ``step_ns`` after the command (``step_ns: 0`` answers at the command's own time, which a
    loop refuses)."""

    inputs = {"command": "Scalar"}
    outputs = {"state": "Scalar"}

    class Params(Params):
        initial: float = 0.0
        step_ns: int = 1_000_000
        emit_first: bool = True

    def setup(self) -> None:
        self.state = self.params.initial
        if self.params.emit_first:
            self.emit("state", {"value": self.state}, 0)

    def on_sample(self, port, sample) -> None:
        self.state += sample.data["value"]
        self.emit("state", {"value": self.state}, sample.time_ns + self.params.step_ns)


for _name, _cls in (
    ("test_halver", Halver),
    ("test_integrator", Integrator),
    ("test_collect", Collect),
    ("test_boom", Boom),
    ("test_sleepy", Sleepy),
    ("test_burst", Burst),
    ("test_slow_to_rejoin", SlowToRejoin),
    ("test_split", Split),
    ("test_ticker", Ticker),
    ("test_lingering", Lingering),
    ("test_clock", Clock),
):
    registry.register(_name, _cls)
