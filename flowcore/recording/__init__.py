"""Recordings: streams into MCAP files and back out, ours (JSON) and ROS 2 bags (CDR).

:class:`RecordingWriter` stores each payload exactly as it came off the bus (message encoding ``json``, one
``jsonschema`` schema per message type, topic ``"/" + key``, log time = publish time = event time, a sequence
number per channel, zstd chunks), so every recording opens in any MCAP tool. It ends the open chunk and flushes
the file at least once every ``flush_interval_s``: the mcap Writer otherwise holds a whole chunk (1 MiB) in
memory, and a recorder killed with ``kill -9`` would leave a file without a single message.

:func:`read` iterates a recording in log-time order, filtered by Zenoh key expressions and a time range. A file
cut short (kill -9, a partial copy) has no summary; it is scanned record by record up to the cut and its summary
is rebuilt, so it reads like a complete file, and :func:`recover` only has to write the intact part followed
by that summary.

The package, one module a job: :mod:`~flowcore.recording.writer` writes; :mod:`~flowcore.recording.reading`
reads; :mod:`~flowcore.recording.channels` checks each channel's schema and type, with the ROS 2 conversions in
:mod:`~flowcore.recording.ros2`; :mod:`~flowcore.recording.index` opens a file by its footer or by the walk of
:mod:`~flowcore.recording.scan`, whose result :mod:`~flowcore.recording.summary` splices into a complete stream;
:mod:`~flowcore.recording.recovery` finds damage and recovers; :mod:`~flowcore.recording.info` inspects.
"""

from flowcore.errors import RecordingError, errors_read_as_from
from flowcore.recording.channels import ChannelInfo, channels
from flowcore.recording.format import DAMAGED_FIX, MAGIC
from flowcore.recording.index import _index  # noqa: F401 (the tests open files by it)
from flowcore.recording.info import RecordingInfo, attachment, inspect
from flowcore.recording.reading import RecordedMessage, key_matcher, read, time_range
from flowcore.recording.recovery import damage, recover
from flowcore.recording.summary import ReadReport
from flowcore.recording.writer import RecordingWriter, versions_metadata

__all__ = [
    "DAMAGED_FIX",
    "MAGIC",
    "ChannelInfo",
    "ReadReport",
    "RecordedMessage",
    "RecordingError",
    "RecordingInfo",
    "RecordingWriter",
    "attachment",
    "channels",
    "damage",
    "inspect",
    "key_matcher",
    "read",
    "recover",
    "time_range",
    "versions_metadata",
]

errors_read_as_from(globals(), __all__)
