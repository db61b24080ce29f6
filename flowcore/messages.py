"""Message types: the payloads that travel on Zenoh keys and into MCAP.

Each structured type is a TypedDict validated by pydantic (in Rust) and published
as JSON with its JSON Schema. Field names follow
ROS/Foxglove conventions. NaN and infinity are refused: JSON has no spelling for
them, and a sensor that produces one has a fault worth counting. A received payload
is read strictly: a number must be a JSON number (an integer will do for a float),
not a string or a boolean; :meth:`MessageType.check` of what an operator is about
to emit takes what converts (numpy arrays, tuples).

Bulk arrays (images, depth maps, EMG windows, point clouds) travel as a
:class:`TensorType` ("Tensor"): raw bytes in NumPy's ``.npy`` format, because a
megabyte of JSON numbers takes many times a raw Zenoh hop to parse (docs/performance.md,
"Messages").

Third-party packages add their own types with :func:`register`.
"""

from __future__ import annotations

import functools
import io
import math
import tokenize
from typing import Any, List

import numpy as np
import orjson
from pydantic import AfterValidator, ConfigDict, Field, TypeAdapter, ValidationError
from typing_extensions import Annotated, NotRequired, TypedDict

from flowcore.wire import JSON_MEDIA, NPY_MEDIA

_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)
"""Strict and finite for the whole type, not a constraint on each number, which reads a payload faster
(docs/performance.md, "Messages")."""


class Vector3(TypedDict):
    __pydantic_config__ = _STRICT
    x: float
    y: float
    z: float


class Quaternion(TypedDict):
    __pydantic_config__ = _STRICT
    x: float
    y: float
    z: float
    w: float


class JointState(TypedDict):
    """Joint names with positions (rad or m), velocities (rad/s or m/s) and efforts (N m or N), as sensor_msgs/JointState."""

    __pydantic_config__ = _STRICT
    name: NotRequired[List[str]]
    position: NotRequired[List[float]]
    velocity: NotRequired[List[float]]
    effort: NotRequired[List[float]]


class Pose(TypedDict):
    """Position (m) and unit-quaternion orientation of a frame, as geometry_msgs/Pose."""

    __pydantic_config__ = _STRICT
    position: Vector3
    orientation: Quaternion
    frame_id: NotRequired[str]


class Scalar(TypedDict):
    """One number, for example a cost or a predicted angle."""

    __pydantic_config__ = _STRICT
    value: float


class Vector(TypedDict):
    """A list of numbers with optional names, for example a feature vector."""

    __pydantic_config__ = _STRICT
    values: List[float]
    name: NotRequired[List[str]]


class Points3D(TypedDict):
    """Named 3-D points (m), for example skeleton joints from a depth camera."""

    __pydantic_config__ = _STRICT
    name: List[str]
    points: List[Annotated[List[float], Field(min_length=3, max_length=3)]]
    frame_id: NotRequired[str]


class Imu(TypedDict):
    """Inertial sample as sensor_msgs/Imu: orientation, angular velocity (rad/s), linear acceleration (m/s^2)."""

    __pydantic_config__ = _STRICT
    orientation: NotRequired[Quaternion]
    angular_velocity: Vector3
    linear_acceleration: NotRequired[Vector3]
    frame_id: NotRequired[str]


