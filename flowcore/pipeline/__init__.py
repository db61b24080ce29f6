"""Pipelines: YAML loaded safely, with line numbers, and validated before anything starts.

Every problem names the file and line and says what to write instead, and
:func:`load` reports all of them at once (``flow validate``), not only the first.

The package: :mod:`~flowcore.pipeline.safe_yaml` reads the YAML with its lines, :mod:`~flowcore.pipeline.model`
declares what a pipeline holds, :mod:`~flowcore.pipeline.loading` validates it, with the checks of
:mod:`~flowcore.pipeline.checks` and the loop rules of :mod:`~flowcore.pipeline.loops`, each problem collected in
:class:`~flowcore.pipeline.problems.Problems`.
"""

from flowcore.errors import errors_read_as_from
from flowcore.pipeline.checks import allowed_cpu, run_inputs
from flowcore.pipeline.loading import describe_error, fields_at, load, loads, relative_paths_told
from flowcore.pipeline.model import (
    ANY_KEY,
    NAME_PATTERN,
    QUEUE_SIZES,
    GroupSpec,
    InputSpec,
    Node,
    OperatorSpec,
    Pipeline,
    PipelineSpec,
    QueueSpec,
    RecordSpec,
    full_key,
    recording_group_among,
)
from flowcore.pipeline.problems import PipelineError, Problem, Problems
from flowcore.pipeline.safe_yaml import MAX_DEPTH, MAX_VALUES, LineDict, LineList, line_of, parse_yaml

__all__ = [
    "ANY_KEY",
    "MAX_DEPTH",
    "MAX_VALUES",
    "NAME_PATTERN",
    "QUEUE_SIZES",
    "GroupSpec",
    "InputSpec",
    "LineDict",
    "LineList",
    "Node",
    "OperatorSpec",
    "Pipeline",
    "PipelineError",
    "PipelineSpec",
    "Problem",
    "Problems",
    "QueueSpec",
    "RecordSpec",
    "allowed_cpu",
    "describe_error",
    "fields_at",
    "full_key",
    "line_of",
    "load",
    "loads",
    "parse_yaml",
    "recording_group_among",
    "relative_paths_told",
    "run_inputs",
]

errors_read_as_from(globals(), __all__)
