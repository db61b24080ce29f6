"""Rerun views of pipelines, live and from recordings, through one mapping (see :mod:`flowcore.viewer.mapping`).

- :class:`RerunSink` (live): ``RerunSink(config, keys_types, name=...)``, ``.feed(key, type_name, payload,
  time_ns)`` from any thread, ``.close()``.
- :func:`view` (``flow view``): a recording converted into an .rrd (or sent to a viewer), with progress.
- :func:`screenshot`: an .rrd rendered to PNG by the viewer's headless mode, no display needed.
- :class:`RerunConfig`: the pipeline's ``rerun:`` section (destination, robots, bones, blueprint).
"""

from flowcore.viewer.blueprint import BlueprintError
from flowcore.viewer.config import BlueprintSpec, RerunConfig
from flowcore.viewer.convert import ViewReport, view
from flowcore.viewer.mapping import Mapper
from flowcore.viewer.robot import RobotError
from flowcore.viewer.screenshot import ScreenshotError, screenshot
from flowcore.viewer.sink import RerunError, RerunSink

__all__ = [
    "BlueprintError", "BlueprintSpec", "Mapper", "RerunConfig", "RerunError", "RerunSink", "RobotError",
    "ScreenshotError", "ViewReport", "screenshot", "view",
]
