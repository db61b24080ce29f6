"""The ``rerun:`` section of a pipeline: where the views go, which keys are robots, whose path is drawn, and the
blueprint.

Keys here are Zenoh key expressions matched against the full keys as published (namespace included);
:meth:`RerunConfig.in_namespace` prefixes the keys of a pipeline section written relative to its namespace.

>>> config = RerunConfig.model_validate({"robots": {"robot/state": "kuka_lwr4"}, "trails": ["robot/ee_pose"],
...     "blueprint": {"layout": {"container": "horizontal", "items": [
...         {"view": "3d", "keys": ["robot/state", "robot/ee_pose"]},
...         {"view": "plot", "keys": ["robot/*"], "series": "position/a1"}]}}})
>>> config.in_namespace("demo").robots, config.in_namespace("demo").trails
({'demo/robot/state': 'kuka_lwr4'}, ['demo/robot/ee_pose'])
>>> config.with_destination("connect", "rerun+http://10.0.0.2:9876/relay").url
'rerun+http://10.0.0.2:9876/relay'
"""

from __future__ import annotations

from typing import Annotated, Literal, Union

import zenoh
from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, field_validator, model_validator

from flowcore import bus

DEFAULT_BONES: tuple[tuple[str, str], ...] = (
    ("torso", "neck"),
    ("neck", "shoulder"),
    ("shoulder", "elbow"),
    ("elbow", "wrist"),
    ("wrist", "hand"),
)
"""Skeleton bones drawn between named points (the arm chain of a Kinect skeleton); a bone whose ends are not
both in a sample is left out."""

Mode = Literal["save", "spawn", "serve", "connect"]
VIEWER_FLUSH_S = 0.05  # the live sink's send interval to a viewer that shows the run as it goes
SAVE_FLUSH_S = 0.5  # and to an .rrd file
PanelState = Literal["expanded", "collapsed", "hidden"]


def _check_key_expression(expression: str) -> str:
    bus.key_expr(expression)
    return expression


def matches(expressions: list[str], key: str) -> bool:
    """Whether one of the Zenoh key ``expressions`` includes ``key``."""
    recorded = zenoh.KeyExpr(key)
    return any(zenoh.KeyExpr(expression).includes(recorded) for expression in expressions)


def unfit_robots(robots: dict[str, str], keys_types: dict[str, str]) -> list[str]:
    """A problem for each robot bound to a key that is not shown (``keys_types``: the keys shown and their types) or
    that does not carry JointState: it would never be drawn, or every sample of the key would be left out."""
    joint_states = ", ".join(sorted(k for k, t in keys_types.items() if t == "JointState")) or "none"
    return [
        f"rerun.robots: key {key!r} is not one of the keys shown; its JointState keys: {joint_states}"
        if key not in keys_types
        else f"rerun.robots: key {key!r} carries {keys_types[key]}; a robot is drawn from a JointState key"
        for key in robots
        if keys_types.get(key) != "JointState"
    ]


def unfit_trails(trails: list[str], spec: BlueprintSpec, keys_types: dict[str, str]) -> list[str]:
    """A problem for each trail that would never be drawn: its key is not shown (``keys_types``: the keys shown and
    their types), does not carry Pose, or is in no 3-D view of the declared layout."""
    poses = ", ".join(sorted(key for key, type_name in keys_types.items() if type_name == "Pose")) or "none"
    scenes = [view for view in spec.views() if view.view == "3d"]
    problems = []
    for key in trails:
        if key not in keys_types:
            problems.append(f"rerun.trails: key {key!r} is not one of the keys shown; its Pose keys: {poses}")
        elif keys_types[key] != "Pose":
            problems.append(
                f"rerun.trails: key {key!r} carries {keys_types[key]}; a trail is the path of a Pose key (its Pose "
                f"keys: {poses})"
            )
        elif spec.layout is not None and not any(matches(view.keys, key) for view in scenes):
            problems.append(
                f"rerun.trails: key {key!r} is in no 3-D view of the declared layout; add it to the keys of a "
                f"`view: 3d`"
            )
    return problems


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ViewSpec(_Strict):
    """One view: a 3-D scene, a time-series plot or a text log of the keys matched by ``keys``, or a tensor or
    image view of the first key matched."""

    view: Literal["3d", "plot", "log", "tensor", "image"]
    name: str | None = Field(None, description="title shown above the view (default: derived from its keys)")
    keys: list[str] = Field(min_length=1, description="Zenoh key expressions of the keys shown")
    series: str | None = Field(
        None,
        description="plot only: the series under each key, for example position/a1, or all of a field's, "
        "position (default: all)",
    )
    y_range: tuple[float, float] | None = Field(
        None,
        description="plot only: the value axis's range, [low, high] (default: fitted to the data; a start far "
        "off the rest, such as a robot's first error, would flatten everything after it)",
    )

    @field_validator("keys")
    @classmethod
    def _valid_keys(cls, keys: list[str]) -> list[str]:
        return [_check_key_expression(key) for key in keys]

    @model_validator(mode="after")
    def _series_only_in_plots(self) -> ViewSpec:
        if self.series is not None and self.view != "plot":
            raise ValueError(f"series is for plot views; a {self.view} view shows whole keys")
        if self.y_range is not None and self.view != "plot":
            raise ValueError(f"y_range is for plot views, not a {self.view} view")
        if self.y_range is not None and not self.y_range[0] < self.y_range[1]:
            raise ValueError(f"y_range must be [low, high] with low < high, not {list(self.y_range)}")
        return self


