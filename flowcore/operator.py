"""The operator base class: declared ports, validated parameters, handlers, emit.

An operator is a plain object. The runtime gives it an ``emit`` callback and a
stop event and calls its handlers on one thread of its own; a test can do the
same with a list::

    >>> from flowcore.operator import Operator, Params, Field
    >>> class Double(Operator):
    ...     inputs = {"x": "Scalar"}
    ...     outputs = {"y": "Scalar"}
    ...     def on_sample(self, port, sample):
    ...         self.emit("y", {"value": 2 * sample.data["value"]}, sample.time_ns)
    >>> out = []
    >>> op = Double(emit=lambda port, data, time_ns: out.append((port, data, time_ns)))
    >>> from flowcore.wire import Sample
    >>> op.on_sample("x", Sample("k", "x", 5, {"value": 1.5}, b""))
    >>> out
    [('y', {'value': 3.0}, 5)]
"""

from __future__ import annotations

import threading
from collections import Counter
from typing import Any, Callable, ClassVar

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator  # noqa: F401  (Field: the API)

from flowcore.wire import Sample

EmitFn = Callable[[str, Any, "int | None"], None]
WantedFn = Callable[[str], bool]


INT64_MAX = (1 << 63) - 1
"""The largest event time (ns), sequence number or count that the wire, MCAP and numpy hold."""


class Params(BaseModel):
    """Base of every operator's parameters: unknown names are refused, and so are NaN and infinity (a duration or
    a gain of inf fails only later, without naming the parameter). So are values that overflow later, by the
    names' convention: a parameter named ``*_s`` is a time in seconds, whose nanoseconds must fit an int64 event
    time (292 years); ``rate_hz`` a rate, whose period must; and no whole number may pass an int64."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    @field_validator("*", mode="after")
    @classmethod
    def _fits_int64(cls, value: Any, info: ValidationInfo) -> Any:
        name = info.field_name or ""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return value
        if name.endswith("_s") and abs(value) * 1e9 > INT64_MAX:
            raise ValueError(
                f"{value:g} s is past what an event time holds (int64 ns: {INT64_MAX / 1e9:.3g} s, "
                f"292 years); give at most {INT64_MAX / 1e9:.3g}"
            )
        if name == "rate_hz" and 0 < value and 1e9 / value > INT64_MAX:
            raise ValueError(
                f"{value:g} Hz is a period past what an event time holds (int64 ns, 292 years); give "
                f"at least {1e9 / INT64_MAX:.3g}"
            )
        if isinstance(value, int) and abs(value) > INT64_MAX:
            raise ValueError(f"{value} is past what an int64 holds; give at most {INT64_MAX}")
        return value


def _nowhere(port: str, data: Any, time_ns: int | None = None) -> None:
    pass


def _everyone(port: str) -> bool:
    return True


def _no_one(port: str) -> bool:
    return False


_RETIRED = threading.Event()
_RETIRED.set()


class Operator:
    """Base class of flowcore operators.

    Subclasses declare ``inputs`` and ``outputs`` (port name -> message type name,
    ``"*"`` for an input that takes any type), a ``Params`` model, and implement
    ``on_sample`` (operators with inputs) or ``run`` (sources). ``on_end`` is
    called once every input has ended, before the outputs end.
    """

    inputs: ClassVar[dict[str, str]] = {}
    outputs: ClassVar[dict[str, str]] = {}
    Params: ClassVar[type[Params]] = Params
    counts: ClassVar[dict[str, str]] = {}
    """What the names it :meth:`count` s mean (name -> meaning), for ``flow operators NAME``: the run summary shows
    them as ``NAME=N``."""

    def __init__(
        self,
        params: Params | None = None,
        *,
        name: str | None = None,
        emit: EmitFn | None = None,
        stop: threading.Event | None = None,
        wanted: WantedFn | None = None,
    ):
        """``emit``, ``stop`` and ``wanted`` are the runtime's (:meth:`emit`, :attr:`stopping`, :meth:`wanted`);
        without them what it emits goes nowhere, it stops never, and every output is wanted."""
        self.params = params if params is not None else type(self).Params()
        self.name = name or type(self).__name__
        self.counters: Counter[str] = Counter()
        self._emit = emit or _nowhere
        self._stop = stop or threading.Event()
        self._wanted = wanted or _everyone

    @classmethod
    def ports(cls, params: Params) -> tuple[dict[str, str], dict[str, str]]:
        """Input and output port types for these parameters (override when they depend on them)."""
        return dict(cls.inputs), dict(cls.outputs)

    @classmethod
    def default_output_keys(cls, params: Params) -> dict[str, str]:
        """Port -> key where the operator publishes when its YAML wires no outputs (replay: the recorded keys)."""
        return {}

    def setup(self) -> None:
        """Load models, open files: called on the operator's thread before any sample."""

    def on_sample(self, port: str, sample: Sample) -> None:
        raise NotImplementedError(f"{type(self).__name__} has inputs but no on_sample")

    def on_end(self) -> None:
        """All inputs have ended (or a source's run returned): emit final results here."""

    def run(self) -> None:
        """A source's body: emit samples until done or until ``self.stopping``."""

    def emit(self, port: str, data: Any, time_ns: int | None = None) -> None:
        """Publish ``data`` (a JSON-able dict; an array on a Tensor port; or the payload's bytes) on an output port.

        ``time_ns`` is the event time; by default, that of the input sample being handled.
        """
        self._emit(port, data, time_ns)

    def wanted(self, port: str) -> bool:
        """Whether what the operator would emit on output ``port`` reaches anyone now: false when nothing takes it
        (no operator of the pipeline takes its key, nothing records or views it, no Zenoh subscriber matches it, or
        the port is not wired), so that a handler may skip computing it. The answer is for now only: a subscriber
        may come (or go) during a run, so ask at each emit it would spare, not once in ``setup``; asking is cheap.
        Emitting what no one wants is still allowed, and goes nowhere. Outside the runtime (a test's harness, a
        plain call) every output is wanted.

        >>> class Arm(Operator):
        ...     outputs = {"state": "Scalar", "pose": "Scalar"}
        >>> Arm().wanted("pose"), Arm(wanted=lambda port: port == "state").wanted("pose")
        (True, False)
        """
        return self._wanted(port)

    def count(self, what: str, n: int = 1) -> None:
        """Add ``n`` to a named counter reported in the run summary (``clipped``, ``refused``...); a count of 0
        adds no name: the summary shows what happened, and a declared count never made reads as 0 through
        :meth:`flowcore.api.RunResult.figure`."""
        if n:
            self.counters[what] += n

    @property
    def stopping(self) -> bool:
        """True once the pipeline is stopping: a source's ``run`` returns soon after."""
        return self._stop.is_set()

    def wait(self, seconds: float) -> bool:
        """Sleep up to ``seconds``, waking early when stopping; returns ``self.stopping``."""
        return self._stop.wait(seconds)

    def retire(self) -> None:
        """The runtime's, when ``on_error: restart`` replaces this instance: from now on it is stopping (a thread
        of its own sees that at its next look or wait), what it emits goes nowhere (and nothing is wanted) and what it
        counts is its own."""
        self._stop = _RETIRED
        self.emit = self._emit = _nowhere
        self._wanted = _no_one
        self.counters = Counter()
