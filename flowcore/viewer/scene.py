"""The 3-D views' tracks and drawings: moving frames (Pose, an Imu's orientation), trails, named points with bones
(Points3D), and robots moved by MuJoCo's forward kinematics with their geoms drawn as solids."""

from __future__ import annotations

import numpy as np
import rerun as rr

from flowcore.viewer.robot import RobotError, RobotShapes
from flowcore.viewer.track import Extent, Groups, Rows, Track, entity_path, trail_path, uniform


def xyz(vectors) -> np.ndarray:
    return np.array([(vector["x"], vector["y"], vector["z"]) for vector in vectors], dtype=float)


def quaternions_of(orientations) -> np.ndarray:
    quaternions = np.array([(q["x"], q["y"], q["z"], q["w"]) for q in orientations], dtype=float)
    if not np.all(np.any(quaternions, axis=1)):
        raise ValueError("orientation is the zero quaternion; give a unit quaternion (x, y, z, w)")
    return quaternions


class Transforms:
    """Transform3D rows of a fixed list of entities: translations (samples x entities x 3) and quaternions
    (samples x entities x 4, x y z w)."""

    def __init__(self, entities: list[str], extent: Extent):
        self.entities, self.extent = entities, extent
        self._rows = Rows()

    def append(self, times, sequences, translations: np.ndarray, quaternions: np.ndarray) -> None:
        self._rows.append(times, sequences, (translations, quaternions))

    def send(self, stream) -> None:
        if not self._rows.blocks:
            return
        indexes, blocks = self._rows.take()
        translations = np.concatenate([block[0] for block in blocks])
        quaternions = np.concatenate([block[1] for block in blocks])
        self.extent.include(translations)
        for index, entity in enumerate(self.entities):
            stream.send_columns(
                entity,
                indexes,
                rr.Transform3D.columns(translation=translations[:, index], quaternion=quaternions[:, index]),
            )


class Frame:
    """One moving frame drawn with axes (a Pose; the orientation of an Imu)."""

    def __init__(self, entity: str, axis_length: float, extent: Extent):
        self.entity, self.axis_length = entity, axis_length
        self._transforms = Transforms([entity], extent)
        self.seen = self._axes_sent = False

    def add(self, times, sequences, translations: np.ndarray, quaternions: np.ndarray) -> None:
        self._transforms.append(times, sequences, translations[:, None], quaternions[:, None])
        self.seen = True

    def send(self, stream) -> None:
        if self.seen and not self._axes_sent:
            stream.log(self.entity, rr.TransformAxes3D(self.axis_length), static=True)
            self._axes_sent = True
        self._transforms.send(stream)


class Trail:
    """The path of a moving point so far, as a line: each sample a LineStrips3D row of one segment, from the
    previous sample's position to its own (the first sample's segment has both ends at its position).

    The viewer draws the rows from the start to the time cursor (the blueprint's visible time range of the entity,
    :data:`flowcore.viewer.blueprint.TRAIL_RANGE`), so each position is sent once: O(n) over a run, where a strip of
    the whole path per sample would be O(n^2). A segment per sample, not a point per sample, keeps the line
    unbroken however fast the point moves between samples; the viewer moves the time cursor, and the line ends
    where the point is then. Colour and width are static, sent once: cyan, which no robot here is (the KUKA arm is
    orange, Baxter's red).
    """

    COLOR = (0, 190, 255)
    WIDTH_POINTS = 2.0  # screen points, the same at every zoom

    def __init__(self, entity: str):
        self.entity = entity
        self._rows = Rows()
        self._last: np.ndarray | None = None  # the position of the last sample added: where the next segment starts
        self._styled = False

    def add(self, times, sequences, positions: np.ndarray) -> None:
        starts = np.vstack([positions[:1] if self._last is None else self._last[None], positions[:-1]])
        self._last = positions[-1]
        self._rows.append(times, sequences, np.stack([starts, positions], axis=1))  # samples x 2 ends x 3

    def send(self, stream) -> None:
        if not self._rows.blocks:
            return
        if not self._styled:
            stream.log(
                self.entity,
                rr.LineStrips3D.from_fields(
                    colors=[self.COLOR], radii=rr.components.Radius.ui_points(self.WIDTH_POINTS)
                ),
                static=True,
            )
            self._styled = True
        indexes, blocks = self._rows.take()
        segments = np.concatenate(blocks)
        stream.send_columns(
            self.entity, indexes, rr.LineStrips3D.columns(strips=segments).partition(np.ones(len(segments), dtype=int))
        )


class PoseTrack(Track):
    """A Pose: a moving frame drawn with axes, and its path so far when the key is one of ``config.trails``."""

    def __init__(self, key, type_name, config, extent):
        super().__init__(key, type_name, config, extent)
        self.frame = Frame(self.root, config.axis_length, extent)
        self.trail = Trail(trail_path(key)) if key in config.trails else None

    def add(self, datas, times, sequences):
        quaternions = quaternions_of([data["orientation"] for data in datas])
        positions = xyz([data["position"] for data in datas])
        self.frame.add(times, sequences, positions, quaternions)
        if self.trail is not None:
            self.trail.add(times, sequences, positions)

    def send(self, stream):
        self.frame.send(stream)
        if self.trail is not None:
            self.trail.send(stream)

    def scene(self):
        return [self.frame.entity, *self.trails()]

    def trails(self):
        return [] if self.trail is None else [self.trail.entity]


