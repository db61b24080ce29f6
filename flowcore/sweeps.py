"""Sweeps: one pipeline run over a grid or a list of overrides, each run a Ray task in a process of its own, the
metrics of every run in one table.

A sweep file (``flow sweep SWEEP.yaml``; ``pipelines/sweeps/hello_sweep.yaml``)::

    pipeline: pipelines/hello.yaml        # relative paths: to the working directory, as everywhere in flowcore
    set: {source.realtime: false}         # overrides of every run
    grid:                                 # every combination, in this order ...
      gain.gain: [1.0, 2.0]
      source.seed: [0, 1]
    runs:                                 # ... for each of these (none: one)
      - {source.waveform: sine}
    metrics:                              # a column each
      samples: sink.in                    # a summary figure: OPERATOR.FIGURE (in, out, dropped, ..., a counter)
      peak: pipelines.sweeps.metrics:peak # a function of the run's Recording: module:function, imported
    output: out/sweeps/hello              # runs/NNN/recording.mcap for each run, results.parquet

Each run is :func:`flowcore.run` in a Ray task of its own process (``max_calls=1``: a worker is never reused) with
Ray's retries off (``max_retries=0``), isolated: a Zenoh session of its own on loopback that meets no other
process, so runs of one pipeline on one machine never see each other's samples, and its keys stay the pipeline's
(every run's recording has the same keys); its recording in a folder of its own, ``OUTPUT/runs/N``, which with the
table replaces an earlier sweep's in the folder whole, once every run is done. Every run's overrides are checked
before any starts. A run that fails is a row with its status, its error and its overrides; the others go on.
Ctrl-C cancels every run (exit 130), and so does SIGTERM, as a cluster's scheduler stops a job (143). Ray runs
locally by default (``ray.init()``); ``address`` is an existing cluster's (``HOST:PORT``), whose nodes see the same
files at the same paths (the working directory is each run's).
"""

from __future__ import annotations

import difflib
import fcntl
import importlib
import itertools
import os
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from flowcore import api, files
from flowcore import pipeline as pipelines
from flowcore.pipeline import Pipeline, PipelineError, Problem, line_of
from flowcore.runtime.process import SIGNALLED
from flowcore.sweep_table import PARQUET, TABLE_NEEDS, Progress, SweepResult, table_writer, write_table

RESULTS = "results.parquet"
RUNS = "runs"  # OUTPUT/runs/N/recording.mcap: the runs of the sweep whose table is OUTPUT/results.parquet
STAGED = "runs.partial"  # the runs of the sweep going on, which take the place of OUTPUT/runs with its table
REPLACED_PREFIX = "runs.replaced-"  # OUTPUT/runs.replaced-*: an earlier sweep's runs and table, put aside to go
INSTALL = 'pip install -e ".[cluster]"'
LOOK_S = 0.5  # how often the progress line is redrawn while runs go on
CANCELLED_S = 10.0  # how long a sweep cut short waits for its cancelled runs' workers to be killed
ANSWER_S = 5.0  # how long a cluster's address has to accept a connection before flow sweep gives up on it
WORKERS = {"worker_niceness": 0}
REPLACED = ("record", "rerun")  # a run records to its own folder, with no views: the sections' files are not its
"""A local Ray's workers at the priority of the command that started it: Ray lowers theirs to nice 15 by default,
which on a busy machine leaves a run a fraction of the CPU that the same run started by hand gets (and a source
paced at real time late)."""


STOPS = {signal.SIGINT: "Ctrl-C", signal.SIGTERM: "SIGTERM"}
"""The signals that cancel a sweep, as its messages name them: SIGTERM is how a cluster's scheduler (SLURM,
Kubernetes) stops a job."""


class SweepError(ValueError):
    """The sweep cannot start: ``problems`` lists every reason (file, line, what to write instead)."""

    def __init__(self, problems: list[Problem]):
        self.problems = problems
        super().__init__("\n".join(str(problem) for problem in problems))


class SweepSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    pipeline: str = Field(min_length=1, description="the pipeline file, relative to the working directory")
    set: dict[str, Any] = Field({}, description="OPERATOR.PARAMETER -> value, for every run")
    grid: dict[str, list[Any]] = Field({}, description="OPERATOR.PARAMETER -> values: a run for every combination")
    runs: list[dict[str, Any]] = Field([], description="overrides of a run each; the grid is run for each of them")
    metrics: dict[str, str] = Field(
        {},
        description="column -> OPERATOR.FIGURE (a summary figure) or module:function "
        "(a function of the run's Recording)",
    )
    output: str = Field("out/sweep", min_length=1, description="folder of the runs' recordings and the table")


