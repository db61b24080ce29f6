"""Motion capture of a person (BVH) as a swivel recording: the right arm's shoulder, elbow, wrist and hand, the 6-D
hand pose and the elbow swivel angle, in the frames and with the sign of :mod:`operators.swivel.human_arm`.

:class:`BVHArm` reads a BVH file (parsed by pybvh) into an :class:`ArmCapture` of numpy arrays, usable without the
runtime; :class:`BVHImporter` is the ``flow import`` importer of ``.bvh`` files (the ``flowcore.importers`` entry
point ``bvh``), which writes one trajectory of it in the layout of ``recordings/swivel.mcap``.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path
from typing import Literal, NamedTuple

import numpy as np

from flowcore import Field, Params
from operators.swivel.human_arm import EULER_NAMES, HAND, euler_from_rotation, quaternion_from_rotation, swivel_angle

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
"""Metres per unit of a BVH file's offsets and root positions."""
UPPER_ARM_RANGE = (0.15, 0.5)
"""Upper-arm lengths (m) that ``unit="auto"`` takes for a person's: the one unit that puts the arm's in it."""
WRIST_NAMES = ("RightHand", "RightWrist", "Right_Hand", "R_Hand", "RHand", "R_Wrist")
"""Joint names taken for the right wrist, in this order (case and a ``prefix:`` such as ``mixamorig:`` aside)."""
ARM_POINTS = ("shoulder", "elbow", "wrist", "hand")


class BVHError(ValueError):
    """A BVH file that cannot be imported; the message names the file, the line where it can, and what is right."""


class ArmCapture(NamedTuple):
    """One capture's right arm, frame by frame, in the body frame (m; see :class:`BVHArm`). Frames where the swivel
    angle is undefined are left out of every array and counted in ``left_out``."""

    time_s: np.ndarray
    """(F,) the frames' times from the capture's first frame, s."""
    points: np.ndarray
    """(F, 4, 3) shoulder, elbow, wrist and hand (:data:`ARM_POINTS`), m."""
    hand_rotation: np.ndarray
    """(F, 3, 3) the hand frame of :mod:`operators.swivel.human_arm` in the body frame."""
    swivel: np.ndarray
    """(F,) elbow swivel angle, rad (:func:`operators.swivel.human_arm.swivel_angle`, gravity as the reference)."""
    frames: int
    """Frames in the file."""
    left_out: dict[str, int]
    """Frames left out, by reason: ``straight arm`` and ``axis along gravity``."""

    def hand_pose(self) -> np.ndarray:
        """(F, 6) the paper's 6-D hand pose ``[x, y, z, theta_x, theta_y, theta_z]`` (m, rad)."""
        return np.concatenate([self.points[:, 3], euler_from_rotation(self.hand_rotation)], axis=-1)


