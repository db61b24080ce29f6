"""Errors that more than one layer names, apart from the code that raises them.

:class:`InputError`, and :class:`RecordingError` among them: the runtime tells an operator's bad input (a recording
it cannot read, a weights file of another model: not a bug) from its fault without importing the MCAP stack of
:mod:`flowcore.recording`, which raises RecordingError and from which it is imported.
:func:`view_errors`: what the Rerun views raise where they cannot be shown, for the CLI and :func:`flowcore.run`
alike. :func:`errors_read_as_from`: a package's errors read, in tracebacks, as where they are imported from."""


class InputError(ValueError):
    """A file or value an operator was given that it cannot use (bad input, not a bug): a run's fault says it by
    its message alone, which names the file or parameter and what to give instead, with no traceback. Raise it from
    ``setup`` (or a source's ``run``) where what the pipeline gives is wrong in a way its parameters' checks could
    not see before the run (a weights file of another model)."""


class RecordingError(InputError):
    """A recording that cannot be read: missing, not MCAP, or holding channels flowcore cannot decode."""


def view_errors() -> tuple[type[Exception], ...]:
    """What the Rerun views raise where the pipeline's or the recording's views cannot be shown (no display to spawn
    on, no viewer at the URL, a blueprint that fits no key), loaded on first use: importing rerun-sdk takes most of a
    second."""
    from flowcore.viewer import BlueprintError, RerunError, RobotError

    return BlueprintError, RerunError, RobotError


def errors_read_as_from(package: dict, names) -> None:
    """Give each exception class among ``names`` in ``package`` (a package's ``globals()``) that package's
    ``__module__``, so that a traceback names it as it is imported (``flowcore.pipeline.PipelineError``, not the
    module inside the package that defines it).

    >>> package = {"__name__": "lab", "LabError": type("LabError", (ValueError,), {}), "limit": 3}
    >>> errors_read_as_from(package, ["LabError", "limit"])
    >>> package["LabError"].__module__
    'lab'
    """
    for name in names:
        value = package[name]
        if isinstance(value, type) and issubclass(value, Exception):
            value.__module__ = package["__name__"]