@dataclass(frozen=True)
class Sweep:
    """A sweep, checked: the pipeline, each run's overrides (``common`` in all), the metrics, the output folder."""

    pipeline: str
    runs: list[dict[str, Any]]
    common: dict[str, Any]
    metrics: dict[str, str]
    output: Path


def runs_of(grid: Mapping[str, list] | None = None, runs: list[Mapping[str, Any]] | None = None) -> list[dict]:
    """Each run's own overrides: every combination of the ``grid``'s values (the last name varying fastest) for
    each of ``runs`` (one run of no overrides when there are none).

    >>> runs_of({"gain.gain": [1, 2], "source.seed": [0, 1]}, [{"source.count": 5}])
    ... # doctest: +NORMALIZE_WHITESPACE
    [{'source.count': 5, 'gain.gain': 1, 'source.seed': 0}, {'source.count': 5, 'gain.gain': 1, 'source.seed': 1},
     {'source.count': 5, 'gain.gain': 2, 'source.seed': 0}, {'source.count': 5, 'gain.gain': 2, 'source.seed': 1}]
    """
    grid = dict(grid or {})
    combinations = [dict(zip(grid, values)) for values in itertools.product(*grid.values())]
    return [{**run, **combination} for run in (runs or [{}]) for combination in combinations]


def load(path: str | Path) -> Sweep:
    """Read and check a sweep file (safe YAML; every problem at once, each with file and line)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise SweepError(
            [Problem(str(path), None, f"cannot read the sweep: {getattr(error, 'strerror', error)}")]
        ) from None
    data, problems = pipelines.parse_yaml(text, str(path))
    if data is None or not isinstance(data, dict):
        raise SweepError(
            problems or [Problem(str(path), 1, "a sweep is a mapping with 'pipeline:' and 'grid:' or 'runs:'")]
        )
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as error:
        raise SweepError(problems + _spec_problems(error, str(path), lambda loc: line_of(data, loc))) from None
    if problems:
        raise SweepError(problems)

    said: dict[str, tuple[str, int | None]] = {}  # an override's name -> its section and line in the sweep
    for section, loc, names in (
        ("set", (), spec.set),
        ("grid", (), spec.grid),
        *(("runs", (index,), run) for index, run in enumerate(spec.runs)),
    ):
        for name in names:
            said.setdefault(name, (f"{section} {name}", line_of(data, (section, *loc, name))))
    lines = {name: line_of(data, ("metrics", name)) for name in spec.metrics}
    return check(
        spec.pipeline,
        runs_of(spec.grid, spec.runs),
        spec.set,
        spec.metrics,
        spec.output,
        file=str(path),
        said=said,
        lines=lines,
    )


def check(
    pipeline: str | Path,
    runs: list[dict[str, Any]],
    common: Mapping[str, Any] | None = None,
    metrics: Mapping[str, str] | None = None,
    output: str | Path = "out/sweep",
    file: str = "flowcore.sweep",
    said: Mapping[str, tuple[str, int | None]] | None = None,
    lines: Mapping[str, int | None] | None = None,
) -> Sweep:
    """A :class:`Sweep` once every run's overrides are valid for the pipeline and every metric names an operator's
    figure or an importable function; else :class:`SweepError` with every problem, nothing started. ``said``: an
    override's name -> how the sweep ``file`` writes it and its line there; ``lines``: a metric's line."""
    said = dict(said or {})
    problems: list[Problem] = []
    try:
        nodes = {node.name: node for node in api.load(pipeline, replaced=REPLACED).nodes}
    except PipelineError as error:
        raise SweepError(error.problems) from None
    for run in runs or [{}]:
        overrides = {**(common or {}), **run}
        try:
            loaded = api.load(
                pipeline, overrides, lambda name: said.get(name, (f"overrides[{name!r}]", None))[0], REPLACED
            )
        except PipelineError as error:
            for problem in error.problems:  # an override's problem at its line in the sweep, the pipeline's beside
                name = next(
                    (
                        name
                        for name in overrides
                        if problem.message.startswith(said.get(name, (f"overrides[{name!r}]",))[0] + ": ")
                    ),
                    None,
                )
                if name is not None:
                    at = f" ({problem.file}:{problem.line})" if problem.line else ""
                    problem = Problem(file, said.get(name, ("", None))[1], problem.message + at)
                if problem not in problems:
                    problems.append(problem)
        else:
            for problem in _reads_what_it_replaces(loaded, Path(output), file, said):
                if problem not in problems:
                    problems.append(problem)
    for name, source in (metrics or {}).items():
        line = (lines or {}).get(name)
        if ":" in source:
            try:
                metric_function(source)
            except (ImportError, AttributeError, TypeError, ValueError) as error:
                problems.append(Problem(file, line, f"metric '{name}': {error}"))
        elif (operator := source.partition(".")[0]) not in nodes:
            problems.append(
                Problem(
                    file,
                    line,
                    f"metric '{name}': '{source}' names no operator of the pipeline; "
                    f"write OPERATOR.FIGURE (its operators: {', '.join(nodes)}) or "
                    f"module:function",
                )
            )
        elif wrong := _no_figure(nodes[operator], source.partition(".")[2]):
            problems.append(Problem(file, line, f"metric '{name}': {wrong}"))
    if problems:
        raise SweepError(problems)
    return Sweep(
        str(pipeline), [dict(run) for run in runs or [{}]], dict(common or {}), dict(metrics or {}), Path(output)
    )


def _reads_what_it_replaces(
    loaded: Pipeline, output: Path, file: str, said: Mapping[str, tuple[str, int | None]]
) -> list[Problem]:
    """A Problem for each file a run of ``loaded`` reads (:func:`flowcore.pipeline.run_inputs`) in ``output``'s runs,
    which the sweep replaces with its own (a replay of an earlier sweep's run): at the line of the override that
    names it in the sweep ``file``, else in the pipeline."""
    folders = [(output / RUNS).resolve(), (output / STAGED).resolve()]
    problems = []
    for source, description in pipelines.run_inputs(loaded.spec, loaded.path).items():
        if not any(Path(source).resolve().is_relative_to(folder) for folder in folders):
            continue
        name = next(
            (
                f"{op.name}.{param}"
                for op in loaded.spec.operators
                for param, value in op.params.items()
                if value == source
            ),
            None,
        )
        where, line = said.get(name, (None, None)) if name else (None, None)
        problems.append(
            Problem(
                file if where else loaded.path,
                line,
                f"{where or description}: {source} is among the runs in {output}, which this sweep replaces with "
                f"its own; copy it out of there first, or give the sweep another output",
            )
        )
    return problems


def _no_figure(node, figure: str) -> str | None:
    """What is wrong with ``figure`` as a summary figure of ``node``'s operator, known before it runs: one that
    declares its counts has no figure besides them and every operator's; one that declares none may count any name,
    so only a name a letter or two from one of every operator's (``inn``) is taken for a slip."""
    counts = node.cls.counts
    wrong = api.OperatorSummary.no_figure(node.name, figure, counts)
    if wrong is None or counts or difflib.get_close_matches(figure, api.OperatorSummary.NAMES, 1, 0.6):
        return wrong
    return None


def metric_function(source: str) -> Callable:
    """The function ``module:function`` names (imported; the working directory is on the path, as for
    ``python -m``)."""
    module, _, name = source.partition(":")
    if not module or not name:
        raise ValueError(f"'{source}' is no function: write module:function")
    if os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())
    function = getattr(importlib.import_module(module), name)
    if not callable(function):
        raise TypeError(f"'{source}' is not a function")
    return function