class BVHArm:
    """A BVH motion capture's right arm as the human-arm model sees it: shoulder, elbow, wrist, hand, the hand
    orientation, and the elbow swivel angle, frame by frame.

    **Joints.** The wrist is the first joint named as in :data:`WRIST_NAMES` (or ``wrist``), the elbow its parent,
    the shoulder the elbow's parent (CMU's RightArm, RightForeArm, RightHand; Biovision's RightUpArm, RightLowArm,
    RightHand; Mixamo's; RightShoulder, RightElbow, RightWrist); the left shoulder is the shoulder's name with Right
    (or R) turned Left (L). The hand point is the end of the hand segment, the wrist's first child (a finger base or
    its End Site); where that child sits at the wrist, the hand continues the forearm and is
    :data:`operators.swivel.human_arm.HAND` long.

    **Body frame** (each frame; the base frame of :mod:`operators.swivel.human_arm`): origin at the right shoulder, z up
    (the capture's ``up`` axis: gravity is -z), y towards the left shoulder along the horizontal, x = y cross z
    forward. It turns with the line of the shoulders about the vertical, so the hand pose is the hand relative to
    the shoulders; the swivel angle does not depend on it (it depends only on the vertical).

    **Hand frame** (x along the fingers, z out of the back of the hand, y to the thumb): the wrist joint's rotation
    applied to the frame the hand has in the rest pose, taken to be a T-pose with the palms down (x along the hand
    segment, z up) or, where the rest pose has the arm hanging, the palm against the thigh (z out to the right).

    **Swivel angle**: :func:`operators.swivel.human_arm.swivel_angle` of shoulder, elbow and wrist, gravity as the
    reference: right-handed about the shoulder-wrist axis, 0 with the elbow at its lowest point. Frames where it is
    undefined are left out and counted: a straight arm (elbow angle at least ``straight_deg``) and a shoulder-wrist
    axis within ``vertical_deg`` of the vertical (the reference plane is undefined there).

    Parameters
    ----------
    unit
        The file's length unit, one of :data:`UNITS`, or ``"auto"``: the one of them that makes the upper arm a
        person's (:data:`UPPER_ARM_RANGE`).
    up
        The capture's vertical axis, ``"y"`` (BVH's usual) or ``"z"``.
    shoulder, elbow, wrist
        Joint names, in place of the defaults above (each names the joint whose position is that landmark).
    straight_deg, vertical_deg
        The thresholds (degrees) of the frames left out (above).

    Examples
    --------
    >>> import tempfile
    >>> bvh = Path(tempfile.mkdtemp()) / "reach.bvh"
    >>> _ = bvh.write_text(EXAMPLE)
    >>> capture = BVHArm().read(bvh)
    >>> capture.frames, capture.left_out, (np.degrees(capture.swivel).round(6) + 0.0).tolist()
    (2, {'straight arm': 1, 'axis along gravity': 0}, [0.0])
    >>> (capture.points[0].round(6) + 0.0).tolist()  # upper arm down, forearm forward: the elbow at its lowest point
    [[0.0, 0.0, 0.0], [0.0, 0.0, -0.3], [0.27, 0.0, -0.3], [0.35, 0.0, -0.3]]

    References
    ----------
    H. Su, W. Qi, Y. Hu, H. R. Karimi, G. Ferrigno, E. De Momi, "An Incremental Learning Framework for Human-like
    Redundancy Optimization of Anthropomorphic Manipulators", IEEE: Sec. II-A, Fig. 1-2 (the swivel angle from the
    shoulder, elbow and wrist of captured human motion, the 6-D hand pose).
    """

    def __init__(
        self,
        unit: str = "auto",
        up: str = "y",
        shoulder: str | None = None,
        elbow: str | None = None,
        wrist: str | None = None,
        straight_deg: float = 175.0,
        vertical_deg: float = 5.0,
    ):
        if unit != "auto" and unit not in UNITS:
            raise ValueError(f"unit must be auto or one of {', '.join(UNITS)}, got {unit!r}")
        if up not in ("y", "z"):
            raise ValueError(f"up must be y or z (the capture's vertical axis), got {up!r}")
        if not 90.0 < straight_deg <= 180.0 or not 0.0 <= vertical_deg < 90.0:
            raise ValueError(
                f"straight_deg must be in (90, 180] and vertical_deg in [0, 90) degrees, got "
                f"{straight_deg!r} and {vertical_deg!r}"
            )
        self.unit, self.names = unit, {"shoulder": shoulder, "elbow": elbow, "wrist": wrist}
        self.up = np.eye(3)[1 if up == "y" else 2]
        self.straight_deg, self.vertical_deg = float(straight_deg), float(vertical_deg)

    def read(self, path) -> ArmCapture:
        """The right arm of the BVH file at ``path``; :class:`BVHError` naming the file (and line) if it cannot."""
        import pybvh

        path = Path(path)
        text = _text(path)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # pybvh's guesses of the vertical: this reader is told it
                bvh = pybvh.read_bvh_file(path, world_up="+y" if self.up[1] else "+z")
        except (ValueError, IndexError) as error:
            message = str(error)
            located = None if " line " in message else _motion_problem(path, text)
            raise BVHError(located or (message if str(path) in message else f"{path}: {message}")) from None
        nodes = {node.name: node for node in bvh.nodes}
        lines = _joint_lines(text)
        wrist = self._joint(path, lines, "wrist", nodes, lambda: _find(nodes, WRIST_NAMES))
        elbow = self._joint(path, lines, "elbow", nodes, lambda: wrist.parent)
        shoulder = self._joint(path, lines, "shoulder", nodes, lambda: elbow.parent)
        left = nodes.get(_mirrored(shoulder.name))
        if left is None:
            raise BVHError(
                f"{path}:{lines.get(shoulder.name, 1)}: no left shoulder to turn the body frame with: "
                f"no joint {_mirrored(shoulder.name)!r} beside the right shoulder {shoulder.name!r}"
            )
        if not wrist.children:
            raise BVHError(
                f"{path}:{lines.get(wrist.name, 1)}: the wrist {wrist.name!r} has no child (a finger or "
                f"an End Site) to give the hand its direction"
            )
        scale = self._scale(path, lines, elbow)

        positions = bvh.node_positions() * scale
        index = bvh.node_index
        at_rest = bvh.rest_pose_positions() * scale
        rest = {node.name: at_rest[index[node.name]] for node in (shoulder, elbow, wrist, wrist.children[0], left)}
        segment = rest[wrist.children[0].name] - rest[wrist.name]
        length = float(np.linalg.norm(segment))
        if length < 1e-6:  # an End Site at the wrist: the hand continues the forearm, a hand's length long
            segment, length = rest[wrist.name] - rest[elbow.name], HAND
        hand_at_rest = self._hand_at_rest(segment, rest[shoulder.name] - rest[left.name])
        hand_in_world = _global_rotation(bvh, wrist) @ hand_at_rest
        at = {
            name: positions[:, index[node.name]]
            for name, node in (("shoulder", shoulder), ("elbow", elbow), ("wrist", wrist), ("left", left))
        }
        at["hand"] = at["wrist"] + length * hand_in_world[:, :, 0]
        body = self._body_frame(at["shoulder"], at["left"])
        points = np.stack([at[name] - at["shoulder"] for name in ARM_POINTS], axis=1) @ body  # world -> body
        hand_rotation = np.swapaxes(body, -1, -2) @ hand_in_world

        upper_arm, forearm = points[:, 1] - points[:, 0], points[:, 2] - points[:, 1]
        cos_elbow = -np.sum(upper_arm * forearm, axis=-1) / (
            np.linalg.norm(upper_arm, axis=-1) * np.linalg.norm(forearm, axis=-1)
        )
        straight = np.degrees(np.arccos(np.clip(cos_elbow, -1.0, 1.0))) >= self.straight_deg
        axis = points[:, 2] / np.linalg.norm(points[:, 2], axis=-1, keepdims=True)
        vertical = ~straight & (np.degrees(np.arccos(np.abs(axis[:, 2]))) < self.vertical_deg)
        kept = ~(straight | vertical)
        swivel = swivel_angle(points[kept, 0], points[kept, 1], points[kept, 2])
        return ArmCapture(
            np.arange(bvh.frame_count)[kept] * bvh.frame_time,
            points[kept],
            hand_rotation[kept],
            np.asarray(swivel, dtype=float),
            bvh.frame_count,
            {"straight arm": int(straight.sum()), "axis along gravity": int(vertical.sum())},
        )

    def _joint(self, path: Path, lines: dict[str, int], landmark: str, nodes: dict, default):
        """The joint of a landmark: the one named, else the default's; BVHError naming the file if there is none."""
        name = self.names[landmark]
        node = nodes.get(name) if name else default()
        if node is None or node.is_end_site():
            said = (
                f"no joint named {name!r}"
                if name
                else (f"no joint named {' or '.join(WRIST_NAMES)}" if landmark == "wrist" else "no joint above it")
            )
            raise BVHError(
                f"{path}:{min(lines.values(), default=1)}: no right arm {landmark}: {said} in the "
                f"hierarchy (joints: {', '.join(lines) or 'none'}); name the arm's joints with "
                f"shoulder=, elbow=, wrist="
            )
        return node

    def _scale(self, path: Path, lines: dict[str, int], elbow) -> float:
        """Metres per file unit: the unit given, or the one that makes the upper arm a person's."""
        length = float(np.linalg.norm(elbow.offset))
        if self.unit != "auto":
            return UNITS[self.unit]
        fits = [unit for unit, metres in UNITS.items() if UPPER_ARM_RANGE[0] <= length * metres <= UPPER_ARM_RANGE[1]]
        if len(fits) != 1:
            raise BVHError(
                f"{path}:{lines.get(elbow.name, 1)}: the upper arm is {length:g} units long, which no "
                f"single unit of {', '.join(UNITS)} makes {UPPER_ARM_RANGE[0]:g}-{UPPER_ARM_RANGE[1]:g} "
                f"m; give unit="
            )
        return UNITS[fits[0]]

    def _body_frame(self, shoulder: np.ndarray, left: np.ndarray) -> np.ndarray:
        """(F, 3, 3) the body frame's axes (columns) in the capture's axes."""
        across = left - shoulder
        across = across - (across @ self.up)[:, None] * self.up
        y = across / np.linalg.norm(across, axis=-1, keepdims=True)
        z = np.broadcast_to(self.up, y.shape)
        return np.stack([np.cross(y, z), y, z], axis=-1)

    def _hand_at_rest(self, segment: np.ndarray, rightward: np.ndarray) -> np.ndarray:
        """The hand frame (columns) in the wrist joint's axes, from the rest pose (where every joint's axes are the
        capture's): x along the hand ``segment``, z up (a T-pose, palm down) or, where the hand hangs, along
        ``rightward`` (the palm against the thigh)."""
        x = _unit(segment)
        z = self.up if abs(x @ self.up) < 0.7 else _unit(rightward)
        z = _unit(z - (z @ x) * x)
        return np.stack([x, np.cross(z, x), z], axis=-1)


