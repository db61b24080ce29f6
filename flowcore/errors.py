"""Errors that more than one layer names, apart from the code that raises them.

:class:`RecordingError`: the runtime tells a recording it cannot read (bad input, not a bug) from an operator's
fault without importing the MCAP stack of :mod:`flowcore.recording`, which raises it and from which it is imported.
:func:`view_errors`: what the Rerun views raise where they cannot be shown, for the CLI and :func:`flowcore.run`
alike. :func:`errors_read_as_from`: a package's errors read, in tracebacks, as where they are imported from."""


class RecordingError(ValueError):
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