def measured(result: api.RunResult, metrics: Mapping[str, str]) -> dict[str, Any]:
    """A finished run's metrics: summary figures, and functions of its :class:`~flowcore.arrays.Recording` (a dict a
    function returns is a column per item, ``name.item``)."""
    values: dict[str, Any] = {}
    recorded = api.Recording(result.recording) if result.recording is not None else None
    for name, source in metrics.items():
        if ":" not in source:
            values[name] = result.figure(source)
            continue
        if recorded is None:
            raise RuntimeError(f"metric '{name}': the run left no recording to measure")
        value = metric_function(source)(recorded)
        values.update(
            {f"{name}.{item}": part for item, part in value.items()} if isinstance(value, dict) else {name: value}
        )
    return values


def run_one(pipeline: str, overrides: dict[str, Any], metrics: dict[str, str], folder: str, cwd: str) -> dict:
    """One run of a sweep, in the process it has to itself (a Ray task's): :func:`flowcore.run` isolated, its
    recording in ``folder``; its row: status, error, metrics, wall time, and the lines the run logged (a fault's
    traceback among them)."""
    os.chdir(cwd)
    Path(folder).mkdir(parents=True, exist_ok=True)  # on a node of a cluster, the sweep's folder may not be there
    lines: list[str] = []
    started = time.time()
    row = {"status": "ok", "error": "", "exit_code": 0}
    try:
        result = api.run(
            pipeline, overrides, record=Path(folder) / "recording.mcap", isolated=True, views=False, log=lines.append
        )
        row["exit_code"] = result.exit_code
        if result.ok:
            row.update(measured(result, metrics))
        else:
            said = [fault.partition("\n")[0] for fault in result.faults] or lines[-3:]  # a fault without its trace
            row.update(status="failed", error="; ".join(said) or f"exit code {result.exit_code}")
        row["recording"] = str(result.recording) if result.recording else ""
    except Exception as error:  # the run's own failure, or a metric's: this row's error, the others go on
        row.update(status="failed", error=f"{type(error).__name__}: {error}", exit_code=1)
    row.update(started=started, wall_s=time.time() - started, log="\n".join(lines))
    return row