class ContainerSpec(_Strict):
    """Views and containers side by side (horizontal), stacked (vertical), in a grid or in tabs."""

    container: Literal["horizontal", "vertical", "grid", "tabs"]
    items: list[Part] = Field(min_length=1)
    shares: list[float] | None = Field(None, description="relative sizes of the items (horizontal/vertical)")

    @model_validator(mode="after")
    def _one_share_per_item(self) -> ContainerSpec:
        if self.shares is not None and len(self.shares) != len(self.items):
            raise ValueError(f"shares has {len(self.shares)} values for {len(self.items)} items; give one per item")
        return self


def _part_kind(value) -> str | None:
    if isinstance(value, dict):
        return "view" if "view" in value else "container" if "container" in value else None
    return "view" if isinstance(value, ViewSpec) else "container" if isinstance(value, ContainerSpec) else None


Part = Annotated[
    Union[Annotated[ViewSpec, Tag("view")], Annotated[ContainerSpec, Tag("container")]],
    Discriminator(
        _part_kind, custom_error_type="part", custom_error_message="a layout item needs `view:` or `container:`"
    ),
]
ContainerSpec.model_rebuild()


class BlueprintSpec(_Strict):
    """The viewer layout: ``layout`` as declared, or (None) derived from the keys and their types."""

    layout: Part | None = None
    timeline: Literal["time", "sequence"] = Field("time", description="timeline shown: event time or per-key index")
    up: Literal["+z", "+y", "auto"] = Field(
        "+z",
        description="the 3-D camera's up axis: +z (robots, MuJoCo, ROS), +y (camera frames such as a Kinect's), "
        "auto (Rerun's own choice)",
    )
    time_panel: PanelState = "collapsed"
    side_panels: PanelState = Field("collapsed", description="the blueprint and selection panels")

    @model_validator(mode="before")
    @classmethod
    def _no_play_state(cls, data):
        if isinstance(data, dict) and "play_state" in data:
            raise ValueError(
                "play_state: a Rerun blueprint has no play state (rerun-sdk 0.47), the viewer has its own; "
                "`flow view --screenshot` shows the end of the data. Remove it"
            )
        return data

    def views(self) -> list[ViewSpec]:
        """Every view of the declared layout, depth first."""
        return _views(self.layout)

    def unmatched(self, keys: list[str]) -> list[str]:
        """A problem for each view of the declared layout whose keys match none of ``keys`` (the keys shown)."""
        problems = []
        for view in self.views():
            if not any(matches(view.keys, key) for key in keys):
                title = f"{view.view} view {view.name!r}" if view.name else f"{view.view} view"
                problems.append(
                    f"rerun.blueprint: {title}: keys {view.keys} match none of the keys ({', '.join(keys)})"
                )
        return problems


def _views(part) -> list[ViewSpec]:
    if part is None:
        return []
    if isinstance(part, ViewSpec):
        return [part]
    return [view for item in part.items for view in _views(item)]


