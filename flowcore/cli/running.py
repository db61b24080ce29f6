"""``flow run``, ``flow validate`` and ``flow operators``: run a pipeline, check pipelines without running them, and
list the operator types they are made of."""

from __future__ import annotations

import argparse
import inspect
import re
import sys
from pathlib import Path
from typing import Callable

import annotated_types

from flowcore import bus, pipeline, registry
from flowcore.cli.common import FAILED, INVALID, OK, endpoint
from flowcore.errors import view_errors
from flowcore.recording import RecordingError


def _load(path: str) -> pipeline.Pipeline | None:
    try:
        return pipeline.load(path)
    except pipeline.PipelineError as error:
        _told(error, path)
        return None


def _told(error: pipeline.PipelineError, path: str) -> int:
    """Print every problem of the pipeline at ``path``, and that nothing was started; the exit code."""
    print(error, file=sys.stderr)
    count = len(error.problems)
    print(f"{path}: {count} problem{'s' * (count != 1)}; nothing was started", file=sys.stderr)
    return INVALID


def cmd_run(args) -> int:
    from flowcore.api import RunRefused, assignment, cli_words, prepare
    from flowcore.runtime import run_pipeline
    from flowcore.viewer.destination import DestinationError, run_destination

    try:
        overrides = dict(assignment(text) for text in args.set or [])
    except ValueError as error:
        print(f"flow run --set: {error}", file=sys.stderr)
        return INVALID
    try:
        destination = run_destination(args.rerun)
    except DestinationError as error:
        print(f"flow run --rerun: {error}", file=sys.stderr)
        return INVALID
    try:  # what flowcore.run checks too (flowcore.api)
        loaded = prepare(
            args.pipeline,
            overrides,
            groups=args.group,
            namespace=args.namespace,
            connect=args.connect,
            record=args.record,
            rerun_given=destination is not None,
            said=cli_words,
        )
    except pipeline.PipelineError as error:
        return _told(error, args.pipeline)
    except RunRefused as error:
        print(error, file=sys.stderr)
        return INVALID
    if args.spawn_groups:
        return _spawn_groups(loaded, args)
    return _ended(
        args.pipeline,
        lambda: run_pipeline(
            loaded,
            args.group,
            summary=not args.quiet,
            record_path=args.record,
            rerun=destination,
            supervised=args.supervised,
            rejoin=args.rejoin,
            summary_to=args.summary_to,
            run_id=args.run_id,
        ),
    )


def _spawn_groups(loaded: pipeline.Pipeline, args) -> int:
    """``flow run --spawn-groups``: every group in a process of its own, under one supervisor."""
    from flowcore.runtime.supervisor import Supervisor, SupervisorError

    if args.group:
        print("flow run --spawn-groups runs every group; leave --group out", file=sys.stderr)
        return INVALID
    try:
        supervisor = Supervisor(
            loaded, args.record, args.rerun, args.connect, summary=not args.quiet, namespace=args.namespace
        )
    except SupervisorError as error:
        print(f"{args.pipeline}: {error}", file=sys.stderr)
        return INVALID
    supervisor.common += [word for text in args.set or [] for word in ("--set", text)]  # every group's parameters
    return _ended(args.pipeline, supervisor.run)


def _ended(path: str, run: Callable[[], int]) -> int:
    """The exit code of ``run()``, a run of the pipeline at ``path``, or of the error that ended it, said in one line
    that names the pipeline: 2 for a run that cannot be as asked (a second run of the pipeline beside one running,
    views or a recording refused), 1 for a failure of Zenoh."""
    from flowcore.runtime.runs import RunConflict

    try:
        return run()
    except RunConflict as error:
        print(f"{path}: {error}", file=sys.stderr)
        return INVALID
    except view_errors() as error:  # most say already that they are the views' ("rerun spawn needs a display")
        said = str(error)
        print(f"{path}: {said if said.startswith('rerun') else 'rerun: ' + said}", file=sys.stderr)
        return INVALID
    except bus.BusError as error:
        print(f"{path}: {error}", file=sys.stderr)
        return FAILED
    except RecordingError as error:
        print(f"{path}: {error}", file=sys.stderr)
        return INVALID