def ray_module():
    """Ray, or ImportError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ImportError(
            f"flow sweep runs on Ray, which is not installed: {INSTALL} (or pip install 'ray[default]')"
        ) from None
    return ray


def sweep(
    pipeline: str | Path,
    grid: Mapping[str, list] | None = None,
    runs: list[Mapping[str, Any]] | None = None,
    *,
    overrides: Mapping[str, Any] | None = None,
    metrics: Mapping[str, str] | None = None,
    output: str | Path = "out/sweep",
    address: str | None = None,
    progress: bool | None = None,
) -> SweepResult:
    """Run ``pipeline`` once for each of :func:`runs_of` ``(grid, runs)``, with ``overrides`` in every run, on Ray
    (this machine's unless ``address``), and collect ``metrics`` (column -> ``OPERATOR.FIGURE`` or
    ``module:function``) into a table: :class:`SweepResult`, also written to ``output/results.parquet``.
    Raises :class:`SweepError` before anything starts when an argument, an override or a metric is wrong."""
    if isinstance(grid, Mapping):  # a generator given would be used up by the check below: taken once, here
        grid = {name: list(values) if isinstance(values, Iterator) else values for name, values in grid.items()}
    runs = list(runs) if isinstance(runs, Iterator) else runs
    arguments = {"grid": grid, "runs": runs, "overrides": overrides, "metrics": metrics}
    try:  # the sweep file's own model: a grid of one value, not a list of them, named as a file's would be
        SweepSpec.model_validate(
            {"pipeline": str(pipeline), "output": str(output)}
            | {SECTION_OF.get(name, name): value for name, value in arguments.items() if value is not None}
        )
    except ValidationError as error:
        raise SweepError(
            _spec_problems(error, "flowcore.sweep", named=lambda loc: (ARGUMENT_OF.get(loc[0], loc[0]), *loc[1:]))
        ) from None
    checked = check(pipeline, runs_of(grid, runs), overrides, metrics, output)
    return execute(checked, address=address, progress=progress)


def _spec_problems(
    error: ValidationError,
    file: str,
    line: Callable[[tuple], int | None] = lambda loc: None,
    named: Callable[[tuple], tuple] = lambda loc: loc,
) -> list[Problem]:
    """What :class:`SweepSpec` refused, a Problem each: in ``file`` at the ``line`` of its place, which is
    ``named`` as the user wrote it (a sweep file's section, or flowcore.sweep's argument)."""
    return [
        Problem(
            file,
            line(e["loc"]),
            pipelines.describe_error({**e, "loc": named(e["loc"])}, pipelines.fields_at(SweepSpec, e["loc"])),
        )
        for e in error.errors()
    ]


SECTION_OF = {"overrides": "set"}  # flowcore.sweep's argument -> the sweep file's section of the same
ARGUMENT_OF = {section: argument for argument, section in SECTION_OF.items()}


def _first_line(error: BaseException) -> str:
    """An error's first non-blank line (Ray's run to many), or its type's name when it says nothing."""
    return next((line for line in str(error).splitlines() if line.strip()), type(error).__name__)


def execute(
    checked: Sweep,
    address: str | None = None,
    progress: bool | None = None,
    stream=sys.stderr,
    cancelled_by: Callable[[], str] = lambda: STOPS[signal.SIGINT],
) -> SweepResult:
    """Run a checked sweep on Ray (started here unless it is running already, and then shut down again);
    :class:`ConnectionError` when Ray cannot be started or reached at ``address``. A KeyboardInterrupt while the runs
    go on cancels those not done: they are rows ``cancelled`` whose error is ``cancelled_by()`` (what raised it: Ray
    raises a KeyboardInterrupt of its own for a signal handler's exception), and the result is ``interrupted``.
    The output folder is held until the table is written (:func:`_held`): a second sweep into it meanwhile is
    :class:`~flowcore.files.WriteRefused` before anything starts. The runs record into ``OUTPUT/runs.partial``,
    which takes the place of an earlier sweep's ``runs`` and table only once every run is done
    (:func:`_put_in_place`): the folder never holds the runs of two sweeps, and the earlier stays whole until then.
    A sweep cut short replaces no earlier sweep: its table is written beside its runs in ``runs.partial``.
    What the earlier sweep left that is not its own, or is to be recovered, is refused first (:func:`_earlier`)."""
    with _held(checked.output):
        return _execute(checked, address, progress, stream, cancelled_by)