def _finite_everywhere(value: Any) -> Any:
    """``value`` when every number in it is finite: a free-form field keeps the rule the typed fields have (JSON
    cannot carry NaN, and pydantic's parser would take the literal NaN)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{value} is not a finite number")
    for part in value.values() if isinstance(value, dict) else value if isinstance(value, list) else ():
        _finite_everywhere(part)
    return value


class Event(TypedDict):
    """Something that happened: a drift detection, a model update, a phase change."""

    __pydantic_config__ = _STRICT
    kind: str
    text: NotRequired[str]
    data: NotRequired[Annotated[dict[str, Any], AfterValidator(_finite_everywhere)]]


class MessageType:
    """A named JSON payload type: its validator and its JSON Schema.

    ``media_type`` is what the Zenoh encoding says before the type's name; ``message_encoding`` is the MCAP
    channel's message encoding.
    """

    media_type = JSON_MEDIA
    message_encoding = "json"

    def __init__(self, name: str, typed_dict: type):
        self.name = name
        self.adapter = TypeAdapter(typed_dict)
        self.read = self.adapter.validator.validate_json
        """Parse and validate a payload, raising a ValueError (:meth:`why` says it in a line): pydantic-core's own
        validator, no Python call around it, for the runtime's receiving loop."""
        self.schema = self.adapter.json_schema()
        self.schema.setdefault("title", name)

    def decode(self, payload: bytes) -> dict:
        """Parse and validate ``payload``; raise :class:`InvalidPayload` saying what is wrong."""
        try:
            return self.read(payload)
        except ValidationError as error:
            raise InvalidPayload(self.why(error)) from None

    def why(self, error: ValueError) -> str:
        """What :attr:`read` found wrong, in a line: the first of pydantic's errors, where and what it got."""
        return f"not a valid {self.name}: {_first_error(error)}"

    def check(self, data: dict) -> dict:
        """Validate an already-decoded payload (what an operator is about to emit)."""
        try:
            return self.adapter.validate_python(data, strict=False)
        except ValidationError as error:
            raise InvalidPayload(self.why(error)) from None

    def encode(self, data: Any) -> bytes:
        """The payload of ``data`` (a JSON-able dict; numpy arrays become lists)."""
        return encode(data)

    def mcap_schema(self) -> tuple[str, bytes] | None:
        """The MCAP schema (encoding, data) of a channel of this type; None for a self-describing payload."""
        return "jsonschema", orjson.dumps(self.schema, option=orjson.OPT_SORT_KEYS)

    def __repr__(self) -> str:
        return f"MessageType({self.name!r})"


class InvalidPayload(ValueError):
    """A payload that does not decode or does not match its message type."""


def _first_error(error: ValidationError) -> str:
    first = error.errors()[0]
    where = ".".join(str(part) for part in first["loc"]) or "payload"
    said = f"{where}: {first['msg']} (got {first.get('input')!r:.60}"
    if first["type"] == "float_type" and first.get("input", ...) is None:  # JSON's null, what orjson makes of NaN
        said += ": JSON's null, which is what a NaN or infinity emitted becomes on the wire"
    return said + ")"


class TensorType(MessageType):
    """An n-dimensional array of numbers or booleans, carried as its bytes: the "Tensor" message type.

    The payload is the array in NumPy's ``.npy`` format (version 1.0: a magic string, a short header that gives
    dtype, order and shape, then the raw data), which any NumPy reads with ``np.load`` and which is simple to
    read in other languages. A handler gets a read-only array that views the received bytes (the one copy is
    Zenoh's, out of its buffer), so a megabyte costs no parsing; copy the array to change it. NaN and infinity
    are kept (a depth camera marks pixels without a return so). Object, string and structured dtypes are
    refused: only numbers travel as bytes.

    In MCAP the channel's message encoding is ``npy``, with no schema: the header describes every message.

    >>> tensor = get("Tensor")
    >>> payload = tensor.encode(np.arange(6, dtype=np.float32).reshape(2, 3))
    >>> array = tensor.decode(payload)
    >>> array.dtype, array.shape, float(array[1, 2]), array.flags.writeable
    (dtype('float32'), (2, 3), 5.0, False)
    >>> tensor.decode(payload[:-4])
    Traceback (most recent call last):
    ...
    flowcore.messages.InvalidPayload: not a valid Tensor: its header announces 24 bytes of float32 data, 20 follow
    >>> print(text(array))
    float32 (2, 3): min 0, max 5
    """

    media_type = NPY_MEDIA
    message_encoding = "npy"

    def __init__(self):
        self.name = "Tensor"
        self.schema = None  # no JSON Schema: the .npy header describes each payload
        self.read = self.decode  # raises InvalidPayload, which says it all

    def decode(self, payload: bytes) -> np.ndarray:
        try:
            shape, order, dtype, offset = _npy_header(
                payload[: _NPY_PREAMBLE + int.from_bytes(payload[8:10], "little")]
            )
        except ValueError as error:
            raise InvalidPayload(f"not a valid {self.name}: {error}") from None
        count = math.prod(shape)  # Python's ints: NumPy's product wraps around for a shape of (2**32, 2**32)
        data = len(payload) - offset
        if data != count * dtype.itemsize:
            raise InvalidPayload(
                f"not a valid {self.name}: its header announces {count * dtype.itemsize} bytes "
                f"of {dtype} data, {data} follow"
            )
        return np.frombuffer(payload, dtype, count, offset).reshape(shape, order=order)

    def why(self, error: ValueError) -> str:
        return str(error)

    def check(self, data: Any) -> np.ndarray:
        array = np.asarray(data)
        try:
            _numeric(array.dtype)
        except ValueError as error:
            raise InvalidPayload(f"not a valid {self.name}: {error}") from None
        return array

    def encode(self, data: Any) -> bytes:
        """The ``.npy`` bytes of ``data`` (an array, or what ``np.asarray`` makes one of)."""
        stream = io.BytesIO()
        np.lib.format.write_array(stream, self.check(data), version=(1, 0), allow_pickle=False)
        return stream.getvalue()

    def mcap_schema(self) -> None:
        return None

    def __repr__(self) -> str:
        return f"TensorType({self.name!r})"


