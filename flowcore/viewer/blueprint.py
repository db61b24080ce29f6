"""The viewer layout of a pipeline: declared in YAML (``rerun: blueprint:``) or derived from its keys and types.

The default puts the 3-D scene (robots, poses, skeletons) beside a grid of plots, with the images, the tensors and
the text logs below the scene. Plots are grouped so that predictions meet their ground truth: series with the
same name on several keys (``position/a1`` of ``robot/command`` and ``robot/state``; ``swivel_angle`` of
``truth/swivel_angle`` and ``predicted/swivel_angle``) share one plot, each line named after its key; every other key gets a plot of its own
per field. The time panel shows the ``timeline`` chosen, collapsed.
A 3-D view draws the trails of its keys (``rerun: trails:``) from the start to the time cursor
(:data:`TRAIL_RANGE`), every other entity as it is at the cursor.

>>> from flowcore.viewer.mapping import Layout, Series
>>> layout = Layout(series=(Series("/cmd/position/a1", "cmd", "position/a1", "cmd position"),
...                         Series("/state/position/a1", "state", "position/a1", "state position"),
...                         Series("/state/velocity/a1", "state", "velocity/a1", "state velocity")))
>>> [(plot.name, plot.entities) for plot in plots(layout)]
[('position/a1', ['/cmd/position/a1', '/state/position/a1']), ('state velocity', ['/state/velocity/a1'])]
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from flowcore.viewer.config import BlueprintSpec, ContainerSpec, ViewSpec, matches, unfit_trails
from flowcore.viewer.mapping import SEQUENCE, TIME, Extent, Layout, Mapper, Series, entity_path, trail_path

_EYE_OFFSETS = {"+z": ((0.7, -0.7, 0.45), (0.0, 0.0, 1.0)), "+y": ((0.25, 0.25, -1.0), (0.0, 1.0, 0.0))}
"""Camera offset from the centre of the scene (in scene sizes) and the up vector, per up axis."""


TRAIL_RANGE = rrb.VisibleTimeRanges(
    [
        rrb.VisibleTimeRange(
            timeline, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
        )
        for timeline in (TIME, SEQUENCE)
    ]
)
"""What a 3-D view shows of a trail entity, on both timelines: every row from the start to the time cursor, so
the segments sent one per sample make the path so far."""


class BlueprintError(ValueError):
    """A declared blueprint that names keys the pipeline does not have, or trails it cannot draw."""


@dataclass
class Plot:
    """One time-series view: its ``name``, its ``entities`` and the legend names that differ from the default."""

    name: str
    entities: list[str] = field(default_factory=list)
    legend: dict[str, str] = field(default_factory=dict)
    y_range: tuple[float, float] | None = None

    def view(self) -> rrb.TimeSeriesView:
        overrides = {entity: rr.SeriesLines(names=name) for entity, name in self.legend.items()}
        axis = None if self.y_range is None else rrb.ScalarAxis(range=self.y_range)
        return rrb.TimeSeriesView(name=self.name, contents=self.entities, overrides=overrides or None, axis_y=axis)


def _named_by_key(plot: Plot, series: list[Series]) -> Plot:
    """``plot`` with each line named after its key where several keys share it (the last entity part otherwise)."""
    per_key = {}
    for one in series:
        per_key.setdefault(one.key, []).append(one)
    if len(per_key) > 1:
        for key, ones in per_key.items():
            for one in ones:
                plot.legend[one.entity] = key if len(ones) == 1 else f"{key} {one.name}"
    return plot


def plots(layout: Layout) -> list[Plot]:
    """The default plots: a name shared by several keys gets one plot, the rest one plot per key and field."""
    by_name: dict[str, list[Series]] = {}
    for one in layout.series:
        by_name.setdefault(one.name, []).append(one)
    shared = {name for name, series in by_name.items() if len({one.key for one in series}) > 1}
    grouped: dict[str, list[Series]] = {}
    for one in layout.series:
        grouped.setdefault(one.name if one.name in shared else one.plot, []).append(one)
    return [_named_by_key(Plot(name, [one.entity for one in series]), series) for name, series in grouped.items()]


def _panels(spec: BlueprintSpec) -> list:
    return [
        rrb.TimePanel(state=spec.time_panel, timeline=spec.timeline),
        rrb.BlueprintPanel(state=spec.side_panels),
        rrb.SelectionPanel(state=spec.side_panels),
    ]


def _scene(
    name: str, contents: list[str], spec: BlueprintSpec, extent: Extent | None, trails: list[str]
) -> rrb.Spatial3DView:
    """A 3-D view looking at everything drawn so far, from above and aside, with ``spec.up`` up, drawing the
    ``trails`` entities up to the time cursor."""
    eye = None
    if spec.up != "auto" and extent is not None and extent.low is not None:
        centre, size = (extent.low + extent.high) / 2, max(float(np.linalg.norm(extent.high - extent.low)), 0.5)
        offset, up = _EYE_OFFSETS[spec.up]
        eye = rrb.EyeControls3D(position=centre + size * np.array(offset), look_target=centre, eye_up=up)
    overrides = {entity: TRAIL_RANGE for entity in trails}
    return rrb.Spatial3DView(name=name, contents=contents, eye_controls=eye, overrides=overrides or None)


def default_layout(layout: Layout, spec: BlueprintSpec, extent: Extent | None = None):
    """3-D scene, images, tensors and logs beside the plot grid (each part only when there is something to show)."""
    left, shares = [], []
    if layout.scene:
        left.append(_scene("scene", [f"{entity}/**" for entity in layout.scene], spec, extent, list(layout.trails)))
        shares.append(3)
    for entity in layout.images:
        left.append(rrb.Spatial2DView(name=entity[1:], origin=entity))
        shares.append(2)
    for entity in layout.tensors:
        left.append(rrb.TensorView(name=entity[1:], origin=entity))
        shares.append(2)
    if layout.logs:
        left.append(rrb.TextLogView(name="events", contents=list(layout.logs)))
        shares.append(1)
    right = [plot.view() for plot in plots(layout)]
    parts = []
    if left:
        parts.append(left[0] if len(left) == 1 else rrb.Vertical(*left, row_shares=shares))
    if right:
        parts.append(rrb.Grid(*right))
    if not parts:
        return rrb.Grid()
    return parts[0] if len(parts) == 1 else rrb.Horizontal(*parts, column_shares=[1, 1.4])


def _matching(view: ViewSpec, keys: list[str]) -> list[str]:
    return [key for key in keys if matches(view.keys, key)]


def check(spec: BlueprintSpec, keys: list[str]) -> None:
    """Refuse a declared layout whose views name keys the pipeline (or recording) does not have."""
    if problems := spec.unmatched(keys):
        raise BlueprintError("\n".join(problems))


def check_trails(trails: list[str], spec: BlueprintSpec, keys_types: dict[str, str]) -> None:
    """Refuse, before any sample, a trail that would never be drawn (:func:`~flowcore.viewer.config.unfit_trails`)."""
    if problems := unfit_trails(trails, spec, keys_types):
        raise BlueprintError(problems[0])


def _declared(part, keys: list[str], layout: Layout, spec: BlueprintSpec, extent: Extent | None):
    if isinstance(part, ContainerSpec):
        items = [_declared(item, keys, layout, spec, extent) for item in part.items]
        if part.container == "horizontal":
            return rrb.Horizontal(*items, column_shares=part.shares)
        if part.container == "vertical":
            return rrb.Vertical(*items, row_shares=part.shares)
        return rrb.Grid(*items) if part.container == "grid" else rrb.Tabs(*items)
    matched = _matching(part, keys)
    name = part.name or ", ".join(part.keys)
    if part.view == "3d":
        trails = [trail_path(key) for key in matched if trail_path(key) in layout.trails]
        return _scene(name, [f"{entity}/**" for entity in (*map(entity_path, matched), *trails)], spec, extent, trails)
    if part.view == "log":
        return rrb.TextLogView(name=name, contents=[f"{entity_path(key)}/**" for key in matched])
    if part.view == "tensor":  # a tensor view shows one tensor: the first key matched
        return rrb.TensorView(name=name, origin=entity_path(matched[0]))
    if part.view == "image":
        return rrb.Spatial2DView(name=name, origin=entity_path(matched[0]))
    if part.series is None:
        return Plot(name, [f"{entity_path(key)}/**" for key in matched], y_range=part.y_range).view()
    roots, series = _declared_series(part, keys, layout)
    return _named_by_key(Plot(name, [one.entity for one in series] or roots, y_range=part.y_range), series).view()


def _declared_series(view: ViewSpec, keys: list[str], layout: Layout) -> tuple[list[str], list[Series]]:
    """The entities a plot's ``series`` names under each of its keys (a series, or a field's: position), and the
    series drawn there."""
    roots = [entity_path(key, *view.series.split("/")) for key in _matching(view, keys)]
    series = [
        one for one in layout.series if any(one.entity == root or one.entity.startswith(root + "/") for root in roots)
    ]
    return roots, series


def view_notes(spec: BlueprintSpec, mapper: Mapper, keys: list[str]) -> list[str]:
    """What the views' report says beside the samples not shown: what the mapper drew other than the samples said
    (joints a robot lacks), and the declared plots whose ``series`` none of the series drawn matches (a misspelt
    joint: an empty plot)."""
    layout, notes = mapper.layout(), list(mapper.notes)
    for view in spec.views():
        if view.view == "plot" and view.series is not None and not _declared_series(view, keys, layout)[1]:
            there = sorted({one.name for one in layout.series if one.key in _matching(view, keys)})
            notes.append(
                f"rerun.blueprint: plot view {view.name or ', '.join(view.keys)}: no series "
                f"{view.series!r} under its keys, so it is empty; their series: {', '.join(there) or 'none'}"
            )
    return notes


def blueprint(spec: BlueprintSpec, layout: Layout, keys: list[str], extent: Extent | None = None) -> rrb.Blueprint:
    """The Rerun blueprint of ``spec`` (declared, or the default of ``layout``) for a stream of ``keys``;
    3-D views look at ``extent``."""
    if spec.layout is None:
        root = default_layout(layout, spec, extent)
    else:
        root = _declared(spec.layout, keys, layout, spec, extent)
    return rrb.Blueprint(root, *_panels(spec))