@contextmanager
def _held(output: Path):
    """Within the block, ``output`` (made if need be) is held with an exclusive lock, which goes with the process:
    another sweep's runs would replace this one's recordings under its table, and its table this one's."""
    if output.exists() and not output.is_dir():
        raise files.WriteRefused(f"{output}: is a file, not a folder; give the folder the sweep's runs go to")
    try:
        output.mkdir(parents=True, exist_ok=True)
        descriptor = os.open(output, os.O_RDONLY | os.O_DIRECTORY)
    except OSError as error:
        raise files.WriteRefused(f"{output}: cannot write the sweep's runs there: {error.strerror}") from None
    try:
        fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(descriptor)
        raise files.WriteRefused(
            f"{output}: another sweep is writing into it now; wait until it has finished, or give another output"
        ) from None
    try:
        yield
    finally:
        os.close(descriptor)


def _earlier(output: Path) -> int:
    """How many runs of an earlier sweep ``output/runs`` holds (a new sweep replaces them with its own once its table
    is written). WriteRefused, naming the file, where the folder holds what a sweep would lose or did not make: a
    non-empty ``runs.partial`` (the runs of a sweep cut short: with an earlier sweep there, or killed), a run's
    recording cut short (``recording.mcap.partial``, which ``flow recover`` saves), anything in ``runs`` but a run's
    folder of its MCAP ``recording.mcap``, and what a sweep stopped as it replaced another put aside
    (``runs.replaced-*``)."""
    staged = output / STAGED
    for aside in sorted(output.glob(f"{REPLACED_PREFIX}*")):
        if aside.is_dir() and not aside.is_symlink() and not any(aside.iterdir()):
            aside.rmdir()  # made by a sweep killed before it put anything there: nothing to lose
            continue
        raise files.WriteRefused(
            f"{aside}: holds what a sweep put aside as it replaced an earlier sweep's runs and table, and did not "
            f"remove (it was stopped or killed meanwhile, or something else came into those runs); where {output} "
            f"holds runs and a table, they are the later sweep's and this folder can go; else move its runs and "
            f"table back into {output}. Then sweep again"
        )
    if os.path.lexists(staged) and (not staged.is_dir() or staged.is_symlink() or any(staged.iterdir())):
        raise files.WriteRefused(
            f"{staged}: holds the runs of a sweep cut short, which did not take the place of the earlier sweep's (its "
            f"table beside them, where it was written); save what they recorded (`flow recover "
            f"RUN/recording.mcap.partial RUN/recording.mcap` where a run was cut short), then move the folder away "
            f"and sweep again"
        )
    return _runs_made(output / RUNS)


def _runs_made(runs: Path) -> int:
    """How many runs' folders ``runs`` holds (none where it is not there); WriteRefused, naming the file, where it
    holds a run's recording cut short or anything a sweep did not make."""
    if not os.path.lexists(runs):
        return 0
    if runs.is_symlink() or not runs.is_dir():
        raise files.WriteRefused(f"{runs}: {_NOT_RUNS}")
    count = 0
    for run in sorted(runs.iterdir()):
        if run.is_symlink() or not run.is_dir() or not run.name.isdigit():
            raise files.WriteRefused(f"{run}: {_NOT_RUNS}")
        count += 1
        for made in sorted(run.iterdir()):
            if made.name == f"recording.mcap{files.PARTIAL}":
                raise files.WriteRefused(
                    f"{made}: a run of the earlier sweep was cut short there; save what it recorded with `flow "
                    f"recover {made} {made.with_name('recording.mcap')}`, then remove it and sweep again"
                )
            if (
                made.name != "recording.mcap"
                or made.is_symlink()
                or not made.is_file()
                or not files.ours(made, files.MCAP)
            ):
                raise files.WriteRefused(f"{made}: {_NOT_RUNS}")
    return count


_NOT_RUNS = (
    "is not what a sweep made (a folder per run, each with its recording.mcap), and a sweep replaces the earlier "
    "sweep's runs only where all of them are its own; move it away, or give the sweep another output"
)


