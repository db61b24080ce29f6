"""Joint-space retargeting: rename, scale and offset joints from one skeleton (a human arm) to a robot's."""

from __future__ import annotations

import numpy as np
from pydantic import model_validator

from flowcore import Field, Operator, Params, Sample


class JointMap:
    """Maps named joint positions onto target joints: ``target[i] = scale[i] * source[names[i]] + offset[i]``.

    An illustrative retargeting for demos: the swivel-angle controller of Su et al., "An Incremental Learning
    Framework for Human-like Redundancy Optimization of Anthropomorphic Manipulators", is the principled way.

    Parameters
    ----------
    sources
        Source joint name for each target joint, in target order.
    scale, offset
        Per target joint (default 1 and 0).

    Examples
    --------
    >>> m = JointMap(["elbow", "shoulder"], scale=[1.0, -1.0], offset=[0.0, 0.5])
    >>> m.apply(["shoulder", "elbow"], [0.2, 1.0]).tolist()
    [1.0, 0.3]
    """

    def __init__(self, sources: list[str], scale: list[float] | None = None, offset: list[float] | None = None):
        self.sources = list(sources)
        self.scale = np.ones(len(sources)) if scale is None else np.asarray(scale, float)
        self.offset = np.zeros(len(sources)) if offset is None else np.asarray(offset, float)
        if not len(self.scale) == len(self.offset) == len(self.sources):
            raise ValueError(f"scale and offset need one value per target joint ({len(self.sources)})")

    def apply(self, names: list[str], positions: list[float]) -> np.ndarray:
        if len(positions) != len(names):
            raise ValueError(f"{len(positions)} positions for {len(names)} joint names")
        index = {name: i for i, name in enumerate(names)}
        missing = [name for name in self.sources if name not in index]
        if missing:
            raise KeyError(f"joints {', '.join(missing)} are not in the sample (it has {', '.join(names)})")
        source = np.asarray(positions, float)[[index[name] for name in self.sources]]
        return self.scale * source + self.offset


class JointMapParams(Params):
    targets: list[str] = Field(min_length=1, description="target joint names, in order (the robot's)")
    sources: list[str] = Field(min_length=1, description="source joint name for each target joint")
    scale: list[float] | None = Field(None, description="factor per target joint; default 1")
    offset: list[float] | None = Field(None, description="added per target joint after the scale, rad; default 0")

    @model_validator(mode="after")
    def _one_source_per_target(self) -> "JointMapParams":
        for name in ("sources", "scale", "offset"):
            values = getattr(self, name)
            if values is not None and len(values) != len(self.targets):
                raise ValueError(
                    f"{name} has {len(values)} values for {len(self.targets)} targets; give one per target"
                )
        return self


class JointMapOperator(Operator):
    """Retargets JointState samples by joint name (see :class:`JointMap`); samples lacking a joint, or without a
    position per name, are counted (``missing_joint``, ``malformed``)."""

    inputs = {"in": "JointState"}
    outputs = {"out": "JointState"}
    Params = JointMapParams
    counts = {
        "missing_joint": "samples refused: a source joint was missing: not mapped",
        "malformed": "samples refused: not one position per joint name: not mapped",
    }

    def setup(self) -> None:
        self.map = JointMap(self.params.sources, self.params.scale, self.params.offset)

    def on_sample(self, port: str, sample: Sample) -> None:
        try:
            position = self.map.apply(sample.data.get("name", []), sample.data.get("position", []))
        except KeyError:
            self.count("missing_joint")
            return
        except ValueError:  # a position per name is what a JointState promises, not what its schema checks
            self.count("malformed")
            return
        self.emit("out", {"name": self.params.targets, "position": position})
