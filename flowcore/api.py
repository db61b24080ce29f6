"""flowcore from Python: run a pipeline with changed parameters, and read a recording's keys into arrays.

:func:`run` is what ``flow run`` does, in this process, returning what the run did as data (:class:`RunResult`):
its exit status, the summary's figures per operator, the recording. ``overrides`` sets operators' parameters by
name, ``{"gain.gain": 3.0}``, checked as the YAML's are before anything starts (``flow run --set gain.gain=3``
is the same thing). :class:`Recording` reads a recording's keys as numpy arrays with their event times, and as
pandas DataFrames where pandas is installed (:mod:`flowcore.arrays`).

>>> result = run("pipelines/hello.yaml", {"source.realtime": False, "source.count": 8, "sink.every": 100},
...              log=lambda line: None)
hello/doubled @ 0.000 s: {"values":[0.0,1.414213562373095,2.0]}
>>> result.exit_code, result.operators["gain"].received, result.figure("sink.in")
(0, 8, 8)
>>> from flowcore.pipeline import PipelineError
>>> try:
...     run("pipelines/hello.yaml", {"gain.gian": 3.0})
... except PipelineError as error:
...     print(error)
pipelines/hello.yaml:11: overrides['gain.gian']: operator 'gain' (map) has no parameter 'gian'; did you mean 'gain'? `flow operators map` lists its parameters
"""

from __future__ import annotations

import dataclasses
import difflib
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Collection, Mapping

import yaml
from pydantic import ValidationError

from flowcore import bus, files, registry
from flowcore import pipeline as pipelines
from flowcore.arrays import Recording, Samples
from flowcore.errors import view_errors
from flowcore.pipeline import LineDict, Pipeline, Problem, line_of

__all__ = ["OperatorSummary", "Recording", "RunRefused", "RunResult", "Samples", "load", "prepare", "run"]

ASSIGNMENT = re.compile(r"^(?P<name>[^=\s]+)=(?P<value>.*)$", re.DOTALL)
ISOLATED = {"listen": {"endpoints": [bus.LOOPBACK]}, "connect": {"endpoints": []}}
"""The Zenoh configuration of a run apart: a session of its own on a free loopback port that connects to no one and
that no one finds (multicast scouting is off; gossip passes on only the peers it is connected to)."""


class RunRefused(ValueError):
    """A run cannot start as asked (a group the pipeline lacks, a namespace that is no key, a record target that
    must not be written, views that cannot be shown: spawn without a display, no viewer at the URL); nothing was
    started, and an earlier recording at its path is as it was."""


# ---------------------------------------------------------------------------------------------------- overrides


def assignment(text: str) -> tuple[str, Any]:
    """``OPERATOR.PARAMETER=VALUE`` (``flow run --set``) as (name, value), the value read as YAML reads a scalar or
    a flow collection, safely: ``3`` an int, ``3.0`` a float, ``adwin`` text, ``[1, 2]`` a list.

    >>> assignment("gain.gain=3.5"), assignment("source.waveform=ramp"), assignment("a.b=[1, 2]")
    (('gain.gain', 3.5), ('source.waveform', 'ramp'), ('a.b', [1, 2]))
    """
    found = ASSIGNMENT.match(text)
    if not found or "." not in found["name"]:
        raise ValueError(f"'{text}' is no assignment: write OPERATOR.PARAMETER=VALUE, e.g. gain.gain=2.5")
    if not found["value"].strip():
        raise ValueError(f"'{text}' gives no value: write OPERATOR.PARAMETER=VALUE (quote text: name='')")
    value, problems = pipelines.parse_yaml(found["value"], "--set")
    if problems:
        raise ValueError(f"'{text}': {problems[0].message}")
    return found["name"], _plain(value)


def _plain(value: Any) -> Any:
    """``value`` with the line-keeping dicts and lists of :func:`flowcore.pipeline.parse_yaml` as plain ones."""
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_plain(item) for item in value]
    return value


