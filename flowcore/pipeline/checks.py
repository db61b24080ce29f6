"""The checks of a pipeline whose operators are resolved: keys (one publisher each, types that match), shared
threads, CPUs, what is recorded, groups; each problem added at its line."""

from __future__ import annotations

import difflib
import os
from pathlib import Path
from typing import Callable

import zenoh

from flowcore import bus, files, messages
from flowcore.pipeline.loops import _check_loops
from flowcore.pipeline.model import ANY_KEY, Node, OperatorSpec, PipelineSpec, full_key, recording_group_among
from flowcore.pipeline.problems import Problems
from flowcore.pipeline.safe_yaml import LineDict, line_of
from flowcore.viewer.config import unfit_robots, unfit_trails


def _check_groups(spec: PipelineSpec, data, problems: Problems) -> None:
    """A group named under ``groups:`` with no operators, a group's max_restarts without on_failure: restart, and a
    restart for the group that records (its recording would start anew)."""
    for group in sorted(spec.groups.keys() - {op.group for op in spec.operators}):
        problems.add(
            line_of(data, ("groups", group)),
            f"group '{group}' has no operators; its groups: {', '.join(sorted({op.group for op in spec.operators}))}",
        )
    for name, group in spec.groups.items():
        if "max_restarts" in group.model_fields_set and group.on_failure != "restart":
            problems.add(
                line_of(data, ("groups", name, "max_restarts")),
                f"group '{name}': "
                f"max_restarts is for on_failure: restart (this one has on_failure: "
                f"{group.on_failure}); add on_failure: restart or leave max_restarts out",
            )
    names = sorted({op.group for op in spec.operators})
    recorder = recording_group_among(names) if names else None
    if (spec.record or spec.rerun) and recorder in spec.groups and spec.groups[recorder].on_failure == "restart":
        problems.add(
            line_of(data, ("groups", recorder, "on_failure")),
            f"group {recorder} records "
            f"the run (and shows its views); started anew, its recording would start anew: give "
            f"it on_failure: stop or continue",
        )


def _check_on_error(
    op: OperatorSpec, input_types: dict[str, str], at: Callable[..., int | None], problems: Problems
) -> None:
    if op.on_error != "stop" and not input_types:
        problems.add(
            at("on_error"),
            f"operator '{op.name}' ({op.type}) has no inputs: on_error is "
            f"for handling samples, and a source that raises stops the run; leave it out",
        )
    if "max_restarts" in op.model_fields_set and op.on_error != "restart":
        problems.add(
            at("max_restarts"),
            f"operator '{op.name}': max_restarts is for on_error: "
            f"restart (this one has on_error: {op.on_error}); add on_error: restart or leave "
            f"max_restarts out",
        )


def _check_cpu(op: OperatorSpec, at: Callable[..., int | None], problems: Problems) -> None:
    if op.cpu is None:
        return
    if not hasattr(os, "sched_setaffinity"):
        problems.add(at("cpu"), f"operator '{op.name}': cpu pins a thread on Linux only; leave it out")
    elif op.cpu >= (count := len(os.sched_getaffinity(0))):
        problems.add(
            at("cpu"),
            f"operator '{op.name}': cpu {op.cpu}, but this process may run on "
            f"{count} CPU{'s' * (count > 1)}; give 0 to {count - 1} (the n-th of them), or leave it "
            f"out",
        )


def _check_queue(op: OperatorSpec, at: Callable[..., int | None], problems: Problems) -> None:
    if "max_bytes" in op.queue.model_fields_set and op.queue.policy == "drop_oldest":
        problems.add(
            at("queue", "max_bytes"),
            f"operator '{op.name}': max_bytes is for block "
            f"queues, whose producer waits for credit; a drop_oldest queue keeps its newest "
            f"size samples whatever they weigh: set a smaller size instead",
        )