_NPY_PREAMBLE = 10  # magic string (6 bytes), version (2), header length (uint16)


@functools.lru_cache(maxsize=256)
def _npy_header(preamble: bytes) -> tuple[tuple[int, ...], str, np.dtype, int]:
    """Shape, order, dtype and data offset of an .npy version 1.0 preamble; ValueError says what is wrong. Cached:
    NumPy parses the header as a Python literal, slowly, and a stream's tensors share a few headers."""
    stream = io.BytesIO(preamble)
    try:
        if np.lib.format.read_magic(stream) != (1, 0):
            raise ValueError("flowcore reads .npy version 1.0")
        shape, fortran_order, dtype = np.lib.format.read_array_header_1_0(stream)
    except (ValueError, tokenize.TokenError) as error:  # NumPy lets tokenize's error out (a bracket left open)
        raise ValueError(f"not an .npy array ({error})") from None
    _numeric(dtype)
    if not all(type(size) is int and size >= 0 for size in shape):  # NumPy's reader lets -2, True through
        raise ValueError(f"its shape {shape!r} is not whole numbers of at least 0")
    return shape, "F" if fortran_order else "C", dtype, len(preamble)


def _numeric(dtype: np.dtype) -> None:
    """ValueError unless ``dtype`` is a plain number or bool type (no objects, strings or records)."""
    if dtype.kind not in "biufc" or dtype.fields is not None:  # numpy's kinds: bool, int, uint, float, complex
        raise ValueError(f"dtype {dtype} is not a number or bool type")


_TYPES: dict[str, MessageType] = {}


def register(name: str, typed_dict: type) -> MessageType:
    """Make ``name`` usable as a port type; returns its :class:`MessageType`."""
    return _add(MessageType(name, typed_dict))


def _add(message_type: MessageType) -> MessageType:
    if message_type.name in _TYPES:
        raise ValueError(f"message type {message_type.name!r} is already registered")
    _TYPES[message_type.name] = message_type
    return message_type


def get(name: str) -> MessageType:
    """The message type called ``name``; KeyError lists the known ones."""
    try:
        return _TYPES[name]
    except KeyError:
        raise KeyError(f"unknown message type {name!r}; known: {', '.join(sorted(_TYPES))}") from None


def names() -> list[str]:
    return sorted(_TYPES)


def by_message_encoding(encoding: str) -> MessageType | None:
    """The type of a self-describing MCAP message encoding (``npy``: Tensor), or None."""
    return next(
        (one for one in _TYPES.values() if one.mcap_schema() is None and one.message_encoding == encoding), None
    )


for _type in (JointState, Pose, Scalar, Vector, Points3D, Imu, Event):
    register(_type.__name__, _type)
_add(TensorType())


def encode(data: Any) -> bytes:
    """JSON bytes of a structured payload; numpy arrays and scalars become lists and numbers."""
    return orjson.dumps(data, option=orjson.OPT_SERIALIZE_NUMPY)


def text(data: Any) -> str:
    """A decoded payload for a terminal (``flow echo``, the print sink): its JSON; a Tensor's dtype, shape and
    range."""
    if isinstance(data, np.ndarray):
        if data.size == 0 or data.dtype.kind == "c":
            return f"{data.dtype} {data.shape}"
        return f"{data.dtype} {data.shape}: min {data.min():.6g}, max {data.max():.6g}"
    return orjson.dumps(data).decode()