def cmd_validate(args) -> int:
    bad = 0
    for path in args.pipelines:
        loaded = _load(path)
        if loaded is None:
            bad += 1
        else:
            print(f"{path}: ok ({len(loaded.nodes)} operators, groups {', '.join(loaded.groups)})")
    return INVALID if bad else OK


def cmd_operators(args) -> int:
    if not args.name:
        for name in registry.names():
            try:
                doc = _summary(name)
            except registry.UnknownOperator as error:
                doc = f"(fails to load: {error})"
            print(f"{name:16} {doc}")
        return OK
    try:
        cls = registry.resolve(args.name)
    except registry.UnknownOperator as error:
        print(error, file=sys.stderr)
        return INVALID
    print(f"{args.name}: {cls.__module__}.{cls.__qualname__}\n")
    print(inspect.cleandoc(cls.__doc__ or "").split("\n\n")[0] + "\n")
    try:
        inputs, outputs = cls.ports(cls.Params())
    except Exception:  # required parameters (a replay's path): its ports depend on them
        print("inputs, outputs: set by its parameters\n")
    else:
        print("inputs:  " + (", ".join(f"{p} ({t})" for p, t in inputs.items()) or "none"))
        print("outputs: " + (", ".join(f"{p} ({t})" for p, t in outputs.items()) or "none") + "\n")
    print("parameters:")
    for name, info in cls.Params.model_fields.items():
        default = "required" if info.is_required() else f"default {info.default!r}"
        bounds = "".join(
            f", {_BOUNDS[type(limit)]} {_limit(limit)}" for limit in info.metadata if type(limit) in _BOUNDS
        )
        print(f"  {name}: {_type_name(info.annotation)}{bounds}, {default}\n      {info.description or ''}")
    if cls.counts:
        print("\ncounts (in the run summary, as NAME=N):")
        for name, meaning in cls.counts.items():
            print(f"  {name}: {meaning}")
    return OK


_BOUNDS = {
    annotated_types.Gt: ">",
    annotated_types.Ge: ">=",
    annotated_types.Lt: "<",
    annotated_types.Le: "<=",
    annotated_types.MinLen: "at least",
    annotated_types.MaxLen: "at most",
}  # a parameter's limits, in words


def _limit(limit) -> str:
    """The value of one of a parameter's limits (``Gt(0)``: 0; ``MinLen(3)``: 3 items)."""
    for field in ("gt", "ge", "lt", "le"):
        if hasattr(limit, field):
            return repr(getattr(limit, field))
    return f"{getattr(limit, 'min_length', None) or getattr(limit, 'max_length', None)} items"


SUMMARY_WIDTH = 100  # the most of an operator's first sentence that `flow operators` shows, cut at a clause


def _summary(name: str) -> str:
    """The :func:`first_sentence` of operator ``name``'s docstring, read from its module's source where one entry point names
    it, without importing the module (so the listing imports no operator, nor what they need: torch, MuJoCo);
    from the class itself otherwise (one registered in this process, a class its module imports from elsewhere)."""
    import ast
    import importlib.util
    from importlib.metadata import entry_points

    entries = [entry for entry in entry_points(group=registry.GROUP) if entry.name == name]
    module, _, qualname = entries[0].value.partition(":") if len(entries) == 1 else ("", "", "")
    try:
        spec = importlib.util.find_spec(module) if module and "." not in qualname else None
        tree = ast.parse(Path(spec.origin).read_text(encoding="utf-8")) if spec and spec.origin else None
    except (ImportError, OSError, SyntaxError, UnicodeDecodeError, ValueError):
        tree = None
    found = [node for node in (tree.body if tree else []) if isinstance(node, ast.ClassDef) and node.name == qualname]
    return first_sentence((ast.get_docstring(found[0]) if found else None) or registry.resolve(name).__doc__)