def _put_in_place(output: Path, rows: list[dict[str, Any]], target: Path, stream) -> Path | None:
    """Put the sweep's runs (``output/runs.partial``) and its table (``rows``, written to ``target``) in the place
    of the earlier sweep's, if any; the table's path (None without pandas). The earlier table and then its runs
    move aside (to ``runs.replaced-*``) first, then the runs come in, then the table is written: killed at any
    point, the folder holds one sweep's runs and table, runs without a table, or neither (both sweeps then in their
    folders beside it, which the next sweep names: :func:`_earlier`), never runs beside another sweep's table. A
    failure or Ctrl-C on the way puts everything back where it was, this sweep's table written beside its runs in
    ``runs.partial``, and is raised. The rows' paths follow their runs from ``runs.partial`` to ``runs``. The
    earlier sweep is removed last, unless something a sweep did not make came into its runs meanwhile: then it is
    kept where it was put aside, and ``stream`` is told so; so it is where a Ctrl-C stops its removal, which comes
    once this sweep is in place: the sweep is done."""
    staged, runs = (output / STAGED).resolve(), (output / RUNS).resolve()
    earlier = [path for path in (output / RESULTS, runs) if os.path.lexists(path)]
    aside = Path(tempfile.mkdtemp(dir=output, prefix=REPLACED_PREFIX)) if earlier else None
    try:
        for path in earlier:
            os.rename(path, aside / path.name)
        os.rename(staged, runs)
        _moved(rows, staged, runs)
        table = write_table(rows, target)
    except BaseException:
        if os.path.lexists(runs) and not os.path.lexists(staged):
            os.rename(runs, staged)
        _moved(rows, runs, staged)  # where they were not moved yet, none names runs/: nothing changes
        taken = [path for path in earlier if os.path.lexists(aside / path.name) and os.path.lexists(path)]
        for path in reversed(earlier):
            if os.path.lexists(aside / path.name) and path not in taken:
                os.rename(aside / path.name, path)
        if aside is not None and not taken:
            aside.rmdir()
        try:
            kept = write_table(rows, staged / RESULTS)
        except Exception:  # what is put back from may be the table's own failure (a full disk)
            kept = None
        earlier_said = (
            f"the earlier sweep's {' and '.join(path.name for path in taken)} stay in {aside} (a file was put in "
            f"their place meanwhile, and is kept)"
            if taken
            else "the earlier sweep is as it was"
        )
        stream.write(
            f"sweep: stopped as it replaced the earlier sweep; {earlier_said}; this sweep's "
            f"{'runs and table are' if kept else 'runs are'} in {staged}\n"
        )
        raise
    if aside is None:
        return table
    try:
        _runs_made(aside / RUNS)
        shutil.rmtree(aside)
    except files.WriteRefused as error:
        stream.write(f"sweep: the earlier sweep's runs, replaced, are kept in {aside}, not removed: {error}\n")
    except KeyboardInterrupt:
        stream.write(f"sweep: stopped as it removed the earlier sweep it replaced; what is left of it is in {aside}\n")
    return table


def _moved(rows: list[dict[str, Any]], source: Path, target: Path) -> None:
    """The rows' paths in the folder ``source`` (a run's recording), from there to the folder ``target``."""
    inside, there = f"{source}{os.sep}", f"{target}{os.sep}"
    for row in rows:
        row.update({name: value.replace(inside, there) for name, value in row.items() if isinstance(value, str)})