class _Overrides:
    """The edit of a pipeline's parsed document that sets ``overrides`` (``OPERATOR.PARAMETER`` -> value), each
    checked first (the operator is there, it has the parameter, the value validates) and refused with a problem at
    the operator's line otherwise; ``said(name)``: how the user wrote the override, for the messages."""

    def __init__(self, overrides: Mapping[str, Any], file: str, said: Callable[[str], str]):
        self.overrides, self.file, self.said = dict(overrides), file, said
        self.document: LineDict | None = None

    def __call__(self, data: LineDict, problems: list[Problem]) -> None:
        self.document = data
        operators = data.get("operators")
        if not isinstance(operators, list):
            return  # validation says what is wrong with it
        named = {op.get("name"): op for op in operators if isinstance(op, dict)}
        for name, value in self.overrides.items():
            operator, _, parameter = name.partition(".")
            if problem := self._set(named, operator, parameter, value, self.said(name)):
                problems.append(problem)

    def _set(self, named: dict, operator: str, parameter: str, value: Any, said: str) -> Problem | None:
        if not operator or not parameter:
            return Problem(
                self.file,
                None,
                f"{said}: name an operator and one of its parameters, "
                f"OPERATOR.PARAMETER (e.g. {next(iter(named), 'gain')}.gain)",
            )
        op = named.get(operator)
        if op is None:
            close = difflib.get_close_matches(operator, [str(name) for name in named], 1)
            hint = f"did you mean '{close[0]}'? " if close else ""
            return Problem(
                self.file,
                None,
                f"{said}: no operator '{operator}'; {hint}its operators: {', '.join(str(name) for name in named)}",
            )
        try:
            cls = registry.resolve(op.get("type"))
        except (registry.UnknownOperator, TypeError):
            return None  # validation names the unknown type
        line = line_of(op, ("params", parameter)) or line_of(op, ("params",)) or op.line
        fields = list(cls.Params.model_fields)
        if parameter not in fields:
            close = difflib.get_close_matches(parameter, fields, 1)
            hint = f"did you mean '{close[0]}'?" if close else f"its parameters: {', '.join(fields) or 'none'};"
            return Problem(
                self.file,
                line,
                f"{said}: operator '{operator}' ({op['type']}) has no parameter "
                f"'{parameter}'; {hint} `flow operators {op['type']}` lists its parameters",
            )
        params = op.get("params")
        if params is None:
            params = op["params"] = LineDict()
            params.line, params.key_lines, op.key_lines["params"] = op.line, {}, op.line
        if not isinstance(params, dict):
            return None  # validation says params must be a mapping
        try:
            cls.Params.model_validate({**params, parameter: value})
        except ValidationError as error:
            mine = [e for e in error.errors() if e["loc"][:1] == (parameter,)]
            if mine:
                detail = pipelines.describe_error(mine[0], fields, "parameter")
                return Problem(
                    self.file,
                    line,
                    f"{said}: operator '{operator}' ({op['type']}): parameter {detail}; "
                    f"`flow operators {op['type']}` lists its parameters",
                )
        params[parameter] = value
        params.key_lines.setdefault(parameter, line)
        return None

    def source(self, text: str) -> str:
        """The pipeline's YAML as it runs, overrides set: what its recording keeps (comments are not kept)."""
        if not self.overrides or self.document is None:
            return text
        changes = ", ".join(f"{name}={value!r}" for name, value in self.overrides.items())
        return f"# {self.file} with {changes}\n" + yaml.safe_dump(_plain(self.document), sort_keys=False)


def load(
    source: str | Path | Pipeline,
    overrides: Mapping[str, Any] | None = None,
    said: Callable[[str], str] = lambda name: f"overrides[{name!r}]",
    replaced: Collection[str] = (),
) -> Pipeline:
    """A pipeline (a file, or one parsed already) with ``overrides`` (``OPERATOR.PARAMETER`` -> value) set, checked
    as its YAML is: :class:`~flowcore.pipeline.PipelineError` lists every problem, each naming the file, the
    operator's line and the override (``said`` writes it as the user did). ``replaced``: the sections (``record``,
    ``rerun``) whose file the run writes elsewhere, as :func:`flowcore.pipeline.loads` takes them."""
    if isinstance(source, Pipeline) and not overrides:
        return source
    path = source.path if isinstance(source, Pipeline) else str(source)
    edit = _Overrides(overrides or {}, path, said)
    if isinstance(source, Pipeline):
        loaded = pipelines.loads(source.source, source.path, edit, replaced)
    else:
        loaded = pipelines.load(source, edit, replaced)
    return dataclasses.replace(loaded, source=edit.source(loaded.source))


# ---------------------------------------------------------------------------------------------------- runs


def cli_words(option: str) -> str:
    """An option as ``flow run`` spells it, for its messages: ``--set gain.gain``, ``flow run --namespace``."""
    return f"--set {option}" if "." in option else f"flow run --{option}"