class RerunConfig(_Strict):
    """Where the Rerun views go and how samples map to them (the pipeline's ``rerun:`` section)."""

    mode: Mode = Field("save", description="save an .rrd (headless), spawn a viewer, serve gRPC, connect to a viewer")
    path: str | None = Field(None, description="save: the .rrd file (the runtime's default: beside the recording)")
    url: str | None = Field(
        None, description="connect: the viewer's gRPC URL (default rerun+http://127.0.0.1:9876/relay)"
    )
    keys: list[str] = Field(["**"], min_length=1, description="key expressions the sink shows")
    robots: dict[str, str] = Field(
        {},
        description="JointState key -> robot drawn by forward kinematics: a name (entry points flowcore.robots) "
        "or the path of an MJCF file (.xml)",
    )
    trails: list[str] = Field(
        [], description="Pose keys whose path so far is drawn as a line in the 3-D views (an end effector's path)"
    )
    bones: list[tuple[str, str]] = Field(list(DEFAULT_BONES), description="Points3D name pairs joined by a line")
    axis_length: float = Field(0.1, gt=0, description="length of the axes drawn at a Pose (m)")
    flush_interval_s: float | None = Field(
        None,
        gt=0,
        le=5,
        description="the live sink sends columns this often (s); default 0.05 to a viewer (spawn, "
        "serve, connect), 0.5 to a file (save)",
    )
    blueprint: BlueprintSpec = BlueprintSpec()

    @property
    def flush_every_s(self) -> float:
        """How often the live sink sends: a viewer shows the run as it goes, so every 50 ms; nobody watches an .rrd
        until the run has ended, so every 0.5 s: fewer, larger columns cost the views' process less CPU, which the
        operators of a 2-core machine feel (docs/performance.md, "Rerun")."""
        if self.flush_interval_s is not None:
            return self.flush_interval_s
        return SAVE_FLUSH_S if self.mode == "save" else VIEWER_FLUSH_S

    @field_validator("keys")
    @classmethod
    def _valid_keys(cls, keys: list[str]) -> list[str]:
        return [_check_key_expression(key) for key in keys]

    @field_validator("robots")
    @classmethod
    def _exact_robot_keys(cls, robots: dict[str, str]) -> dict[str, str]:
        for key in robots:
            if "*" in _check_key_expression(key):
                raise ValueError(f"robot key {key!r} has a wildcard; bind each JointState key to its robot")
        return robots

    @field_validator("trails")
    @classmethod
    def _exact_trail_keys(cls, trails: list[str]) -> list[str]:
        for key in trails:
            if "*" in _check_key_expression(key):
                raise ValueError(f"trail key {key!r} has a wildcard; name each Pose key whose path is drawn")
        return trails

    @model_validator(mode="after")
    def _destination_fits_mode(self) -> RerunConfig:
        if self.path is not None and self.mode != "save":
            raise ValueError(f"path is for mode save; mode {self.mode} writes no file")
        if self.url is not None and self.mode != "connect":
            raise ValueError(f"url is for mode connect; mode {self.mode} connects to no viewer")
        return self

    def shows(self, key: str) -> bool:
        """Whether ``key`` is one of the keys the views show (``keys``): what the runtime feeds the sink."""
        return matches(self.keys, key)

    def with_destination(self, mode: Mode, target: str | None = None) -> RerunConfig:
        """This configuration sent elsewhere: ``target`` is the path (save) or URL (connect), as
        ``flow run --rerun save PATH | spawn | serve | connect URL`` gives them."""
        if target is not None and mode not in ("save", "connect"):
            raise ValueError(f"rerun {mode} takes no path or URL (got {target!r})")
        data = self.model_dump(exclude={"mode", "path", "url"})
        data.update(mode=mode, **({"path": target} if mode == "save" else {"url": target} if mode == "connect" else {}))
        return RerunConfig.model_validate(data)

    def in_namespace(self, namespace: str) -> RerunConfig:
        """This configuration with every key prefixed by ``namespace`` (a pipeline's ``namespace:``)."""
        if not namespace:
            return self

        def full(key: str) -> str:
            return f"{namespace}/{key}"

        def prefixed(part):
            if part is None:
                return None
            if isinstance(part, ViewSpec):
                return part.model_copy(update={"keys": [full(key) for key in part.keys]})
            return part.model_copy(update={"items": [prefixed(item) for item in part.items]})

        return self.model_copy(
            update={
                "keys": [full(key) for key in self.keys],
                "robots": {full(key): robot for key, robot in self.robots.items()},
                "trails": [full(key) for key in self.trails],
                "blueprint": self.blueprint.model_copy(update={"layout": prefixed(self.blueprint.layout)}),
            }
        )
