"""Shared helpers: unique namespaces, pipelines from text, in-process test operators."""

from __future__ import annotations

import itertools
import os
import time

import pytest

from flowcore import Field, Operator, Params, pipeline, registry
from flowcore.runtime import Runtime

_counter = itertools.count()


@pytest.fixture
def namespace() -> str:
    """A namespace no other test (or leftover process) publishes on."""
    return f"t{os.getpid()}x{next(_counter)}x{time.monotonic_ns() % 100000}"


def load_text(tmp_path, text: str, name: str = "p.yaml") -> pipeline.Pipeline:
    path = tmp_path / name
    path.write_text(text)
    return pipeline.load(path)


def wait_for(condition, seconds: float = 5.0) -> bool:
    """Whether ``condition()`` comes true within ``seconds`` (polled every 10 ms)."""
    deadline = time.monotonic() + seconds
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.01)
    return condition()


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


for _name, _cls in (("test_collect", Collect), ("test_boom", Boom), ("test_sleepy", Sleepy)):
    registry.register(_name, _cls)
