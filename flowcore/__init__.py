"""flowcore: a streaming data-flow engine for robot learning.

Operators read and write Zenoh keys; pipelines are YAML; every stream can be
recorded to MCAP and viewed in Rerun. The public API for operator authors below; for running pipelines and reading
recordings from Python, :func:`run`, :class:`Recording` and :func:`sweep` (:mod:`flowcore.api`,
:mod:`flowcore.sweeps`), loaded when first used.
"""

from flowcore.errors import InputError
from flowcore.messages import InvalidPayload, MessageType
from flowcore.operator import Field, Operator, Params
from flowcore.wire import Sample

__all__ = [
    "Field",
    "InputError",
    "InvalidPayload",
    "MessageType",
    "Operator",
    "Params",
    "Recording",
    "Sample",
    "run",
    "sweep",
]
__version__ = "0.1.0"


def __getattr__(name: str):
    """``flowcore.run``, ``flowcore.Recording``, ``flowcore.sweep``: imported when first used, so that an operator
    module that imports flowcore loads no runtime."""
    if name in ("run", "Recording"):
        from flowcore import api

        return getattr(api, name)
    if name == "sweep":
        from flowcore.sweeps import sweep

        return sweep
    raise AttributeError(f"module 'flowcore' has no attribute {name!r}")
