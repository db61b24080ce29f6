"""Message types: the JSON payloads that travel on Zenoh keys and into MCAP.

Each type is a TypedDict validated by pydantic (in Rust, about 2 us for a 7-joint
state) and published with its JSON Schema. Field names follow ROS/Foxglove
conventions. NaN and infinity are refused: JSON has no spelling for them, and a
sensor that produces one has a fault worth counting.

Third-party packages add their own types with :func:`register`.
"""

from __future__ import annotations

from typing import Any, List

import orjson
from pydantic import ConfigDict, Field, TypeAdapter, ValidationError
from typing_extensions import Annotated, NotRequired, TypedDict

Finite = Annotated[float, Field(allow_inf_nan=False)]
_STRICT = ConfigDict(extra="forbid")


class Vector3(TypedDict):
    __pydantic_config__ = _STRICT
    x: Finite
    y: Finite
    z: Finite


class Quaternion(TypedDict):
    __pydantic_config__ = _STRICT
    x: Finite
    y: Finite
    z: Finite
    w: Finite


class JointState(TypedDict):
    """Joint names with positions (rad or m), velocities (rad/s or m/s) and efforts (N m or N), as sensor_msgs/JointState."""

    __pydantic_config__ = _STRICT
    name: NotRequired[List[str]]
    position: NotRequired[List[Finite]]
    velocity: NotRequired[List[Finite]]
    effort: NotRequired[List[Finite]]


class Pose(TypedDict):
    """Position (m) and unit-quaternion orientation of a frame, as geometry_msgs/Pose."""

    __pydantic_config__ = _STRICT
    position: Vector3
    orientation: Quaternion
    frame_id: NotRequired[str]


class Scalar(TypedDict):
    """One number, for example a cost or a predicted angle."""

    __pydantic_config__ = _STRICT
    value: Finite


class Vector(TypedDict):
    """A list of numbers with optional names, for example a feature vector."""

    __pydantic_config__ = _STRICT
    values: List[Finite]
    name: NotRequired[List[str]]


class Points3D(TypedDict):
    """Named 3-D points (m), for example skeleton joints from a depth camera."""

    __pydantic_config__ = _STRICT
    name: List[str]
    points: List[Annotated[List[Finite], Field(min_length=3, max_length=3)]]
    frame_id: NotRequired[str]


class Imu(TypedDict):
    """Inertial sample as sensor_msgs/Imu: orientation, angular velocity (rad/s), linear acceleration (m/s^2)."""

    __pydantic_config__ = _STRICT
    orientation: NotRequired[Quaternion]
    angular_velocity: Vector3
    linear_acceleration: NotRequired[Vector3]
    frame_id: NotRequired[str]


class Event(TypedDict):
    """Something that happened: a drift detection, a model update, a phase change."""

    __pydantic_config__ = _STRICT
    kind: str
    text: NotRequired[str]
    data: NotRequired[dict[str, Any]]


class MessageType:
    """A named payload type: its validator and its JSON Schema."""

    def __init__(self, name: str, typed_dict: type):
        self.name = name
        self.adapter = TypeAdapter(typed_dict)
        self._validate_json = self.adapter.validator.validate_json  # pydantic-core's own: 0.45 us a call less
        self.schema = self.adapter.json_schema()
        self.schema.setdefault("title", name)

    def decode(self, payload: bytes) -> dict:
        """Parse and validate ``payload``; raise :class:`InvalidPayload` saying what is wrong."""
        try:
            return self._validate_json(payload)
        except ValidationError as error:
            raise InvalidPayload(f"not a valid {self.name}: {_first_error(error)}") from None

    def check(self, data: dict) -> dict:
        """Validate an already-decoded payload (what an operator is about to emit)."""
        try:
            return self.adapter.validate_python(data)
        except ValidationError as error:
            raise InvalidPayload(f"not a valid {self.name}: {_first_error(error)}") from None

    def schema_json(self) -> bytes:
        return orjson.dumps(self.schema, option=orjson.OPT_SORT_KEYS)

    def __repr__(self) -> str:
        return f"MessageType({self.name!r})"


class InvalidPayload(ValueError):
    """A payload that does not decode or does not match its message type."""


def _first_error(error: ValidationError) -> str:
    first = error.errors()[0]
    where = ".".join(str(part) for part in first["loc"]) or "payload"
    return f"{where}: {first['msg']} (got {first.get('input')!r:.60})"


_TYPES: dict[str, MessageType] = {}


def register(name: str, typed_dict: type) -> MessageType:
    """Make ``name`` usable as a port type; returns its :class:`MessageType`."""
    if name in _TYPES:
        raise ValueError(f"message type {name!r} is already registered")
    _TYPES[name] = MessageType(name, typed_dict)
    return _TYPES[name]


def get(name: str) -> MessageType:
    """The message type called ``name``; KeyError lists the known ones."""
    try:
        return _TYPES[name]
    except KeyError:
        raise KeyError(f"unknown message type {name!r}; known: {', '.join(sorted(_TYPES))}") from None


def names() -> list[str]:
    return sorted(_TYPES)


for _type in (JointState, Pose, Scalar, Vector, Points3D, Imu, Event):
    register(_type.__name__, _type)


def encode(data: Any) -> bytes:
    """JSON bytes of a payload; numpy arrays and scalars become lists and numbers."""
    return orjson.dumps(data, option=orjson.OPT_SERIALIZE_NUMPY)