def first_sentence(doc: str | None) -> str:
    """A docstring's first sentence on one line, cut at its last clause within :data:`SUMMARY_WIDTH` (and `` ...``)
    where it is longer."""
    paragraph = " ".join(inspect.cleandoc(doc or "").split("\n\n")[0].split())
    sentence = re.split(r"(?<=\.) (?=[A-Z])", paragraph)[0]
    if len(sentence) <= SUMMARY_WIDTH:
        return sentence
    cut = max(sentence.rfind(mark, 0, SUMMARY_WIDTH) for mark in (", ", "; ", ": ", " ("))
    return (sentence[:cut] if cut > 0 else sentence[: sentence.rfind(" ", 0, SUMMARY_WIDTH)]) + " ..."


def _type_name(annotation) -> str:
    return annotation.__name__ if isinstance(annotation, type) else str(annotation).replace("typing.", "")


def add_commands(sub) -> None:
    """Add ``run``, ``validate`` and ``operators`` to the ``flow`` command's subcommands."""
    _add_run(sub)

    validate = sub.add_parser("validate", help="check pipelines without running them; lists every problem")
    validate.add_argument("pipelines", nargs="+", metavar="pipeline")
    validate.set_defaults(func=cmd_validate)

    ops = sub.add_parser("operators", help="list operator types, or show one's ports and parameters")
    ops.add_argument("name", nargs="?")
    ops.set_defaults(func=cmd_operators)


def _add_run(sub) -> None:
    run = sub.add_parser("run", help="run a pipeline until its sources end (Ctrl-C stops it cleanly)")
    run.add_argument("pipeline", help="pipeline YAML file")
    run.add_argument("--group", action="append", help="run only this group's operators (repeatable)")
    run.add_argument("--quiet", action="store_true", help="no summary table at the end")
    run.add_argument(
        "--record",
        metavar="PATH",
        help="record every key of the pipeline to this MCAP file "
        "(in place of its record: section); written to PATH.partial and renamed once complete; an "
        "earlier recording there is replaced (said at the start), any other file refused",
    )
    run.add_argument(
        "--rerun",
        nargs="+",
        metavar="MODE",
        help="Rerun views: save [PATH] (default beside the "
        "recording) | spawn | serve | connect [URL] (in place of its rerun: destination)",
    )
    run.add_argument(
        "--connect",
        action="append",
        type=endpoint,
        metavar="ENDPOINT",
        help="meet the other groups "
        "through this router (`flow router`), as its client, e.g. tcp/192.168.1.10:7447 (repeatable; "
        "in place of its zenoh: section's mode and connect endpoints)",
    )
    run.add_argument(
        "--spawn-groups",
        action="store_true",
        help="run every group in a process of its own under one "
        "supervisor, which applies each group's on_failure (groups: section); one summary, one exit code",
    )
    run.add_argument(
        "--namespace",
        metavar="NAME",
        help="put every key under this namespace in place of the "
        "pipeline's namespace: a second run of a pipeline beside one already running",
    )
    run.add_argument(
        "--set",
        action="append",
        metavar="OPERATOR.PARAMETER=VALUE",
        help="set an operator's "
        "parameter in place of the pipeline's (the value read as YAML: 3, 2.5, adwin, [1, 2]), checked "
        "as the YAML is (repeatable)",
    )
    run.add_argument("--run-id", help=argparse.SUPPRESS)  # the run a group --spawn-groups started belongs to
    run.add_argument("--supervised", action="store_true", help=argparse.SUPPRESS)  # a group --spawn-groups started
    run.add_argument("--rejoin", action="store_true", help=argparse.SUPPRESS)  # ... started anew
    run.add_argument("--summary-to", metavar="FILE.json", help=argparse.SUPPRESS)  # ... whose summary it prints
    run.set_defaults(func=cmd_run)
