"""The ground the tracks of :mod:`flowcore.viewer.mapping` stand on: the entity paths and timelines, what the
views need to know of the data (:class:`Series`, :class:`Layout`, :class:`Extent`), rows buffered until they are
sent as columns, and :class:`Track`, the entities of one key.

>>> entity_path("arm/state", "position", "a1")
'/arm/state/position/a1'
>>> extent = Extent()
>>> extent.include(np.array([[0.0, 0.0, 0.5], [1.0, -2.0, 0.0]]))
>>> extent.low.tolist(), extent.high.tolist()
([0.0, -2.0, 0.0], [1.0, 0.0, 0.5])
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import rerun as rr

from flowcore.viewer.config import RerunConfig

TIME, SEQUENCE = "time", "sequence"


def entity_path(key: str, *parts: str) -> str:
    """The entity path of ``key`` (a Zenoh key: ``/``-separated) with ``parts`` below it, each part escaped."""
    return "/" + "/".join(rr.escape_entity_path_part(part) for part in (*key.split("/"), *parts))


def trail_path(key: str) -> str:
    """The entity of the path drawn of the Pose ``key``: ``/KEY#path``, beside the key's entity, not below it (the
    key's entity carries the pose's transform, which would move everything below it with the pose); ``#`` is in
    no Zenoh key, so no key's entity is there."""
    return entity_path(key + "#path")


@dataclass(frozen=True)
class Series:
    """One plotted line: its ``entity``, the ``key`` it comes from, its ``name`` (shared by the same quantity on
    other keys: ``position/a1``, ``swivel_angle``) and the ``plot`` it goes in when no other key shares the name."""

    entity: str
    key: str
    name: str
    plot: str


@dataclass(frozen=True)
class Layout:
    """What the views need to know of the data seen so far: plotted series, 3-D entities, text logs, tensors,
    images, and the 3-D entities drawn as trails (every row up to the time cursor, not the latest)."""

    series: tuple[Series, ...] = ()
    scene: tuple[str, ...] = ()
    logs: tuple[str, ...] = ()
    tensors: tuple[str, ...] = ()
    images: tuple[str, ...] = ()
    trails: tuple[str, ...] = ()


class Extent:
    """The box around everything drawn in 3-D so far (m): ``low`` and ``high`` corners, None before any point."""

    def __init__(self):
        self.low: np.ndarray | None = None
        self.high: np.ndarray | None = None

    def include(self, points: np.ndarray) -> None:
        points = points.reshape(-1, 3)
        low, high = points.min(axis=0), points.max(axis=0)
        self.low = low if self.low is None else np.minimum(self.low, low)
        self.high = high if self.high is None else np.maximum(self.high, high)


class Rows:
    """Buffered blocks of rows of a group of entities that share their times: event times, sequence numbers and
    values (an array per block, samples first; a list for texts)."""

    __slots__ = ("blocks",)

    def __init__(self):
        self.blocks: list[tuple] = []

    def append(self, times, sequences, values) -> None:
        self.blocks.append((times, sequences, values))

    def take(self) -> tuple[list[rr.TimeColumn], list]:
        """The two timeline columns and the value blocks; the rows are cleared."""
        times = np.concatenate([np.asarray(block[0], dtype=np.int64) for block in self.blocks])
        sequences = np.concatenate([np.asarray(block[1], dtype=np.int64) for block in self.blocks])
        values = [block[2] for block in self.blocks]
        self.blocks = []
        indexes = [
            rr.TimeColumn(TIME, timestamp=times.view("datetime64[ns]")),
            rr.TimeColumn(SEQUENCE, sequence=sequences),
        ]
        return indexes, values


class Groups:
    """Rows by group id; a group is created once with what ``make(*args)`` returns for it (its series, ...)."""

    def __init__(self):
        self.items: dict[tuple, tuple[object, Rows]] = {}

    def rows(self, group: tuple, make: Callable, *args) -> Rows:
        found = self.items.get(group)
        if found is None:
            found = self.items[group] = (make(*args), Rows())
        return found[1]

    def pending(self):
        """(what ``make`` gave, rows) of the groups with rows to send."""
        return [(made, rows) for made, rows in self.items.values() if rows.blocks]


def uniform(datas: list[dict]) -> dict:
    """The first of ``datas``, after checking that all have its fields and its ``name`` list (ValueError
    otherwise: the mapper then adds the samples one by one)."""
    first = datas[0]
    keys, names = first.keys(), first.get("name")
    if len(datas) > 1 and not all(data.keys() == keys and data.get("name") == names for data in datas):
        raise ValueError("samples of different shapes in one block")
    return first


class Track:
    """The entities of one key: ``add`` checks and buffers a block of decoded samples of one shape (ValueError if
    they cannot be shown; nothing is buffered then), ``send`` sends what is buffered. Subclasses fill the parts of
    :class:`Layout` they draw."""

    def __init__(self, key: str, type_name: str, config: RerunConfig, extent: Extent):
        self.key, self.type_name, self.config, self.extent = key, type_name, config, extent
        self.root = entity_path(key)

    def add(self, datas: list[dict], times: list[int], sequences: range) -> None:
        raise NotImplementedError

    def send(self, stream: rr.RecordingStream) -> None:
        raise NotImplementedError

    def series(self) -> list[Series]:
        return []

    def scene(self) -> list[str]:
        return []

    def logs(self) -> list[str]:
        return []

    def tensors(self) -> list[str]:
        return []

    def images(self) -> list[str]:
        return []

    def trails(self) -> list[str]:
        return []

    def notes(self) -> list[str]:
        return []
