"""flowcore: a streaming data-flow engine for robot learning.

Operators read and write Zenoh keys; pipelines are YAML; every stream can be
recorded to MCAP and viewed in Rerun. The public API for operator authors:
"""

from flowcore.messages import InvalidPayload, MessageType
from flowcore.operator import Field, Operator, Params
from flowcore.wire import Sample

__all__ = ["Field", "InvalidPayload", "MessageType", "Operator", "Params", "Sample"]
__version__ = "0.1.0"
