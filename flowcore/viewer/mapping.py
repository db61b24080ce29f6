"""One mapping from flowcore samples to Rerun entities, used by the live sink and by ``flow view`` alike.

============ ============================================= ==================================================
type         entities (``KEY`` is the sample's key)         archetypes
============ ============================================= ==================================================
JointState   ``/KEY/position/JOINT`` (and velocity, effort) Scalars, one series per joint
  + robot    ``/KEY/robot/BODY`` (key bound in ``robots``)  Transform3D per sample; static Capsules3D, Boxes3D,
                                                            Cylinders3D, Ellipsoids3D from the MJCF geoms
Pose         ``/KEY``                                       Transform3D; static TransformAxes3D
  + trail    ``/KEY#path`` (key in ``trails``)              LineStrips3D: one segment per sample
Points3D     ``/KEY/points``, ``/KEY/bones``                Points3D (labelled), LineStrips3D
Scalar       ``/KEY``                                       Scalars
Vector       ``/KEY/NAME`` (NAME the index without names)   Scalars
Imu          ``/KEY/angular_velocity/X`` (and linear_       Scalars; Transform3D with axes
             acceleration), ``/KEY/orientation``
Event        ``/KEY``                                       TextLog ("kind: text {data}")
Tensor       ``/KEY``                                       Tensor; Image for uint8 H x W (x 1, 3 or 4), and
                                                            for a bool mask (white where True): logged one
                                                            by one (Rerun has no batches of them)
============ ============================================= ==================================================

Every row is on two timelines: ``time`` (the event time as a timestamp) and ``sequence`` (the sample's index on
its key, counting the unusable ones too, so it matches a recording's MCAP sequence numbers). Samples are buffered
and sent with ``send_columns``, one call per entity and flush: ``rr.log`` per sample is far too slow for a
pipeline's rates (docs/performance.md, "Rerun"). Each key is a track: the plotted ones and the text log are in
:mod:`flowcore.viewer.plots`, the 3-D ones in :mod:`flowcore.viewer.scene`, the tensors in
:mod:`flowcore.viewer.tensors`, on the common ground of :mod:`flowcore.viewer.track`.

>>> import rerun as rr
>>> mapper = Mapper()
>>> mapper.add("arm/state", "JointState", b'{"name": ["a1", "a2"], "position": [0.1, 0.2]}', time_ns=5)
>>> mapper.add("arm/cost", "Scalar", b'{"value": null}', time_ns=5)
>>> [series.entity for series in mapper.layout().series]
['/arm/state/position/a1', '/arm/state/position/a2']
>>> print(mapper.problems["arm/cost"])
arm/cost: 1 sample not shown; the first, at 5 ns: not a valid Scalar: value: Input should be a valid number (got None: JSON's null, which is what a NaN or infinity emitted becomes on the wire)
>>> mapper.send(rr.RecordingStream("doctest"))  # a stream without a sink: the columns go nowhere
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import rerun as rr

from flowcore import messages
from flowcore.viewer.config import RerunConfig, unfit_robots
from flowcore.viewer.plots import EventTrack, ImuTrack, JointStateTrack, ScalarTrack, VectorTrack
from flowcore.viewer.robot import RobotError, RobotShapes, mjcf_path
from flowcore.viewer.scene import PointsTrack, PoseTrack
from flowcore.viewer.tensors import TensorTrack
from flowcore.viewer.track import SEQUENCE, TIME, Extent, Layout, Series, Track, entity_path, trail_path

__all__ = [
    "SEQUENCE",
    "TIME",
    "Extent",
    "Layout",
    "Mapper",
    "Problem",
    "Series",
    "check_robots",
    "entity_path",
    "trail_path",
]

_BLOCK = 1024
"""Samples decoded and mapped at once: enough to amortise the per-call costs, few enough that the decoded
payloads never pile up (a far larger block costs more per sample, in garbage collection)."""


@dataclass
class Problem:
    """Samples of one key that could not be shown: how many, and why the first one could not."""

    key: str
    count: int
    first_time_ns: int
    reason: str

    def __str__(self) -> str:
        samples = "1 sample" if self.count == 1 else f"{self.count} samples"
        return f"{self.key}: {samples} not shown; the first, at {self.first_time_ns} ns: {self.reason}"


_TRACKS: dict[str, type[Track]] = {
    "JointState": JointStateTrack,
    "Pose": PoseTrack,
    "Points3D": PointsTrack,
    "Scalar": ScalarTrack,
    "Vector": VectorTrack,
    "Imu": ImuTrack,
    "Event": EventTrack,
    "Tensor": TensorTrack,
}


def check_robots(robots: dict[str, str], keys_types: dict[str, str]) -> None:
    """Refuse, before any sample, a robot bound to a key it cannot draw (:func:`~flowcore.viewer.config.unfit_robots`)."""
    if problems := unfit_robots(robots, keys_types):
        raise RobotError(problems[0])


class Mapper:
    """Turns samples into buffered Rerun columns; :meth:`send` sends them to a recording stream.

    Not thread-safe: one thread adds and sends (the sink's worker, the converter). Samples that cannot be shown
    are counted in :attr:`problems` (key -> :class:`Problem`), never raised. Robot bindings are loaded here, so a
    bad one is refused before any sample: RobotError names the key.
    """

    def __init__(self, config: RerunConfig | None = None):
        self.config = config or RerunConfig()
        self.robots: dict[str, RobotShapes] = {}
        for key, robot in self.config.robots.items():
            try:
                self.robots[key] = RobotShapes(mjcf_path(robot))
            except RobotError as error:
                raise RobotError(f"rerun.robots: key {key!r}: {error}") from None
        self.problems: dict[str, Problem] = {}
        self.extent = Extent()
        self.pending = 0
        self._tracks: dict[str, Track] = {}
        self._sequences: dict[str, int] = {}
        self._decoders: dict[str, Callable[[bytes], dict]] = {}

    def add(self, key: str, type_name: str, payload: bytes, time_ns: int) -> None:
        """Buffer one sample: ``payload`` (JSON bytes of a ``type_name``) at event time ``time_ns`` on ``key``."""
        self.add_many(key, type_name, [payload], [time_ns])

    def add_many(self, key: str, type_name: str, payloads: list[bytes], times: list[int]) -> None:
        """Buffer samples of one key in order: ``payloads[i]`` at event time ``times[i]``. A block whose samples
        all decode and share a shape is mapped at once (numpy, one FK loop); otherwise sample by sample, so each
        unusable one is counted alone."""
        first = self._sequences.get(key, 0)
        self._sequences[key] = first + len(payloads)
        for start in range(0, len(payloads), _BLOCK):  # decoded samples are short-lived: the GC stays cheap
            end = start + _BLOCK
            self._add(key, type_name, payloads[start:end], times[start:end], first + start)

    def _add(self, key: str, type_name: str, payloads, times, first: int) -> None:
        """:meth:`add_many` of samples whose sequence numbers start at ``first``."""
        try:
            track = self._tracks.get(key) or self._new_track(key, type_name)
            if track.type_name != type_name:
                raise ValueError(f"the key carries {track.type_name}; a {type_name} sample cannot join it")
            decode = self._decoder(type_name)
        except ValueError as error:
            self._count_problem(key, times[0], error, len(payloads))
            return
        try:
            track.add([decode(payload) for payload in payloads], times, range(first, first + len(payloads)))
        except (ValueError, KeyError) as error:  # InvalidPayload and RobotError are ValueErrors
            if len(payloads) == 1:
                self._count_problem(key, times[0], error)
                return
            for index in range(len(payloads)):
                self._add(key, type_name, payloads[index : index + 1], times[index : index + 1], first + index)
            return
        self.pending += len(payloads)

    def send(self, stream: rr.RecordingStream) -> None:
        """Send every buffered sample to ``stream`` as columns (one ``send_columns`` per entity)."""
        for track in self._tracks.values():
            track.send(stream)
        self.pending = 0

    @property
    def notes(self) -> list[str]:
        """What was shown other than the samples said (the joints a robot lacks, left out of its drawing)."""
        return [note for key in sorted(self._tracks) for note in self._tracks[key].notes()]

    def keys(self) -> list[str]:
        """The keys seen so far that have a view."""
        return sorted(self._tracks)

    def layout(self) -> Layout:
        """The series, 3-D entities, logs, tensors, images and trails of the keys seen so far, in key order."""
        tracks = [self._tracks[key] for key in sorted(self._tracks)]
        return Layout(
            tuple(one for track in tracks for one in track.series()),
            tuple(entity for track in tracks for entity in track.scene()),
            tuple(entity for track in tracks for entity in track.logs()),
            tuple(entity for track in tracks for entity in track.tensors()),
            tuple(entity for track in tracks for entity in track.images()),
            tuple(entity for track in tracks for entity in track.trails()),
        )

    def _new_track(self, key: str, type_name: str) -> Track:
        cls = _TRACKS.get(type_name)
        if cls is None:
            raise ValueError(f"no Rerun view for message type {type_name!r}; views exist for {', '.join(_TRACKS)}")
        if key in self.robots:
            if cls is not JointStateTrack:
                raise ValueError(f"rerun.robots binds it to a robot, but it carries {type_name}, not JointState")
            track = JointStateTrack(key, type_name, self.config, self.extent, self.robots[key])
        else:
            track = cls(key, type_name, self.config, self.extent)
        self._tracks[key] = track
        return track

    def _decoder(self, type_name: str) -> Callable[[bytes], dict]:
        decode = self._decoders.get(type_name)
        if decode is None:
            decode = self._decoders[type_name] = messages.get(type_name).decode
        return decode

    def _count_problem(self, key: str, time_ns: int, error: Exception, count: int = 1) -> None:
        problem = self.problems.get(key)
        if problem is None:
            reason = str(error) if not isinstance(error, KeyError) else f"missing field {error.args[0]!r}"
            self.problems[key] = Problem(key, count, time_ns, reason)
        else:
            problem.count += count