class PointsTrack(Track):
    """Named points with bones (``config.bones`` pairs) as line strips. Every row carries its labels, and a row
    whose names make no bone clears the bones: a skeleton whose tracked joints change is drawn as each sample says
    (static labels, or no row of bones, would show another sample's)."""

    def __init__(self, key, type_name, config, extent):
        super().__init__(key, type_name, config, extent)
        self.points_entity, self.bones_entity = entity_path(key, "points"), entity_path(key, "bones")
        self._groups = Groups()

    def _bones(self, names: tuple[str, ...]) -> tuple[tuple[str, ...], np.ndarray]:
        index = {name: position for position, name in enumerate(names)}
        pairs = [(index[a], index[b]) for a, b in self.config.bones if a in index and b in index]
        return names, np.array(pairs, dtype=int).reshape(-1, 2)

    def add(self, datas, times, sequences):
        names = tuple(uniform(datas)["name"])
        points = np.asarray([data["points"] for data in datas], dtype=float)
        if points.shape[1:] != (len(names), 3):
            raise ValueError(f"{points.shape[1] if points.ndim > 1 else 0} points for {len(names)} names")
        self._groups.rows(names, self._bones, names).append(times, sequences, points)

    def send(self, stream):
        for (names, bones), rows in self._groups.pending():
            indexes, blocks = rows.take()
            points = np.concatenate(blocks)
            self.extent.include(points)
            count = len(points)
            stream.send_columns(
                self.points_entity,
                indexes,
                rr.Points3D.columns(positions=points.reshape(-1, 3), labels=list(names) * count).partition(
                    np.full(count, len(names))
                ),
            )
            strips = points[:, bones]  # samples x bones x 2 x 3
            stream.send_columns(
                self.bones_entity,
                indexes,
                rr.LineStrips3D.columns(strips=strips.reshape(-1, 2, 3)).partition(np.full(count, len(bones))),
            )

    def scene(self):
        return [self.root]


class RobotDrawing:
    """A robot at ``root``: its geoms static in body entities, the bodies moved by MuJoCo FK of each sample."""

    def __init__(self, shapes: RobotShapes, root: str, extent: Extent):
        self.shapes, self.root = shapes, root
        self._bodies = [f"{root}/{rr.escape_entity_path_part(body)}" for body in shapes.bodies]
        self._transforms = Transforms(self._bodies, extent)
        self._drawn = False
        self.lacking: set[str] = set()  # joints of the samples that the robot lacks (a gripper): drawn without

    def add(self, names, positions: np.ndarray, times, sequences) -> None:
        if names is None:
            if positions.shape[1] != len(self.shapes.joint_names):
                raise RobotError(
                    f"{positions.shape[1]} positions without names for robot {self.shapes.name}, which has "
                    f"{len(self.shapes.joint_names)} joints; send the names"
                )
            names = self.shapes.joint_names
        known = [index for index, name in enumerate(names) if name in self.shapes.qpos_address]
        if len(known) < len(names):
            if not known:
                self.shapes.addresses(names)  # RobotError: none of them is the robot's
            self.lacking.update(name for name in names if name not in self.shapes.qpos_address)
            names, positions = [names[index] for index in known], positions[:, known]
        poses = [self.shapes.poses(names, row) for row in positions]
        translations = np.array([translation for translation, _ in poses])
        quaternions = np.array([quaternion for _, quaternion in poses])
        self._transforms.append(times, sequences, translations, quaternions)

    def send(self, stream) -> None:
        if not self._drawn:
            for entity, body in zip(self._bodies, self.shapes.bodies):
                stream.log(entity, *_geom_archetypes(self.shapes.geoms[body]), static=True)
            self._drawn = True
        self._transforms.send(stream)


def _rotate(quaternion: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """``vector`` rotated by the unit ``quaternion`` (x, y, z, w)."""
    axis, w = quaternion[:3], quaternion[3]
    return vector + 2.0 * np.cross(axis, np.cross(axis, vector) + w * vector)


def _geom_fields(geom) -> tuple[type, dict]:
    """The archetype that draws ``geom`` and its fields (Rerun capsules start at their base, MuJoCo's at the centre)."""
    radius, half_length = geom.size[0], geom.size[1]
    placed = {"quaternions": [geom.quaternion], "colors": [geom.rgba]}
    if geom.kind == "capsule":
        base = geom.position - _rotate(geom.quaternion, np.array([0.0, 0.0, half_length]))
        return rr.Capsules3D, {"lengths": [2 * half_length], "radii": [radius], "translations": [base], **placed}
    if geom.kind == "cylinder":
        return rr.Cylinders3D, {"lengths": [2 * half_length], "radii": [radius], "centers": [geom.position], **placed}
    half_sizes = geom.size if geom.kind in ("box", "ellipsoid") else np.full(3, radius)
    kind = rr.Boxes3D if geom.kind == "box" else rr.Ellipsoids3D
    return kind, {"half_sizes": [half_sizes], "centers": [geom.position], **placed}


def _geom_archetypes(geoms) -> list:
    """One solid archetype per shape kind for the geoms of one body."""
    by_kind: dict[type, dict[str, list]] = {}
    for geom in geoms:
        kind, fields = _geom_fields(geom)
        merged = by_kind.setdefault(kind, {})
        for name, values in fields.items():
            merged.setdefault(name, []).extend(values)
    return [kind(**fields, fill_mode="solid") for kind, fields in by_kind.items()]