def _execute(checked: Sweep, address, progress, stream, cancelled_by) -> SweepResult:
    """:func:`execute`, its output held."""
    ray = ray_module()
    target = files.check(
        checked.output / RESULTS, PARQUET, {checked.pipeline: "the pipeline the sweep runs"}, what="the sweep's table"
    )
    earlier = _earlier(checked.output)
    held = [f"{earlier} run{'s' * (earlier != 1)}"] * bool(earlier) + ["its table"] * files.replaces(target)
    if held and table_writer() is None:  # the earlier table would go and none take its place
        raise files.WriteRefused(
            f"{target}: this sweep would replace the earlier sweep's runs and table, but cannot write a table without "
            f"{TABLE_NEEDS}; install them, or give the sweep another output"
        )
    if held:
        stream.write(
            f"sweep: replaces the earlier sweep in {checked.output} ({' and '.join(held)}) once this sweep's runs are done\n"
        )
    started_here = not ray.is_initialized()
    if started_here:
        try:
            if address:
                _answers(address)
            with _sigterm_kept():
                ray.init(
                    address=address,
                    log_to_driver=False,
                    **({} if address else {"include_dashboard": False, "_system_config": WORKERS}),
                )
        except Exception as error:  # no cluster there, a token it refuses, another Ray: Ray's words, one line
            if address:
                raise ConnectionError(
                    f"cannot connect to Ray at {address}: {_first_line(error)}; check the cluster from this shell with "
                    f"`ray status --address {address}`, or leave --address out to start Ray on this machine"
                ) from None
            raise ConnectionError(f"cannot start Ray on this machine: {_first_line(error)}") from None
    task = ray.remote(num_cpus=1, max_retries=0, max_calls=1)(run_one)
    (checked.output / STAGED).mkdir(exist_ok=True)
    width = len(str(len(checked.runs) - 1))
    cwd = os.getcwd()
    rows: list[dict[str, Any]] = [{"run": index, **run} for index, run in enumerate(checked.runs)]
    pending = {
        task.remote(
            checked.pipeline,
            {**checked.common, **run},
            checked.metrics,
            str((checked.output / STAGED / f"{index:0{width}d}").resolve()),
            cwd,
        ): index
        for index, run in enumerate(checked.runs)
    }
    bar = Progress(stream, len(rows), ray, progress)
    interrupted = False
    try:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1, timeout=LOOK_S)
            for ref in done:
                index = pending.pop(ref)
                try:
                    rows[index].update(ray.get(ref))
                except Exception as error:  # the worker died (killed, out of memory): the run failed, not the sweep
                    rows[index].update(
                        status="failed", error=f"{type(error).__name__}: {_first_line(error)}", exit_code=1
                    )
            bar.draw(rows)
    except KeyboardInterrupt:
        interrupted = True
        for ref, index in pending.items():
            ray.cancel(ref, force=True)
            rows[index].update(status="cancelled", error=cancelled_by())
        ray.wait(list(pending), num_returns=len(pending), timeout=CANCELLED_S)  # their workers gone, writing nothing
    finally:
        bar.close(rows)
        if started_here:
            ray.shutdown()
    if interrupted and (earlier or files.replaces(target)):  # the earlier sweep stays: cut short, this one is less
        stream.write(f"sweep: cut short, it replaces nothing: {_runs_in(checked)} holds its runs and table\n")
        return SweepResult(rows, write_table(rows, checked.output / STAGED / RESULTS), interrupted)
    return SweepResult(rows, _put_in_place(checked.output, rows, target, stream), interrupted)


def _answers(address: str) -> None:
    """Nothing where something accepts a connection at a cluster's address, as Ray resolves it (this machine's own
    names to its IP) within ANSWER_S; ConnectionError saying so where nothing does. Ray would retry its connection
    20 times there, about 40 s each, before it gave up. An address with a scheme (``ray://``, Ray Client's) is left
    to Ray."""
    from ray._private.services import canonicalize_bootstrap_address

    if "://" in address:
        return
    resolved = canonicalize_bootstrap_address(address)  # None: "auto" found no cluster, Ray starts one
    if resolved is None:
        return
    host, _, port = resolved.rpartition(":")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=ANSWER_S).close()
    except OSError as error:
        said = resolved if resolved == address else f"{resolved} (what Ray resolves {address} to)"
        raise ConnectionError(f"nothing answers at {said}: {error}") from None


@contextmanager
def _sigterm_kept():
    """Within the block (``ray.init``), Ray puts SIGTERM handlers of its own in place: one that exits at once (15),
    and under it abseil's failure handler, which aborts the process 3 s after a SIGTERM. After the block a handler
    the caller has set (``flow sweep``'s, which cancels the runs and writes the table) is put back, in place of both.
    Where the caller left the default, Ray's stay: its exit shuts down the Ray the sweep started."""
    held = signal.getsignal(signal.SIGTERM)
    try:
        yield
    finally:
        if held not in (signal.SIG_DFL, None) and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, held)


def add_command(sub) -> None:
    """``flow sweep SWEEP.yaml [--address HOST:PORT] [--output DIR]``."""
    command = sub.add_parser(
        "sweep",
        help="run a pipeline over a grid or list of overrides on Ray, a table of "
        "every run's metrics (Parquet, and printed)",
    )
    command.add_argument("file", metavar="SWEEP.yaml", help="the sweep: pipeline, set, grid, runs, metrics, output")
    command.add_argument(
        "--address",
        metavar="HOST:PORT",
        help="an existing Ray cluster's address (default: Ray on this machine, started for the sweep)",
    )
    command.add_argument(
        "--output", metavar="DIR", help="the folder of the runs and the table, in place of the sweep's output:"
    )
    command.set_defaults(func=cmd_sweep)


