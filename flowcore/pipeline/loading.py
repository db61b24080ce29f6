"""Loading a pipeline: its file read, its YAML validated against the model, each operator resolved through the
registry with its parameters and ports, then the checks; every problem found, not only the first."""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import Any, Callable, Collection

from pydantic import BaseModel, ValidationError

from flowcore import registry
from flowcore.operator import Operator
from flowcore.pipeline.checks import (
    _check_cpu,
    _check_groups,
    _check_keys,
    _check_on_error,
    _check_queue,
    _check_record,
    _check_threads,
    _check_views,
    _check_writes,
    _usable_key,
)
from flowcore.pipeline.model import ANY_KEY, Node, OperatorSpec, Pipeline, PipelineSpec, full_key
from flowcore.pipeline.problems import PipelineError, Problem, Problems
from flowcore.pipeline.safe_yaml import LineDict, line_of, parse_yaml


def describe_error(error: dict, fields: list[str] | None = None, noun: str = "field") -> str:
    """One of pydantic's validation errors (an item of ``ValidationError.errors()``) in the words of a problem:
    an unknown field with the closest of ``fields`` ("did you mean"), a missing one, or a bad value with what was
    given; ``noun`` names what the fields are ("field", "parameter").

    >>> describe_error({"loc": ("gian",), "type": "extra_forbidden", "msg": ""}, ["gain"], "parameter")
    "unknown parameter 'gian'; did you mean 'gain'?"
    """
    loc = ".".join(str(p) for p in error["loc"])
    if not loc:  # a check across fields
        return error["msg"].removeprefix("Value error, ")
    if error["type"] == "extra_forbidden":
        name = str(error["loc"][-1])
        close = difflib.get_close_matches(name, fields or [], n=1)
        hint = f"did you mean '{close[0]}'?" if close else f"allowed: {', '.join(fields or []) or 'none'}"
        return f"unknown {noun} '{name}'; {hint}"
    if error["type"] == "missing":
        return f"'{loc}' is required"
    return f"'{loc}': {error['msg'].removeprefix('Value error, ')} (got {error.get('input')!r:.60})"


def _of_operator(data, error: dict, fields: list[str]) -> str:
    """:func:`describe_error` of a pipeline's validation error, named by its operator where it is in one
    (``operator 'sink': 'queue.size': ...``, not ``'operators.1.queue.size'``)."""
    loc = error["loc"]
    if len(loc) > 2 and loc[0] == "operators" and isinstance(loc[1], int):
        operators = data.get("operators") if isinstance(data, dict) else None
        operator = operators[loc[1]] if isinstance(operators, list) and loc[1] < len(operators) else None
        name = operator.get("name") if isinstance(operator, dict) else None
        if isinstance(name, str):
            return f"operator '{name}': {describe_error({**error, 'loc': loc[2:]}, fields)}"
    return describe_error(error, fields)


def fields_at(model: type[BaseModel], loc: tuple) -> list[str]:
    """The field names ``model`` allows where a validation error's ``loc`` points (an unknown field's siblings),
    for :func:`describe_error`'s "did you mean"; ``[]`` where that place holds no model."""
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        info = model.model_fields.get(part)
        if info is None:  # a name of the user's (a port, an external key): the next part is its value's field
            continue
        annotation = getattr(info, "annotation", None)
        inner = getattr(annotation, "__args__", (annotation,))
        nested = next((a for a in inner if isinstance(a, type) and issubclass(a, BaseModel)), None)
        if nested is None:
            return []
        model = nested
    return list(model.model_fields)