def prepare(
    source: str | Path | Pipeline,
    overrides: Mapping[str, Any] | None = None,
    *,
    groups: list[str] | None = None,
    namespace: str | None = None,
    connect: list[str] | None = None,
    record: str | Path | None = None,
    isolated: bool = False,
    views: bool = True,
    rerun_given: bool = False,
    said: Callable[[str], str] = lambda option: f"overrides[{option!r}]" if "." in option else option,
) -> Pipeline:
    """The pipeline a run runs, checked before anything starts: loaded with its ``overrides``; in ``namespace``
    (every key under it, in place of the pipeline's: ``flow run --namespace``); a client of the routers
    ``connect`` names (``flow run --connect``); or ``isolated``, with a Zenoh session of its own that meets no
    other process (a run beside others of the same pipeline; ``flow echo`` does not see it either); without its
    Rerun views unless ``views``; ``rerun_given``: the views go where ``flow run --rerun`` says, not to the
    ``rerun:`` section's path (checked where they start). A ``record`` target, like ``rerun_given``, stands in for
    the section's path, which is then not checked. Refused: an invalid pipeline or override (:class:`PipelineError`), ``groups``
    it does not have, a namespace that is no key, a ``record`` target that must not be written
    (:class:`RunRefused`); ``said`` words the options as the caller wrote them."""
    replaced = {"record"} if record is not None else set()
    if rerun_given or not views:
        replaced.add("rerun")
    loaded = load(source, overrides, said, replaced)
    if unknown := sorted(set(groups or []) - set(loaded.groups)):
        raise RunRefused(f"{loaded.path}: no group {', '.join(unknown)}; its groups: {', '.join(loaded.groups)}")
    if namespace:
        from flowcore.runtime.runs import in_namespace, namespace_problem

        if problem := namespace_problem(namespace):
            raise RunRefused(f"{said('namespace')}: {problem}")
        loaded = in_namespace(loaded, namespace)
    zenoh = loaded.spec.zenoh
    if connect:  # a client of that router, in place of the zenoh: section's connect endpoints (bus.py says why)
        zenoh = bus.merge(zenoh, {"mode": "client", "connect": {"endpoints": list(connect)}})
    if isolated:
        zenoh = bus.merge(zenoh, ISOLATED)
    spec = loaded.spec.model_copy(update={"zenoh": zenoh, **({} if views else {"rerun": None})})
    loaded = dataclasses.replace(loaded, spec=spec)
    if record is not None:
        try:
            files.check(record, files.MCAP, pipelines.run_inputs(loaded.spec, loaded.path), what=said("record"))
        except files.WriteRefused as error:
            raise RunRefused(str(error)) from None
    return loaded


RUNTIME_COUNTS = ("restarts",)  # what the runtime counts for an operator (on_error: restart), declared or not


@dataclass(frozen=True)
class OperatorSummary:
    """One operator's row of a run's summary: samples received and emitted, dropped, invalid, handler errors,
    the handler's mean and 99th-percentile time (us), and the operator's own counters."""

    name: str
    type: str
    received: int
    emitted: int
    dropped: int
    invalid: int
    errors: int
    mean_us: float
    p99_us: float
    counters: dict[str, int] = field(default_factory=dict)

    FIGURES = {"in": "received", "out": "emitted", "mean us": "mean_us", "p99 us": "p99_us"}  # the table's names

    STANDARD = ("received", "emitted", "dropped", "invalid", "errors", "mean_us", "p99_us")  # every operator's
    NAMES = ("in", "out", "dropped", "invalid", "errors", "mean_us", "p99_us")  # the same, as a figure is named

    def figure(self, name: str) -> float:
        """A figure by the summary's column name (``in``, ``out``, ``dropped``, ...) or a counter's name (one its
        operator declares in ``counts`` and never counted is 0)."""
        attribute = self.FIGURES.get(name, name)
        if attribute in self.STANDARD:
            return getattr(self, attribute)
        if name in self.counters:
            return self.counters[name]
        raise KeyError(self.no_figure(self.name, name, self.counters))

    @classmethod
    def no_figure(cls, operator: str, name: str, counters) -> str | None:
        """What is wrong with ``name`` as a figure of ``operator``, whose counters are ``counters`` (names), in words;
        None where it is one."""
        if cls.FIGURES.get(name, name) in cls.STANDARD or name in counters or name in RUNTIME_COUNTS:
            return None
        known = list(dict.fromkeys([*cls.NAMES, *sorted(counters)]))
        close = difflib.get_close_matches(name, known, 1)
        return (
            f"operator '{operator}' has no figure '{name}'"
            + (f"; did you mean '{close[0]}'?" if close else "")
            + f" (its figures: {', '.join(known)})"
        )