def _check_threads(spec: PipelineSpec, data: LineDict, nodes: list[Node], problems: Problems) -> None:
    """Operators that share a thread (``thread: NAME``, declared by naming it): at least two name it, all in one
    group, none a source (its ``run()`` keeps its thread), and their ``cpu`` settings agree."""
    at = {
        id(node): (lambda *loc, node=node: line_of(data["operators"][spec.operators.index(node.spec)], loc))
        for node in nodes
    }
    threads: dict[str, list[Node]] = {}
    for node in nodes:
        if node.spec.thread is not None:
            threads.setdefault(node.spec.thread, []).append(node)
    for name, members in threads.items():
        first = members[0]
        if len(members) == 1:
            close = difflib.get_close_matches(name, [other for other in threads if other != name], 1)
            problems.add(
                at[id(first)]("thread"),
                f"operator '{first.name}': no other operator "
                f"names thread '{name}'"
                + (
                    f"; did you mean '{close[0]}'?"
                    if close
                    else "; a thread is shared by naming it on two operators or more: name it on the "
                    "others too, or leave it out"
                ),
            )
        for node in members:
            if not node.input_keys:
                problems.add(
                    at[id(node)]("thread"),
                    f"operator '{node.name}' is a source: its run() "
                    f"keeps its thread to itself; leave thread out (the operators it feeds may "
                    f"share one)",
                )
            if node.spec.group != first.spec.group:
                problems.add(
                    at[id(node)]("thread"),
                    f"operator '{node.name}' is in group "
                    f"'{node.spec.group}', operator '{first.name}' on thread '{name}' in group "
                    f"'{first.spec.group}': a thread runs in one process; give them one group, or "
                    f"this one another thread",
                )
        pinned = [node for node in members if node.spec.cpu is not None]
        for node in pinned[1:]:
            if node.spec.cpu != pinned[0].spec.cpu:
                problems.add(
                    at[id(node)]("cpu"),
                    f"operator '{node.name}': cpu {node.spec.cpu}, but "
                    f"operator '{pinned[0].name}' on thread '{name}' has cpu {pinned[0].spec.cpu}: "
                    f"a thread runs on one CPU; give them one cpu, or set it on one of them (the "
                    f"thread takes it)",
                )


def allowed_cpu(index: int) -> int:
    """The ``index``-th (from 0) of the CPUs this process may run on, as an operator's ``cpu`` names it."""
    return sorted(os.sched_getaffinity(0))[index]


def _check_record(spec: PipelineSpec, data: LineDict, nodes: list[Node], problems: Problems) -> None:
    """Every recorded key expression is valid and matches a key of the pipeline."""
    keys = [zenoh.KeyExpr(key) for node in nodes for key in node.output_keys.values()]
    keys += [zenoh.KeyExpr(full_key(spec.namespace, key)) for key in spec.external]
    for index, key in enumerate(spec.record.keys):
        line = line_of(data, ("record", "keys", index))
        try:
            expression = bus.key_expr(full_key(spec.namespace, key))
        except ValueError as error:
            problems.add(line, f"record key '{key}': {error}")
            continue
        if not any(expression.intersects(k) for k in keys):
            known = ", ".join(sorted(str(k) for k in keys))
            problems.add(line, f"record key '{key}' matches none of the pipeline's keys ({known}); record one of them")


def _check_views(spec: PipelineSpec, data: LineDict, nodes: list[Node], problems: Problems) -> None:
    """The ``rerun:`` section fits the keys it shows, as the views check when a run starts them: every view of its
    declared layout matches one, every robot is bound to a JointState key, every trail is a Pose key in a 3-D
    view."""
    config = spec.rerun.in_namespace(spec.namespace)
    types = {full_key(spec.namespace, key): type_name for key, type_name in spec.external.items()}
    types |= {node.output_keys[port]: node.output_types[port] for node in nodes for port in node.output_keys}
    shown = {key: types[key] for key in sorted(types) if config.shows(key)}
    for field, found in (
        ("blueprint", config.blueprint.unmatched(list(shown))),
        ("robots", unfit_robots(config.robots, shown)),
        ("trails", unfit_trails(config.trails, config.blueprint, shown)),
    ):
        for problem in found:
            problems.add(line_of(data, ("rerun", field)), problem)


def _check_writes(spec: PipelineSpec, data: LineDict, problems: Problems, replaced: frozenset[str]) -> None:
    """The files a run writes may be written (:func:`flowcore.files.check`: none of the files the run reads, no
    folder, no file of another kind): the ``record:`` section's recording and the .rrd of ``rerun: {mode: save,
    path: ...}``, which writes over none of them nor the recording. A section named in ``replaced`` writes where its
    caller says in place of its path (``flow run --record``, ``--rerun``), and the caller checks that path."""
    inputs = run_inputs(spec, problems.file)
    if spec.record is not None and "record" not in replaced:
        try:
            files.check(spec.record.path, files.MCAP, inputs, what="record: path")
        except files.WriteRefused as error:
            problems.add(line_of(data, ("record", "path")), str(error))
    rerun = spec.rerun
    if rerun is not None and rerun.mode == "save" and rerun.path is not None and "rerun" not in replaced:
        if spec.record is not None and "record" not in replaced:
            inputs = {**inputs, spec.record.path: "the run's recording"}
        try:
            files.check(rerun.path, files.RRD, inputs, what="rerun: path")
        except files.WriteRefused as error:
            problems.add(line_of(data, ("rerun", "path")), str(error))


