"""The time-series views' tracks: scalar series (JointState, Scalar, Vector, an Imu's vectors) and the text log
(Event). Rows that share their times are buffered together and sent as one column per series."""

from __future__ import annotations

import numpy as np
import orjson
import rerun as rr

from flowcore.viewer.robot import RobotShapes
from flowcore.viewer.scene import Frame, RobotDrawing, quaternions_of, xyz
from flowcore.viewer.track import Groups, Rows, Series, Track, entity_path, uniform


def _array(values: list, shape: tuple[int, ...], what: str) -> np.ndarray:
    """``values`` as a float array of samples x ``shape``; ValueError says what does not fit."""
    array = np.asarray(values, dtype=float)
    if array.shape[1:] != shape:
        raise ValueError(f"{what} has {array.shape[1] if array.ndim > 1 else 0} values for {shape[0]} names")
    return array


class PlotTrack(Track):
    """A key drawn as scalar series, in groups that share rows (the joints of one field, the elements of a vector)."""

    def __init__(self, key, type_name, config, extent):
        super().__init__(key, type_name, config, extent)
        self._plots = Groups()

    def _add_series(self, group: tuple, names, values: np.ndarray, times, sequences, *prefix: str) -> None:
        """Buffer ``values`` (samples x names) as the series ``/KEY/PREFIX/NAME``."""
        self._plots.rows(group, self._series, names, prefix).append(times, sequences, values)

    def _series(self, names, prefix: tuple[str, ...]) -> list[Series]:
        """The series ``/KEY/PREFIX/NAME``, named ``PREFIX/NAME`` (``LAST_KEY_PART/NAME`` without a prefix), in
        the plot ``KEY PREFIX`` of their own."""
        label = "/".join((*prefix, "")) if prefix else self.key.rsplit("/", 1)[-1] + "/"
        plot = " ".join((self.key, *prefix))
        return [Series(entity_path(self.key, *prefix, name), self.key, label + name, plot) for name in names]

    def send(self, stream) -> None:
        for series, rows in self._plots.pending():
            indexes, blocks = rows.take()
            values = np.concatenate(blocks)
            for column, one in enumerate(series):
                stream.send_columns(one.entity, indexes, rr.Scalars.columns(scalars=values[:, column]))

    def series(self) -> list[Series]:
        return [one for series, _ in self._plots.items.values() for one in series]


def _names(first: dict, length: int) -> tuple[str, ...]:
    """The ``name`` list of a sample, or the indexes "0", "1", ... (``length`` of them) without one (or with an
    empty one: ROS's "not given")."""
    names = first.get("name")
    return tuple(names) if names else tuple(str(index) for index in range(length))


class JointStateTrack(PlotTrack):
    FIELDS = ("position", "velocity", "effort")

    def __init__(self, key, type_name, config, extent, robot: RobotShapes | None = None):
        super().__init__(key, type_name, config, extent)
        self.robot = None if robot is None else RobotDrawing(robot, entity_path(key, "robot"), extent)

    def add(self, datas, times, sequences):
        first = uniform(datas)
        fields = self._measured(first)
        if len(datas) > 1 and any(self._measured(data) != fields for data in datas):
            raise ValueError("samples with other fields measured in one block")  # then they are added one by one
        lengths = {name: len(first[name]) for name in fields}
        if not first.get("name") and len(set(lengths.values())) > 1:
            raise ValueError(f"joint arrays of different lengths {lengths} and no name list to tell the joints apart")
        names = _names(first, max(lengths.values(), default=0))
        arrays = {name: _array([data[name] for data in datas], (len(names),), name) for name in fields}
        if self.robot is not None and "position" in arrays:
            self.robot.add(names if first.get("name") else None, arrays["position"], times, sequences)
        for name, values in arrays.items():
            self._add_series((name, names), names, values, times, sequences, name)

    def _measured(self, data: dict) -> list[str]:
        """The fields a sample measures: an empty list is ROS's "not measured"."""
        return [name for name in self.FIELDS if data.get(name)]

    def send(self, stream):
        super().send(stream)
        if self.robot is not None:
            self.robot.send(stream)

    def scene(self):
        return [] if self.robot is None else [self.robot.root]

    def notes(self):
        if self.robot is None or not self.robot.lacking:
            return []
        lacking = ", ".join(map(repr, sorted(self.robot.lacking)))
        return [f"{self.key}: robot {self.robot.shapes.name} has no joint {lacking}: drawn without it, plotted with it"]


class ScalarTrack(PlotTrack):
    def add(self, datas, times, sequences):
        values = np.array([[data["value"]] for data in datas], dtype=float)
        self._plots.rows((), self._one_series).append(times, sequences, values)

    def _one_series(self) -> list[Series]:
        return [Series(self.root, self.key, self.key.rsplit("/", 1)[-1], self.key)]


class VectorTrack(PlotTrack):
    def add(self, datas, times, sequences):
        first = uniform(datas)
        names = _names(first, len(first["values"]))
        self._add_series(
            names, names, _array([data["values"] for data in datas], (len(names),), "values"), times, sequences
        )


class ImuTrack(PlotTrack):
    VECTORS = ("angular_velocity", "linear_acceleration")
    AXES = ("x", "y", "z")

    def __init__(self, key, type_name, config, extent):
        super().__init__(key, type_name, config, extent)
        self.frame = Frame(entity_path(key, "orientation"), config.axis_length, extent)

    def add(self, datas, times, sequences):
        first = uniform(datas)
        quaternions = quaternions_of([data["orientation"] for data in datas]) if "orientation" in first else None
        for name in self.VECTORS:
            if name in first:
                self._add_series((name,), self.AXES, xyz([data[name] for data in datas]), times, sequences, name)
        if quaternions is not None:
            self.frame.add(times, sequences, np.zeros((len(datas), 3)), quaternions)

    def send(self, stream):
        super().send(stream)
        self.frame.send(stream)

    def scene(self):
        return [self.frame.entity] if self.frame.seen else []


class EventTrack(Track):
    def __init__(self, key, type_name, config, extent):
        super().__init__(key, type_name, config, extent)
        self._rows = Rows()

    @staticmethod
    def _text(data: dict) -> str:
        text = data["kind"] + (f": {data['text']}" if data.get("text") else "")
        return text + (" " + orjson.dumps(data["data"]).decode() if data.get("data") else "")

    def add(self, datas, times, sequences):
        self._rows.append(times, sequences, [self._text(data) for data in datas])

    def send(self, stream):
        if self._rows.blocks:
            indexes, blocks = self._rows.take()
            texts = [text for block in blocks for text in block]
            stream.send_columns(self.root, indexes, rr.TextLog.columns(text=texts))

    def logs(self):
        return [self.root]