def load(
    path: str | Path,
    edit: Callable[[LineDict, list[Problem]], None] | None = None,
    replaced: Collection[str] = (),
) -> Pipeline:
    """Read and validate a pipeline file; raise :class:`PipelineError` with every problem. ``edit``,
    ``replaced``: as :func:`loads` takes them."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise PipelineError([Problem(str(path), None, f"cannot read the pipeline: {error.strerror}")]) from None
    except UnicodeDecodeError as error:
        hint = (
            "; a recording plays with `flow replay FILE` or in a pipeline's replay operator"
            if path.suffix == ".mcap"
            else ""
        )
        raise PipelineError(
            [
                Problem(
                    str(path),
                    None,
                    f"not a pipeline: not UTF-8 text (byte {error.start} is "
                    f"{error.object[error.start]:#04x}); a pipeline is a YAML file"
                    f"{hint}",
                )
            ]
        ) from None
    return loads(text, str(path), edit, replaced)


def loads(
    text: str,
    file: str = "<pipeline>",
    edit: Callable[[LineDict, list[Problem]], None] | None = None,
    replaced: Collection[str] = (),
) -> Pipeline:
    """Validate a pipeline's text. ``edit`` changes the parsed document (its lines kept) before it is validated,
    adding a problem for each change it refuses (:mod:`flowcore.api`'s overrides of parameters). ``replaced``: the
    sections, of ``record`` and ``rerun``, whose file the run writes elsewhere (``flow run --record``,
    ``--rerun``): their paths are not checked as files to write, the one given in their place is, by the caller."""
    data, found = parse_yaml(text, file)
    problems = Problems(file, found)
    if data is None and problems:
        raise problems.error()
    if not isinstance(data, dict):  # a list, a scalar, or null
        raise PipelineError([Problem(file, 1, "a pipeline is a mapping with 'name:' and 'operators:'")])
    if edit is not None:
        edit(data, problems.found)
    try:
        spec = PipelineSpec.model_validate(data)
    except ValidationError as error:
        for e in error.errors():
            problems.add(line_of(data, e["loc"]), _of_operator(data, e, fields_at(PipelineSpec, e["loc"])))
        raise problems.error() from None
    nodes = _resolve(spec, data, problems)
    _check_writes(spec, data, problems, frozenset(replaced))
    if problems:
        raise problems.error()
    return Pipeline(spec, nodes, text, file)


def _resolve(spec: PipelineSpec, data: LineDict, problems: Problems) -> list[Node]:
    """Resolve operator types and parameters, then check the graph of keys."""
    nodes: list[Node] = []
    unresolved: set[str] = set()  # keys of operators that failed to resolve: no cascade of errors downstream
    keys_usable = not spec.namespace or _usable_key(
        spec.namespace, problems, line_of(data, ("namespace",)), "the namespace is the exact first part of every key"
    )
    for key in spec.external:
        keys_usable &= _usable_key(key, problems, line_of(data, ("external", key)), "external keys are exact")
    seen: dict[str, int] = {}
    for index, op in enumerate(spec.operators):
        here = data["operators"][index]
        at = lambda *loc: line_of(here, loc)  # noqa: E731
        if op.name in seen:
            problems.add(
                at("name"),
                f"duplicate operator name '{op.name}' (first at line {seen[op.name]}); give each operator its own name",
            )
        seen.setdefault(op.name, at("name"))
        unresolved.update(full_key(spec.namespace, key) for key in op.outputs.values())
        resolved = _resolve_operator(op, here, at, unresolved, problems)
        if resolved is None:
            continue
        node, outputs = resolved
        _wire(node, outputs, spec.namespace, at, problems)
        nodes.append(node)
        unresolved.difference_update(node.output_keys.values())
    _check_keys(spec, data, nodes, unresolved, problems)
    _check_threads(spec, data, nodes, problems)
    _check_groups(spec, data, problems)
    if spec.record is not None and not unresolved and keys_usable:
        _check_record(spec, data, nodes, problems)
    if spec.rerun is not None and not unresolved and keys_usable:
        _check_views(spec, data, nodes, problems)
    return nodes


def _resolve_operator(
    op: OperatorSpec, here: LineDict, at: Callable[..., int | None], unresolved: set[str], problems: Problems
) -> tuple[Node, dict[str, str]] | None:
    """The node of operator ``op`` and its output keys as wired (before the namespace), or None (its problems
    added) when its type, parameters or ports fail; then :data:`ANY_KEY` joins ``unresolved`` where the keys it
    publishes are unknown."""
    try:
        cls = registry.resolve(op.type)
    except registry.UnknownOperator as error:
        problems.add(at("type"), f"operator '{op.name}': {error}")
        return None
    try:
        params = cls.Params.model_validate(op.params)
    except ValidationError as error:
        for e in error.errors():
            detail = describe_error(e, list(cls.Params.model_fields), "parameter")
            detail = relative_paths_told(op.params, problems.file, detail)
            named = e["loc"] and e["type"] != "extra_forbidden"  # "unknown parameter 'x'" names it already
            problems.add(
                line_of(here, ("params", *e["loc"])),
                f"operator '{op.name}' ({op.type}): "
                f"{'parameter ' * bool(named)}{detail}; `flow operators {op.type}` lists its parameters",
            )
        if not op.outputs and cls.default_output_keys is not Operator.default_output_keys:
            unresolved.add(ANY_KEY)  # its keys are unknown: what reads them is not refused as well
        return None
    try:
        input_types, output_types = cls.ports(params)
        outputs = op.outputs or cls.default_output_keys(params)
    except Exception as error:  # ports that depend on a file (replay) fail here with the file's name
        problems.add(
            at(), f"operator '{op.name}' ({op.type}): {relative_paths_told(op.params, problems.file, str(error))}"
        )
        if not op.outputs:
            unresolved.add(ANY_KEY)
        return None
    _check_on_error(op, input_types, at, problems)
    _check_cpu(op, at, problems)
    _check_queue(op, at, problems)
    return Node(op, cls, params, input_types, output_types), outputs


def _wire(
    node: Node, outputs: dict[str, str], namespace: str, at: Callable[..., int | None], problems: Problems
) -> None:
    """The node's full input and output keys, each port declared and each key exact; every input connected."""
    op = node.spec
    inputs = {port: wiring.key for port, wiring in op.inputs.items()}
    for kind, wired, declared, keys in (
        ("input", inputs, node.input_types, node.input_keys),
        ("output", outputs, node.output_types, node.output_keys),
    ):
        for port, key in wired.items():
            if port not in declared:
                problems.add(
                    at(kind + "s", port),
                    f"operator '{op.name}' ({op.type}) has no {kind} port "
                    f"'{port}'; its {kind}s: {', '.join(declared) or 'none'}",
                )
            elif _usable_key(key, problems, at(kind + "s", port)):
                keys[port] = full_key(namespace, key)
    for port in node.input_types.keys() - op.inputs.keys():
        problems.add(
            at("inputs") or at("type"),
            f"operator '{op.name}' ({op.type}): input port '{port}' is not connected; add 'inputs: {{{port}: <key>}}'",
        )


def relative_paths_told(params: dict[str, Any], file: str, message: str) -> str:
    """``message`` (a problem of an operator with these ``params``) with, for each relative path among the
    parameters that it names and that is not there, what the path is relative to: the working directory, where
    ``flow`` runs, as a command's arguments are, not the pipeline's folder; and where the path is when it is
    relative to the pipeline's folder or the one above it. A value is taken for a path where it has a folder or a
    file's suffix in it (``recordings/x.mcap``, ``x.mcap``), not a word (``square``); and only in a pipeline
    that is a file (``file`` names one, not a command's own: ``flow replay``)."""
    told = []
    if not Path(file).is_file():
        return message
    for value in params.values():
        if not (isinstance(value, str) and value and "\0" not in value and value in message):
            continue
        path = Path(value)
        if path.is_absolute() or path.exists() or not (len(path.parts) > 1 or path.suffix):
            continue
        hint = f"'{value}' is relative to the working directory {Path.cwd()}, not to the pipeline's folder"
        folder = Path(file).resolve().parent
        if found := next((place for place in (folder, folder.parent) if (place / path).exists()), None):
            hint += f"; it is in {found}: run flow from there, or give {found / path}"
        told.append(hint)
    return message + "".join(f" ({hint})" for hint in told)