@contextmanager
def _signals_cancel(checked: Sweep):
    """Within the block, a first Ctrl-C or SIGTERM raises KeyboardInterrupt (which cancels the runs), even where the
    shell that started the command ignores SIGINT (a script's background job), as they stop ``flow run``; a second
    of either ends the process at once, :data:`SIGNALLED` + its number, without waiting for the cancelling and Ray's
    shutdown. Yields what stopped the sweep: a function of no arguments giving the first signal's number (SIGINT
    before any)."""
    came: list[int] = []

    def force(signum, frame):
        said = f"flow sweep: {STOPS[signum]} while the runs were cancelled: stopped at once; {_cut_short(checked)}"
        os.write(sys.stderr.fileno(), f"{said}\n".encode())
        _kill_local_ray()
        os._exit(SIGNALLED + signum)

    def first(signum, frame):
        for stop in STOPS:
            signal.signal(stop, force)
        came.append(signum)
        said = f"flow sweep: {STOPS[signum]}: cancelling the runs (Ctrl-C or SIGTERM again: at once)"
        os.write(sys.stderr.fileno(), f"{said}\n".encode())
        raise KeyboardInterrupt

    previous = {stop: signal.signal(stop, first) for stop in STOPS}
    try:
        yield lambda: came[0] if came else signal.SIGINT
    finally:
        for stop, handler in previous.items():
            signal.signal(stop, handler)


def _kill_local_ray() -> None:
    """Kill the Ray this process started (its head's processes and theirs: agents, workers, a run's), if any."""
    import psutil  # a dependency of Ray's

    node = getattr(sys.modules.get("ray._private.worker"), "_global_node", None)
    heads = [info.process.pid for infos in getattr(node, "all_processes", {}).values() for info in infos]
    for pid in heads:
        try:
            head = psutil.Process(pid)
            for process in [*head.children(recursive=True), head]:
                process.kill()
        except psutil.Error:  # gone already
            continue


def _runs_in(checked: Sweep) -> Path:
    """The folder of the sweep's runs: ``runs``, or ``runs.partial`` where they did not take the place of an
    earlier sweep's (cut short while an earlier sweep is there, or stopped before its table)."""
    staged = checked.output / STAGED
    return staged if staged.is_dir() else checked.output / RUNS


def _cut_short(checked: Sweep) -> str:
    """Where a run cut short by Ctrl-C or SIGTERM left what it recorded."""
    return f"a cut-short run's recording is {_runs_in(checked)}/RUN/recording.mcap.partial (`flow recover` saves it)"


def cmd_sweep(args) -> int:
    """Exit codes: 0 every run finished, 1 a run failed, 2 the sweep is invalid, Ray is missing or its cluster
    cannot be reached, 130 Ctrl-C, 143 SIGTERM."""
    try:
        ray_module()
        checked = load(args.file)
    except ImportError as error:
        print(f"flow sweep: {error}", file=sys.stderr)
        return 2
    except SweepError as error:
        print(error, file=sys.stderr)
        count = len(error.problems)
        print(f"{args.file}: {count} problem{'s' * (count != 1)}; nothing was started", file=sys.stderr)
        return 2
    if args.output:
        checked = Sweep(checked.pipeline, checked.runs, checked.common, checked.metrics, Path(args.output))
    with _signals_cancel(checked) as stopped_by:
        try:
            result = execute(checked, address=args.address, cancelled_by=lambda: STOPS[stopped_by()])
        except (files.WriteRefused, ConnectionError) as error:
            print(f"flow sweep: {error}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:  # while Ray started or shut down: no table
            result = None
        signum = stopped_by()
        if result is None:
            print(f"flow sweep: stopped by {STOPS[signum]}; {_cut_short(checked)}", file=sys.stderr)
            return SIGNALLED + signum
        return _report(checked, result, signum)


def _report(checked: Sweep, result: SweepResult, signum: int) -> int:
    """Print a finished or cancelled sweep's table and its runs that did not succeed; the exit code (``signum``: the
    signal that cancelled the runs, where one did)."""
    print(result)
    if result.table_path is not None:
        print(f"table: {result.table_path}; recordings: {_runs_in(checked)}")
    for row in result.failed:
        own = {name: value for name, value in row.items() if name in checked.runs[row["run"]]}
        print(f"run {row['run']} {own}: {row['status']}: {row['error']}", file=sys.stderr)
    if result.interrupted:
        print(f"flow sweep: {STOPS[signum]} cancelled the runs not done; {_cut_short(checked)}", file=sys.stderr)
        return SIGNALLED + signum
    return 1 if result.failed else 0
