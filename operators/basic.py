"""Operators for wiring and tests: a signal generator, a gain/offset map, a printing sink."""

from __future__ import annotations

import sys
import time
from typing import Literal

import numpy as np
from pydantic import model_validator

from flowcore import Field, Operator, Params, Sample, messages
from flowcore.operator import INT64_MAX

Message = Literal["Vector", "Scalar", "JointState", "Tensor"]


class GeneratorParams(Params):
    waveform: Literal["sine", "ramp", "noise"] = Field("sine", description="shape of every channel")
    message: Message = Field("Vector", description="message type emitted on 'out'")
    channels: int = Field(
        1,
        ge=1,
        le=1 << 20,
        description="values per sample (ignored for Scalar); a Tensor's are float64, 131072 make 1 MiB",
    )
    rate_hz: float = Field(100.0, gt=0, le=1e7, description="sample rate, Hz (event-time spacing)")
    count: int | None = Field(None, ge=1, description="samples to emit; default: duration_s * rate_hz")
    duration_s: float = Field(1.0, gt=0, description="length in event time, s (when count is not given)")
    amplitude: float = Field(1.0, description="peak value (sine, noise std: not negative) or final value (ramp)")
    frequency_hz: float = Field(1.0, ge=0, description="sine frequency, Hz; channel k is phase-shifted by k*pi/4")
    seed: int = Field(0, description="noise seed: the same seed gives the same samples")
    realtime: bool = Field(
        False,
        description="pace samples at rate_hz on the wall clock and stamp them with it; "
        "false: as fast as the pipeline takes them, event time from 0",
    )

    @model_validator(mode="after")
    def _ends_within_an_event_time(self) -> "GeneratorParams":
        if self.count is not None and (self.count - 1) / self.rate_hz * 1e9 > INT64_MAX:
            end_s = (self.count - 1) / self.rate_hz
            raise ValueError(
                f"count {self.count} at rate_hz {self.rate_hz:g} ends {end_s:.3g} s in, past what an "
                f"event time holds (int64 ns, 292 years); give a smaller count"
            )
        return self

    @model_validator(mode="after")
    def _noise_spreads(self) -> "GeneratorParams":
        if self.waveform == "noise" and self.amplitude < 0:
            raise ValueError(
                f"amplitude is the noise's standard deviation: give one of at least 0, not {self.amplitude}"
            )
        return self


class GeneratorOperator(Operator):
    """Emits a sine, ramp or noise signal at a fixed rate for a number of samples.

    As fast as possible (the default) the event times are ``i / rate_hz`` from
    zero, so every run emits the same samples; ``realtime: true`` paces them on
    the wall clock and stamps them with it, like a live sensor.

    >>> from flowcore.testing import OperatorHarness
    >>> g = OperatorHarness(GeneratorOperator, message="Scalar", count=3, rate_hz=10, waveform="ramp", amplitude=2.0)
    >>> g.run()
    >>> [data["value"] for data in g.data("out")], g.times("out")
    ([0.0, 1.0, 2.0], [0, 100000000, 200000000])
    """

    outputs = {"out": "Vector"}
    Params = GeneratorParams

    @classmethod
    def ports(cls, params: GeneratorParams):
        return {}, {"out": params.message}

    def values(self, index: int, total: int, rng: np.random.Generator) -> np.ndarray:
        p = self.params
        width = 1 if p.message == "Scalar" else p.channels
        if p.waveform == "sine":
            phase = 2 * np.pi * p.frequency_hz * index / p.rate_hz + np.arange(width) * np.pi / 4
            return p.amplitude * np.sin(phase)
        if p.waveform == "ramp":
            return np.full(width, p.amplitude * index / max(total - 1, 1))
        return rng.normal(0.0, p.amplitude, width)

    def message(self, values: np.ndarray) -> dict | np.ndarray:
        kind = self.params.message
        if kind == "Scalar":
            return {"value": float(values[0])}
        if kind == "JointState":
            return {"name": [f"joint{k + 1}" for k in range(len(values))], "position": values}
        if kind == "Tensor":
            return values
        return {"values": values}

    def run(self) -> None:
        p = self.params
        total = p.count or max(1, round(p.duration_s * p.rate_hz))
        rng = np.random.default_rng(p.seed)
        period_ns = 1e9 / p.rate_hz
        started = time.monotonic()
        for index in range(total):
            if self.stopping:
                return
            if p.realtime:
                if self.wait(max(0.0, started + index / p.rate_hz - time.monotonic())):
                    return
                stamp = time.time_ns()
            else:
                stamp = round(index * period_ns)
            self.emit("out", self.message(self.values(index, total, rng)), stamp)


class MapParams(Params):
    message: Message = Field("Vector", description="message type on 'in' and 'out'")
    gain: float = Field(1.0, description="multiplies every number")
    offset: float = Field(0.0, description="added to every number after the gain")


class MapOperator(Operator):
    """Passes samples through, applying ``gain * x + offset`` to every number.

    With the defaults it is a passthrough: the payload bytes are forwarded as they came.

    >>> from flowcore.testing import OperatorHarness
    >>> m = OperatorHarness(MapOperator, message="Scalar", gain=2.0, offset=1.0)
    >>> m.feed("in", {"value": 3.0}, time_ns=0)
    >>> m.data("out")
    [{'value': 7.0}]
    """

    inputs = {"in": "Vector"}
    outputs = {"out": "Vector"}
    Params = MapParams

    @classmethod
    def ports(cls, params: MapParams):
        return {"in": params.message}, {"out": params.message}

    def on_sample(self, port: str, sample: Sample) -> None:
        p = self.params
        if p.gain == 1.0 and p.offset == 0.0:
            self.emit("out", sample.payload)
        else:
            self.emit("out", _affine(sample.data, p.gain, p.offset))


def _affine(value, gain: float, offset: float):
    """``gain * x + offset`` applied to every number in a JSON value or a Tensor's array; strings stay."""
    if isinstance(value, dict):
        return {k: _affine(v, gain, offset) for k, v in value.items()}
    if isinstance(value, list):
        return [_affine(v, gain, offset) for v in value]
    numeric = value.dtype.kind in "iufc" if isinstance(value, np.ndarray) else isinstance(value, (int, float))
    if numeric and not isinstance(value, bool):
        return gain * value + offset
    return value


class PrintParams(Params):
    every: int = Field(1, ge=1, description="print one sample in this many")
    width: int = Field(100, ge=20, description="characters of payload shown per line")


class PrintOperator(Operator):
    """Prints samples as ``key @ event time: payload`` on standard output; takes any type."""

    inputs = {"in": "*"}
    Params = PrintParams

    def setup(self) -> None:
        self.seen = 0

    def on_sample(self, port: str, sample: Sample) -> None:
        if self.seen % self.params.every == 0:
            text = messages.text(sample.data)
            if len(text) > self.params.width:
                text = text[: self.params.width - 3] + "..."
            print(f"{sample.key} @ {sample.time_ns / 1e9:.3f} s: {text}", file=sys.stdout, flush=True)
        self.seen += 1
