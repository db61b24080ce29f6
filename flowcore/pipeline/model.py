"""The pipeline model: what a pipeline's YAML declares (its pydantic specs), and what validation makes of it (the
operators' classes, parameters and full keys)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from flowcore.operator import Operator, Params
from flowcore.viewer.config import RerunConfig

NAME_PATTERN = r"^[A-Za-z_][A-Za-z0-9_-]*$"
ANY_KEY = "**"  # in the keys of unresolved operators: one whose keys are unknown


QUEUE_SIZES = {"block": 4096, "drop_oldest": 1024}
"""An input's queue size when the pipeline gives none, by policy. A block input's queue is how far its producer may
run ahead, and its bytes are bounded by ``max_bytes``; a shallower one runs dry between two processes while its
producer waits for credit (docs/performance.md, "What bounds two-process throughput"). A drop_oldest queue is a
ring of samples whatever their size (its producer does not wait for it), so it stays at 1024."""


class QueueSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    size: int = Field(
        None,
        ge=32,
        le=1_000_000,
        description="samples buffered per input; default 4096 for block, 1024 for drop_oldest",
        validate_default=False,
    )
    max_bytes: int = Field(
        64 << 20,
        ge=1,
        description="block: payload bytes the input's producer may send ahead of "
        "it: fewer samples than size are queued when they are large (at most max_bytes over the "
        "largest payload so far, at least one)",
    )
    policy: Literal["block", "drop_oldest"] = Field(
        "block",
        description="block: lossless backpressure (recorded sources); drop_oldest: keep the newest (live sensors)",
    )

    @model_validator(mode="after")
    def _size_by_policy(self) -> "QueueSpec":
        if self.size is None:
            self.size = QUEUE_SIZES[self.policy]
        return self


class InputSpec(BaseModel):
    """An input port's wiring: the key it takes, and whether it closes a loop. ``inputs: {in: key}`` is short for
    ``inputs: {in: {key: key}}``."""

    model_config = ConfigDict(extra="forbid")
    key: str
    feedback: bool = Field(
        False,
        description="the input closes a loop: what it carries was caused by this "
        "operator's own outputs, later in event time (a plant's measured state)",
    )

    @model_validator(mode="before")
    @classmethod
    def _key_alone(cls, value: Any) -> Any:
        return {"key": value} if isinstance(value, str) else value


class OperatorSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(pattern=NAME_PATTERN)
    type: str
    group: str = Field("main", pattern=NAME_PATTERN, description="process that runs it: flow run --group NAME")
    params: dict[str, Any] = {}
    inputs: dict[str, InputSpec] = {}
    outputs: dict[str, str] = {}
    queue: QueueSpec = QueueSpec()
    order: Literal["event_time", "arrival"] = Field(
        "event_time",
        description="event_time: inputs merged by event time (deterministic); arrival: as they come (live)",
    )
    on_error: Literal["stop", "skip", "restart"] = Field(
        "stop",
        description="a handler that raises: stop the run (exit 1), skip the sample, or restart: skip it and "
        "make the operator anew (a new instance, set up again), up to max_restarts times in a run",
    )
    max_restarts: int = Field(3, ge=1, description="on_error: restart: the restarts a run allows, then it stops")
    cpu: int | None = Field(
        None,
        ge=0,
        description="pin the operator's thread, and the threads it starts, to the "
        "cpu-th of the CPUs this process may run on (0 the first; Linux): operators of one loop on "
        "one CPU hand their samples over without waking another",
    )
    thread: str | None = Field(
        None,
        pattern=NAME_PATTERN,
        description="run the operator's handlers on the thread of "
        "this name, shared with the other operators of its group that name it: an emit to one "
        "of them is a call on that thread, not a hand-over to another",
    )


class RecordSpec(BaseModel):
    """What a run records: the MCAP file (created with its folder) and the key expressions, within the namespace.

    In a pipeline split into groups, the process that runs group 'main' records (else its first group)."""

    model_config = ConfigDict(extra="forbid")
    path: str = Field(min_length=1, description="MCAP file to write, relative to the working directory")
    keys: list[str] = Field(["**"], min_length=1, description="Zenoh key expressions to record, within the namespace")

    @field_validator("path")
    @classmethod
    def _no_nul(cls, path: str) -> str:
        if "\0" in path:
            raise ValueError("a path cannot hold a NUL character")
        return path


def recording_group_among(groups: list[str]) -> str:
    """Of a pipeline's group names (sorted), the group whose process records its ``record:`` section (and shows its
    views): 'main' if it has one, else its first (a pipeline's own: :func:`flowcore.recorder.recording_group_of`)."""
    return "main" if "main" in groups else groups[0]


class GroupSpec(BaseModel):
    """What a pipeline does when one of its groups (a process, `flow run --group`) dies or hangs."""

    model_config = ConfigDict(extra="forbid")
    on_failure: Literal["stop", "restart", "continue"] = Field(
        "stop",
        description="stop: the pipeline stops (exit 1); restart: `flow run --spawn-groups` starts the group "
        "anew, which rejoins the running streams (what it missed is counted); continue: the groups that take its "
        "keys end those streams and run on without it",
    )
    max_restarts: int = Field(
        3, ge=1, le=1000, description="on_failure: restart: the restarts a run allows, then it stops"
    )
    lease_s: float = Field(
        2.0,
        gt=0.05,
        le=600,
        description="how long the group may go silent (hung, stopped, cut "
        "off) before the others take it as gone, s: its Zenoh link lease",
    )


class PipelineSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(pattern=NAME_PATTERN)
    description: str = ""
    namespace: str = ""
    zenoh: dict[str, Any] = {}
    external: dict[str, str] = Field({}, description="keys published outside the pipeline: key -> message type")
    record: RecordSpec | None = None
    rerun: RerunConfig | None = Field(None, description="Rerun views of the run: see flowcore.viewer.config")
    operators: list[OperatorSpec] = Field(min_length=1)
    groups: dict[str, GroupSpec] = Field(
        {}, description="group name -> what happens when it fails; groups not named here stop the pipeline"
    )


@dataclass
class Node:
    """One operator of a validated pipeline: its class, parameters and full keys."""

    spec: OperatorSpec
    cls: type[Operator]
    params: Params
    input_types: dict[str, str]
    output_types: dict[str, str]
    input_keys: dict[str, str] = field(default_factory=dict)
    output_keys: dict[str, str] = field(default_factory=dict)
    loop_outputs: set[str] = field(default_factory=set)
    """The output ports whose samples come back to a feedback input of this operator, through the loop."""
    in_loop: bool = False
    """Whether the operator sits on a loop: then it may not emit an event time earlier than the sample it handles."""

    @property
    def feedback(self) -> set[str]:
        """The input ports that close a loop."""
        return {port for port, wiring in self.spec.inputs.items() if wiring.feedback and port in self.input_keys}

    @property
    def name(self) -> str:
        return self.spec.name


@dataclass
class Pipeline:
    spec: PipelineSpec
    nodes: list[Node]
    source: str
    path: str

    @property
    def groups(self) -> list[str]:
        return sorted({node.spec.group for node in self.nodes})

    def group(self, name: str) -> GroupSpec:
        """What the pipeline does when group ``name`` fails (its ``groups:`` entry, or the defaults)."""
        return self.spec.groups.get(name) or GroupSpec()

    def key(self, relative: str) -> str:
        return full_key(self.spec.namespace, relative)

    def key_types(self) -> dict[str, str]:
        """Every full key that the pipeline's operators publish, with its message type."""
        return {node.output_keys[port]: node.output_types[port] for node in self.nodes for port in node.output_keys}

    def all_key_types(self) -> dict[str, str]:
        """Every full key of the pipeline, published or external, with its message type."""
        return {**{self.key(key): type_name for key, type_name in self.spec.external.items()}, **self.key_types()}


def full_key(namespace: str, key: str) -> str:
    return f"{namespace}/{key}" if namespace else key
