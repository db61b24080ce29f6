"""Replay: a recording played back into a pipeline, as it was recorded, at any speed.

:class:`RecordingPlayer` is the reading part (no runtime): the messages of an MCAP recording (flowcore's own,
or a ROS 2 bag, which :func:`flowcore.recording.read` converts) in log-time order, cut to a time range,
repeated, each with the moment it is due at a given rate. :func:`remap_ports` turns the played channels and a
``remap`` into output ports, merging channels remapped onto one key. :class:`ReplayOperator` is the operator that emits
them, and :class:`flowcore.progress.ProgressBar` the line it draws on a terminal.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from typing import Iterator, Literal

from pydantic import field_validator, model_validator

from flowcore import Field, Operator, Params
from flowcore.progress import ProgressBar
from flowcore.recording import ReadReport, RecordingError, channels, inspect, key_matcher, read, time_range

NS = 1_000_000_000
SLOWEST_RATE = 0.001  # a thousandth of real time; far slower, the waits between messages overflow a timeout


class RecordingPlayer:
    """Plays the messages of an MCAP recording in log-time order, paced for a rate, cut and looped.

    Parameters: ``path`` of the recording; ``keys`` Zenoh key expressions choosing its channels (None: all);
    ``rate`` 1.0 for real time, 2.0 twice as fast, None as fast as possible; ``loop`` plays it again and again,
    each pass later by the span played plus one mean message interval, so event times keep increasing;
    ``start_s`` and ``end_s`` cut it to [start, end) seconds after its first message.

    Iterating gives ``(due_s, key, payload, time_ns)``: the message is due ``due_s`` after the start (None at
    rate max), its payload is the recorded bytes, its event time the recorded log time plus the loop shift.

    >>> import tempfile
    >>> from flowcore.recording import RecordingWriter
    >>> folder = tempfile.TemporaryDirectory()
    >>> with RecordingWriter(folder.name + "/x.mcap") as recording:
    ...     for i in range(3):
    ...         recording.write("arm/cost", "Scalar", b'{"value":%d}' % i, time_ns=i * 500_000_000)
    >>> player = RecordingPlayer(folder.name + "/x.mcap", rate=2.0, start_s=0.5, loop=True)
    >>> player.types
    {'arm/cost': 'Scalar'}
    >>> [(due_s, payload, time_ns) for _, (due_s, key, payload, time_ns) in zip(range(3), player)]
    [(0.0, b'{"value":1}', 500000000), (0.25, b'{"value":2}', 1000000000), (0.5, b'{"value":1}', 1500000000)]
    >>> folder.cleanup()
    """

    def __init__(
        self,
        path,
        keys: list[str] | None = None,
        rate: float | None = 1.0,
        loop: bool = False,
        start_s: float = 0.0,
        end_s: float | None = None,
    ):
        self.path, self.keys, self.rate, self.loop = str(path), keys, rate, loop
        self.report = ReadReport()
        """Whether the recording is whole: where a cut one stops, and why (what is played is what is whole)."""
        self.types = played_types(path, keys, self.report)
        first_last = time_range(path)
        self.origin_ns = first_last[0] if first_last else 0  # offsets count from the first message, whatever is played
        self.start_ns = self.origin_ns + round(start_s * NS)
        if first_last and self.start_ns > first_last[1]:
            raise RecordingError(
                f"{path}: a start {start_s} s in is past its end: its messages span "
                f"{(first_last[1] - first_last[0]) / NS:.3f} s; give a start within that"
            )
        self.end_ns = None if end_s is None else self.origin_ns + round(end_s * NS)
        self.passes = self.shift_ns = 0  # passes completed, and how much later the current one is played

    def __iter__(self) -> Iterator[tuple[float | None, str, bytes, int]]:
        self.passes = self.shift_ns = 0
        first = next(self._read(), None)
        if first is None:
            return
        origin, per_ns = first.time_ns, None if self.rate is None else 1.0 / (self.rate * NS)
        while True:
            shift = self.shift_ns
            if per_ns is None:
                cues = ((None, m.key, m.payload, m.time_ns + shift) for m in self._read())
            else:
                cues = (
                    ((m.time_ns + shift - origin) * per_ns, m.key, m.payload, m.time_ns + shift) for m in self._read()
                )
            if not self.loop:
                yield from cues
                return
            count = 0
            for cue in cues:
                yield cue
                count += 1
            span = cue[3] - shift - origin  # from the first message of a pass to its last
            self.passes += 1
            gap = max(span // (count - 1), 1) if count > 1 and span else NS  # one mean interval; a second if none
            self.shift_ns = shift + span + gap

    def _read(self):
        return read(self.path, self.keys, self.start_ns, self.end_ns)


def played_types(path, keys: list[str] | None, report: ReadReport | None = None) -> dict[str, str]:
    """Recorded key -> message type of the channels of ``path`` that ``keys`` choose; bad input raises a
    :class:`RecordingError` naming the file (missing, not MCAP, no channel matching, unreadable channel).
    ``report`` is told whether the file is whole."""
    read(path, keys, report=report)  # refuses what cannot be played, before anything is read
    matches = key_matcher(keys)
    return {info.key: info.type_name for info in channels(path) if matches(info.key)}


@dataclass(frozen=True)
class Ports:
    """What a replay publishes: ``port_of`` recorded key -> output port, ``types`` port -> message type, ``keys``
    port -> output key (within the namespace, when the YAML wires no outputs)."""

    port_of: dict[str, str]
    types: dict[str, str]
    keys: dict[str, str]


def remap_ports(path, types: dict[str, str], remap: dict[str, str]) -> Ports:
    """The output ports of the played channels ``types`` (recorded key -> message type) under ``remap``.

    A remap key is a recorded key, or a Zenoh key expression with ``*`` or ``**`` standing for every played key
    it matches; an exact entry wins over an expression. A channel is published on its remap target, else on its
    recorded key, and its port is its recorded key. Channels that end up on one key are merged into one port,
    named after that key: a key has one publisher, and the recording is read in log-time order, so the merged
    stream is too. Refused with a :class:`RecordingError` naming ``path``: a remap entry that plays nothing, a
    key two expressions send to different targets, channels of different types on one key (a key carries one
    type), and a merged port that is the port of another channel remapped elsewhere.

    >>> types = {"s/train/pose": "Vector", "s/test1/pose": "Vector", "s/train/psi": "Scalar"}
    >>> ports = remap_ports("x.mcap", types, {"s/*/pose": "pose"})
    >>> ports.port_of
    {'s/train/pose': 'pose', 's/test1/pose': 'pose', 's/train/psi': 's/train/psi'}
    >>> ports.types, ports.keys
    ({'pose': 'Vector', 's/train/psi': 'Scalar'}, {'pose': 'pose', 's/train/psi': 's/train/psi'})
    >>> remap_ports("x.mcap", types, {"s/train/*": "train"})
    Traceback (most recent call last):
    ...
    flowcore.recording.RecordingError: x.mcap: remap puts channels of different types onto key 'train': s/train/pose (Vector) and s/train/psi (Scalar); a key carries one type: remap only channels of one type onto it, and the others onto keys of their own
    """
    exact = {key: target for key, target in remap.items() if "*" not in key}
    try:
        patterns = {key: (key_matcher([key]), target) for key, target in remap.items() if "*" in key}
    except RecordingError as error:
        raise RecordingError(f"{path}: remap: {error}") from None
    played = ", ".join(types)
    unknown = sorted(set(exact) - types.keys())
    if unknown:
        raise RecordingError(f"{path}: remap names {', '.join(unknown)}, which it does not play; keys played: {played}")
    idle = [key for key, (matches, _) in patterns.items() if not any(matches(k) for k in types)]
    if idle:
        raise RecordingError(f"{path}: remap's {', '.join(idle)} matches no key it plays; keys played: {played}")
    target_of = {}
    for key in types:
        if key in exact:
            target_of[key] = exact[key]
            continue
        hits = {pattern: target for pattern, (matches, target) in patterns.items() if matches(key)}
        if len(set(hits.values())) > 1:
            raise RecordingError(
                f"{path}: remap sends {key} to different keys: "
                f"{', '.join(f'{p} -> {t}' for p, t in hits.items())}; give it an entry of its "
                f"own ({key}: <key>), or use expressions that do not overlap"
            )
        target_of[key] = next(iter(hits.values()), key)
    groups: dict[str, list[str]] = {}
    for key, target in target_of.items():
        groups.setdefault(target, []).append(key)
    port_of, port_types, port_keys = {}, {}, {}
    for target, keys in groups.items():
        kinds: dict[str, list[str]] = {}
        for key in keys:
            kinds.setdefault(types[key], []).append(key)
        if len(kinds) > 1:
            found = " and ".join(f"{', '.join(same)} ({kind})" for kind, same in kinds.items())
            raise RecordingError(
                f"{path}: remap puts channels of different types onto key '{target}': {found}; a key "
                f"carries one type: remap only channels of one type onto it, and the others onto "
                f"keys of their own"
            )
        port = keys[0] if len(keys) == 1 else target
        if len(keys) > 1 and target in types and target_of[target] != target:
            raise RecordingError(
                f"{path}: remap merges {', '.join(keys)} onto '{target}', which is also the port of "
                f"channel {target}, remapped to '{target_of[target]}'; merge them onto another key"
            )
        port_types[port], port_keys[port] = next(iter(kinds)), target
        port_of.update((key, port) for key in keys)
    return Ports(port_of, port_types, port_keys)


class ReplayParams(Params):
    path: str = Field(description="MCAP recording: flowcore's own or a ROS 2 bag; relative to the working directory")
    keys: list[str] | None = Field(
        None, min_length=1, description="Zenoh key expressions of the recorded keys to play; default: every channel"
    )
    remap: dict[str, str] = Field(
        {},
        description="recorded key, or key expression (swivel/*/hand_pose), -> key it is "
        "published on, within the namespace, when the YAML wires no "
        "outputs; channels of one type remapped onto one key are merged "
        "into one output, in log-time order; default: the recorded key",
    )
    rate: float | Literal["max"] = Field(
        1.0,
        description="1.0 real time, 0.5 half speed, 10 ten times as fast; "
        "max: as fast as the pipeline takes them (lossless)",
    )
    loop: bool = Field(False, description="play again from the start until the pipeline is stopped")
    start_s: float = Field(0.0, ge=0, description="skip this much of the recording, s after its first message")
    end_s: float | None = Field(None, gt=0, description="stop this long after its first message, s; default: its end")

    @field_validator("rate", mode="before")
    @classmethod
    def _positive_or_max(cls, rate):
        if rate == "max" or (isinstance(rate, (int, float)) and not isinstance(rate, bool) and rate >= SLOWEST_RATE):
            return rate
        raise ValueError(f"rate is a factor of real time of at least {SLOWEST_RATE} (1.0 = real time) or 'max'")

    @model_validator(mode="after")
    def _range(self):
        if self.end_s is not None and self.end_s <= self.start_s:
            raise ValueError(f"end_s ({self.end_s}) must come after start_s ({self.start_s})")
        return self


class ReplayOperator(Operator):
    """Plays an MCAP recording into the pipeline: each chosen channel on its own output (those remapped onto one
    key on one), recorded bytes as they are, recorded times as event times, then end of stream.

    Its outputs are the recorded keys of ``path`` that ``keys`` choose, read from the file when the pipeline is
    validated. With no ``outputs:`` in the YAML each is published on its recorded key (or ``remap``'s), within
    the namespace; ``outputs: {recorded/key: other/key}`` wires chosen ones instead. Channels of one type that
    ``remap`` puts onto one key are one output, named after that key, playing them all in log-time order
    (:func:`remap_ports`): a recording's segments (train, then test1 ...) as one stream. At ``rate: max`` the
    pipeline is lossless and deterministic. On a terminal it draws a :class:`ProgressBar` on stderr.

    >>> import tempfile
    >>> from flowcore.recording import RecordingWriter
    >>> folder = tempfile.TemporaryDirectory()
    >>> with RecordingWriter(folder.name + "/x.mcap") as recording:
    ...     recording.write("arm/cost", "Scalar", b'{"value":1}', time_ns=7)
    >>> params = ReplayParams(path=folder.name + "/x.mcap", rate="max", remap={"arm/cost": "cost"})
    >>> ReplayOperator.ports(params), ReplayOperator.default_output_keys(params)
    (({}, {'arm/cost': 'Scalar'}), {'arm/cost': 'cost'})
    >>> from flowcore.testing import OperatorHarness
    >>> replay = OperatorHarness(ReplayOperator, params)
    >>> replay.run()
    >>> replay.emitted
    [Emitted(port='arm/cost', data=b'{"value":1}', time_ns=7)]
    >>> folder.cleanup()
    """

    Params = ReplayParams

    @classmethod
    def ports(cls, params: ReplayParams) -> tuple[dict[str, str], dict[str, str]]:
        types = RecordingPlayer(params.path, params.keys, start_s=params.start_s).types  # refuses what cannot play
        return {}, remap_ports(params.path, types, params.remap).types

    @classmethod
    def default_output_keys(cls, params: ReplayParams) -> dict[str, str]:
        return remap_ports(params.path, played_types(params.path, params.keys), params.remap).keys

    def setup(self) -> None:
        p = self.params
        self.player = RecordingPlayer(p.path, p.keys, None if p.rate == "max" else p.rate, p.loop, p.start_s, p.end_s)
        self.port_of = remap_ports(p.path, self.player.types, p.remap).port_of
        report = self.player.report
        if not report.complete:  # what it plays is what is whole: said, as flow view says it
            print(
                f"{self.name}: {p.path} is cut short at byte {report.stopped_at} ({report.reason}); its intact part "
                f"is played (`flow recover` saves it as a complete file)",
                file=sys.stderr,
            )

    def run(self) -> None:
        bar = self._progress_bar()
        started, emit, port_of = time.monotonic(), self.emit, self.port_of
        for count, (due_s, key, payload, time_ns) in enumerate(self.player, 1):
            if due_s is not None and (delay := started + due_s - time.monotonic()) > 0:
                if self.wait(delay):
                    break
            elif not count & 63 and self.stopping:  # not waiting (max rate, or late): a few more are not published
                break
            emit(port_of[key], payload, time_ns)
            if bar is not None:
                bar.passes = self.player.passes
                bar.update(time_ns - self.player.shift_ns, count, time.monotonic())
        if bar is not None:
            bar.close()

    def _progress_bar(self) -> ProgressBar | None:
        if not ProgressBar.wanted(sys.stderr):
            return None
        player = self.player
        ends = [c.end_ns for c in inspect(player.path).channels if c.key in player.types and c.end_ns is not None]
        end_ns = max(ends, default=player.start_ns) + 1
        if player.end_ns is not None:
            end_ns = min(end_ns, player.end_ns)
        return ProgressBar(sys.stderr, f"{self.name} {os.path.basename(player.path)}", player.start_ns, end_ns)