@dataclass(frozen=True)
class RunResult:
    """What a run did: ``exit_code`` as ``flow run`` exits (0 done, 1 failed, 2 refused, 130 Ctrl-C), the
    summary's figures per operator, the lines below its table, the faults that stopped it, the recording (None
    when the run recorded nothing, or its recording is not complete), and its wall-clock span (s since the epoch).
    ``summary`` is the table ``flow run`` prints."""

    exit_code: int
    operators: dict[str, OperatorSummary]
    lines: list[str]
    faults: list[str]
    recording: Path | None
    summary: str
    started: float
    ended: float

    @classmethod
    def of(cls, exit_code: int, runtime, recording: Path | None, started: float) -> RunResult:
        """The result of a :class:`~flowcore.runtime.Runtime` that has ended with ``exit_code``, now."""
        faults = [str(fault) for fault in runtime.faults]
        return cls(
            exit_code,
            _operators(runtime),
            runtime.summary_lines(),
            faults,
            recording,
            runtime.summary(),
            started,
            time.time(),
        )

    @property
    def ok(self) -> bool:
        return self.exit_code == 0

    def figure(self, name: str) -> float:
        """A summary figure as ``OPERATOR.FIGURE``: ``gain.out``, ``sink.in``, ``predictor.updates`` (a counter)."""
        operator, _, figure = name.partition(".")
        if operator not in self.operators:
            close = difflib.get_close_matches(operator, list(self.operators), 1)
            raise KeyError(
                f"no operator '{operator}' in the run"
                + (f"; did you mean '{close[0]}'?" if close else "")
                + f" its operators: {', '.join(self.operators)}"
            )
        return self.operators[operator].figure(figure)


def run(
    pipeline: str | Path | Pipeline,
    overrides: Mapping[str, Any] | None = None,
    *,
    record: str | Path | None = None,
    namespace: str | None = None,
    groups: list[str] | None = None,
    isolated: bool = False,
    views: bool = True,
    connect: list[str] | None = None,
    log: Callable[[str], None] | None = None,
) -> RunResult:
    """Run ``pipeline`` (a YAML file, or a parsed :class:`~flowcore.pipeline.Pipeline`) in this process until its
    sources end, as ``flow run`` does: Ctrl-C stops it cleanly (exit code 130).

    Parameters
    ----------
    overrides
        ``{"OPERATOR.PARAMETER": value}``: parameters set in place of the YAML's, checked as the YAML is
        (``flow run --set``).
    record
        Record every key of the pipeline to this MCAP file, in place of its ``record:`` section.
    namespace, groups, connect
        As ``flow run --namespace``, ``--group``, ``--connect``.
    isolated
        A Zenoh session of its own that meets no other process: runs of one pipeline side by side never meet.
    views
        Keep the pipeline's ``rerun:`` views (False: none).
    log
        Where the run's lines go (stderr by default).

    Raises :class:`~flowcore.pipeline.PipelineError` and :class:`RunRefused` (views that cannot be shown among
    them) before anything starts;
    :class:`~flowcore.runtime.runs.RunConflict` when another run of the pipeline runs on the same keys, or a run
    of another pipeline publishes one of its keys.
    """
    from flowcore.runtime.process import run_to_end
    from flowcore.runtime.runs import PYTHON

    loaded = prepare(
        pipeline,
        overrides,
        groups=groups,
        namespace=namespace,
        connect=connect,
        record=record,
        isolated=isolated,
        views=views,
    )
    started = time.time()
    try:
        code, runtime = run_to_end(
            loaded,
            groups,
            record_path=None if record is None else str(record),
            log=log or (lambda line: print(line, file=sys.stderr, flush=True)),
            started_by=PYTHON,
        )
    except Exception as error:
        if isinstance(error, view_errors()):  # raised as the views start, before any operator does
            raise RunRefused(f"{loaded.path}: {error}") from error
        raise
    return RunResult.of(code, runtime, _recorded(loaded, runtime.groups, record), started)


def _operators(runtime) -> dict[str, OperatorSummary]:
    """The summary's rows of a finished :class:`~flowcore.runtime.Runtime` as data, by operator name."""
    return {
        runner.name: OperatorSummary(
            runner.name,
            runner.node.spec.type,
            runner.stats.received,
            runner.stats.emitted,
            runner.stats.dropped,
            runner.stats.invalid,
            runner.stats.errors,
            runner.stats.mean_us(),
            runner.stats.p99_us(),
            {**dict.fromkeys(runner.operator.counts, 0), **runner.operator.counters},  # a declared count not made: 0
        )
        for runner in runtime.runners
    }


def _recorded(loaded: Pipeline, groups: list[str], record: str | Path | None) -> Path | None:
    """The complete recording a run of ``groups`` left, or None: the pipeline's ``record:`` file only where one of
    those groups is the one that records it (else the file there is another run's)."""
    if record is None and loaded.spec.record is not None and pipelines.recording_group_among(loaded.groups) in groups:
        record = loaded.spec.record.path
    if record is None:
        return None
    path = Path(record)
    return path if path.is_file() and path.stat().st_size else None