def run_inputs(spec: PipelineSpec, file: str) -> dict[str, str]:
    """The files a run of ``spec`` (read from ``file``) reads, described for :func:`flowcore.files.check`: the
    pipeline's YAML and every operator parameter that names an existing file (a replayed recording, weights). A
    run writes over none of them."""
    inputs = {file: "the pipeline run"} if file and Path(file).is_file() else {}
    for op in spec.operators:
        for name, value in op.params.items():
            if isinstance(value, str) and value and "\0" not in value and Path(value).is_file():
                inputs[value] = f"parameter '{name}' of operator '{op.name}'"
    return inputs


def _usable_key(key: str, problems: Problems, line: int | None, exact: str = "operator ports take exact keys") -> bool:
    """True when ``key`` is a usable exact Zenoh key; otherwise records why not (``exact`` says why it must be)."""
    try:
        expression = zenoh.KeyExpr(key)
    except zenoh.ZError as error:
        problems.add(
            line, f"'{key}' is not a valid Zenoh key ({bus.reason(error)}); use a/b/c with no leading or trailing '/'"
        )
        return False
    if "*" in str(expression) or "$" in str(expression):
        problems.add(line, f"'{key}' has a wildcard; {exact}")
        return False
    return True


def _check_keys(
    spec: PipelineSpec, data: LineDict, nodes: list[Node], unresolved: set[str], problems: Problems
) -> None:
    """Each key has one publisher, each input a key that something publishes (or may: ``unresolved``) with the
    type it takes; then the loop rules."""
    producers = _producers(spec, data, nodes, problems)
    external = _external(spec, data, producers, problems)
    _check_inputs(spec, data, nodes, producers, external, unresolved, problems)
    _check_loops(spec, data, nodes, producers, problems)


def _producers(
    spec: PipelineSpec, data: LineDict, nodes: list[Node], problems: Problems
) -> dict[str, tuple[Node, str]]:
    """Each published key -> its operator and output port; a key published twice is a problem (the first kept)."""
    producers: dict[str, tuple[Node, str]] = {}
    for node in nodes:
        here = data["operators"][spec.operators.index(node.spec)]
        for port, key in node.output_keys.items():
            if key in producers:
                other, other_port = producers[key]
                problems.add(
                    line_of(here, ("outputs", port)),
                    f"key '{key}' is published by both '{other.name}.{other_port}' and "
                    f"'{node.name}.{port}'; give each output its own key",
                )
            else:
                producers[key] = (node, port)
    return producers


def _external(
    spec: PipelineSpec, data: LineDict, producers: dict[str, tuple[Node, str]], problems: Problems
) -> dict[str, str]:
    """The pipeline's external keys, in full, -> their types: each a known type, and published by no operator."""
    external = {full_key(spec.namespace, k): v for k, v in spec.external.items()}
    for key, type_name in spec.external.items():
        if type_name not in messages.names():
            problems.add(
                line_of(data, ("external", key)),
                f"external key '{key}': unknown message type '{type_name}'; known: {', '.join(messages.names())}",
            )
        if (producer := producers.get(full_key(spec.namespace, key))) is not None:
            problems.add(
                line_of(data, ("external", key)),
                f"external key '{key}' is published by "
                f"'{producer[0].name}.{producer[1]}' too; a key has one publisher: drop it "
                f"from 'external' or give the output its own key",
            )
    return external


def _check_inputs(
    spec: PipelineSpec,
    data: LineDict,
    nodes: list[Node],
    producers: dict[str, tuple[Node, str]],
    external: dict[str, str],
    unresolved: set[str],
    problems: Problems,
) -> None:
    """Each input takes a key that an operator publishes or that is external (or may be: ``unresolved``), of the
    type it takes; an any-type input takes the type of what it is wired to."""
    for node in nodes:
        here = data["operators"][spec.operators.index(node.spec)]
        for port, key in node.input_keys.items():
            line = line_of(here, ("inputs", port))
            wanted = node.input_types[port]
            if key in producers:
                producer, out_port = producers[key]
                got = producer.output_types[out_port]
            elif key in external:
                got = external[key]
            elif key in unresolved or ANY_KEY in unresolved:
                continue
            else:
                close = difflib.get_close_matches(key, list(producers) + list(external), n=1)
                hint = f"did you mean '{close[0]}'? " if close else ""
                relative = key.removeprefix(f"{spec.namespace}/") if spec.namespace else key  # as external: takes it
                problems.add(
                    line,
                    f"operator '{node.name}' input '{port}': nothing publishes key "
                    f"'{key}'; {hint}or declare it under 'external: {{{relative}: <type>}}'",
                )
                continue
            if wanted == "*":
                node.input_types[port] = got  # an any-type port takes the type of what it is wired to
            elif got != wanted:
                problems.add(
                    line,
                    f"operator '{node.name}' input '{port}' takes {wanted} but key "
                    f"'{key}' carries {got}; connect a {wanted} output",
                )