class BVHImportParams(Params):
    unit: Literal["auto", "m", "cm", "mm", "in"] = Field(
        "auto", description="the file's length unit; auto: the one that makes the upper arm 0.15-0.5 m"
    )
    up: Literal["y", "z"] = Field("y", description="the capture's vertical axis")
    shoulder: str | None = Field(None, description="joint at the right shoulder (default: the elbow's parent)")
    elbow: str | None = Field(None, description="joint at the right elbow (default: the wrist's parent)")
    wrist: str | None = Field(None, description="joint at the right wrist (default: RightHand, RightWrist, ...)")
    straight_deg: float = Field(
        175.0,
        gt=90,
        le=180,
        description="elbow angle from which a frame's arm is straight (its swivel angle undefined: left out), degrees",
    )
    vertical_deg: float = Field(
        5.0,
        ge=0,
        lt=90,
        description="a frame whose shoulder-wrist axis is this close to "
        "the vertical is left out (swivel reference plane undefined), degrees",
    )


class BVHImporter:
    """``flow import FILE.bvh -o OUT.mcap``: one trajectory of a BVH capture's right arm (:class:`BVHArm`) under
    ``swivel/NAME/``, the layout of ``recordings/swivel.mcap``: ``arm`` (Points3D shoulder, elbow, wrist, hand,
    frame_id ``body``), ``hand_pose`` (Vector, the 6-D pose), ``hand`` (Pose), ``swivel_angle`` (Scalar, rad) and
    ``events`` (an Event ``trajectory_start`` at the first frame written, with the counts). Frames where the swivel
    angle is undefined are left out of every key; times are the frames' from the capture's first.
    """

    suffixes = (".bvh",)
    Params = BVHImportParams

    def __init__(self, params: BVHImportParams | None = None):
        self.params = params or BVHImportParams()
        self.arm = BVHArm(**self.params.model_dump())

    def convert(self, source: Path, recording, name: str) -> dict[str, int]:
        """Write ``source``'s arm to ``recording`` (a :class:`flowcore.recording.RecordingWriter`) as trajectory
        ``name``; returns the counts: frames, written, and those left out by reason."""
        capture = self.arm.read(source)
        counts = {
            "frames": capture.frames,
            "written": len(capture.swivel),
            **{f"left out: {reason}": count for reason, count in capture.left_out.items()},
        }
        if not len(capture.swivel):
            raise BVHError(f"{source}: no frame has a swivel angle ({capture.left_out}); nothing to write")
        key, poses = f"swivel/{name}/", capture.hand_pose()
        times = np.round(capture.time_s * 1e9).astype(np.int64)
        start = {
            "kind": "trajectory_start",
            "text": f"{source.name}: right arm",
            "data": {"trajectory": name, "source": source.name, **counts},
        }
        recording.write(key + "events", "Event", _json(start), int(times[0]))
        for time_ns, points, pose, rotation, swivel in zip(
            times.tolist(), capture.points, poses, capture.hand_rotation, capture.swivel.tolist()
        ):
            quaternion = quaternion_from_rotation(rotation)
            recording.write(
                key + "arm",
                "Points3D",
                _json({"name": list(ARM_POINTS), "points": points, "frame_id": "body"}),
                time_ns,
            )
            recording.write(key + "hand_pose", "Vector", _json({"values": pose, "name": list(EULER_NAMES)}), time_ns)
            recording.write(
                key + "hand",
                "Pose",
                _json(
                    {
                        "position": dict(zip("xyz", pose[:3].tolist())),
                        "orientation": dict(zip("xyzw", quaternion.tolist())),
                        "frame_id": "body",
                    }
                ),
                time_ns,
            )
            recording.write(key + "swivel_angle", "Scalar", _json({"value": swivel}), time_ns)
        return counts


EXAMPLE = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT RightArm
  {
    OFFSET -20 40 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT RightForeArm
    {
      OFFSET -30 0 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT RightHand
      {
        OFFSET -27 0 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        End Site
        {
          OFFSET -8 0 0
        }
      }
    }
  }
  JOINT LeftArm
  {
    OFFSET 20 40 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 30 0 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.01
0 90 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0
0 90 0 0 0 0 90 0 0 0 0 90 0 0 0 0 0 0
"""
"""A small BVH in cm (Y up, facing +Z, the right arm along -X at rest): a T-pose (a straight arm, left out), then
the upper arm down and the forearm forward (CHANNELS order: Z, X, Y rotations)."""


def _json(data: dict) -> bytes:
    from flowcore import messages

    return messages.encode(data)


def _unit(vector: np.ndarray) -> np.ndarray:
    return vector / np.linalg.norm(vector)


def _text(path: Path) -> str:
    """The file's text; BVHError naming it if it cannot be read or is not a BVH file."""
    try:
        text = path.read_text(errors="replace")
    except OSError as error:
        raise BVHError(f"{path}: cannot be read: {error.strerror}") from None
    first = next(
        ((number, line.split()[0]) for number, line in enumerate(text.splitlines(), 1) if line.strip()), (1, "nothing")
    )
    if first[1] != "HIERARCHY":
        raise BVHError(
            f"{path}:{first[0]}: not a BVH file: it starts with {first[1][:40]!r}, where a BVH file "
            f"starts with HIERARCHY"
        )
    return text


def _joint_lines(text: str) -> dict[str, int]:
    """Joint name -> the line that declares it (ROOT or JOINT)."""
    return {
        match.group(2): text.count("\n", 0, match.start()) + 1
        for match in re.finditer(r"^\s*(ROOT|JOINT)\s+(\S+)", text, re.M)
    }


def _motion_problem(path: Path, text: str) -> str | None:
    """Where the MOTION section of ``text`` goes wrong (a frame cut short, a value that is not a number, fewer frames
    than declared), with its line; None if it does not."""
    lines = text.splitlines()
    header = next((number for number, line in enumerate(lines, 1) if line.split()[:2] == ["Frame", "Time:"]), None)
    if header is None:
        return f"{path}:{len(lines)}: truncated: no MOTION section with Frames: and Frame Time: after the hierarchy"
    rows = [(number, len(line.split())) for number, line in enumerate(lines[header:], header + 1) if line.strip()]
    declared = next((line.split()[1] for line in lines[:header] if line.split()[:1] == ["Frames:"]), "0")
    cut = next(((number, width) for number, width in rows if width != rows[0][1]), None)
    if cut is not None:
        return (
            f"{path}:{cut[0]}: truncated or malformed motion: this frame has {cut[1]} values, the frames before "
            f"it {rows[0][1]}"
        )
    for number in (number for number, _ in rows):
        value = next((value for value in lines[number - 1].split() if not _is_number(value)), None)
        if value is not None:
            return f"{path}:{number}: motion value {value[:40]!r} is not a number"
    if declared.isdigit() and len(rows) < int(declared):
        return (
            f"{path}:{rows[-1][0] + 1 if rows else header + 1}: truncated: Frames: {declared} declared, "
            f"{len(rows)} frames of motion in the file"
        )
    return None


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _find(nodes: dict, names: tuple[str, ...]):
    """The first joint whose name, case and any ``prefix:`` aside, is one of ``names``, in their order."""
    plain = {name.rsplit(":", 1)[-1].lower(): node for name, node in nodes.items() if not node.is_end_site()}
    return next((plain[name.lower()] for name in names if name.lower() in plain), None)


def _mirrored(name: str) -> str:
    """The left side's name of a right-side joint: Right -> Left, or R/r as a word part -> L/l."""
    if "Right" in name or "right" in name or "RIGHT" in name:
        return name.replace("Right", "Left").replace("right", "left").replace("RIGHT", "LEFT")
    return re.sub(r"(^|[_:.\-])R(?=[_A-Z.\-]|$)", r"\1L", re.sub(r"(^|[_:.\-])r(?=[_.\-]|$)", r"\1l", name))


def _global_rotation(bvh, joint) -> np.ndarray:
    """(F, 3, 3) the joint's rotation in the capture's axes: its own and its ancestors' rotations composed."""
    _, local = bvh.to_rotmat()
    index = bvh.joint_index
    chain = []
    while joint is not None:
        chain.append(index[joint.name])
        joint = joint.parent
    rotation = local[:, chain[-1]]
    for joint_index in reversed(chain[:-1]):
        rotation = rotation @ local[:, joint_index]
    return rotation
