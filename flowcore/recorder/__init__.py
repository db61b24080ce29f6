"""The recorder: live Zenoh samples into an MCAP file, payload bytes as they came, without loss.

Two ways to run it. A pipeline's (``record:``, ``flow run --record``) is a :class:`RecorderProcess`, a tap in a
process of its own (:mod:`flowcore.tap`; :func:`flowcore.recorder.run.main` is its child): its MCAP writing stays off the
pipeline's GIL, and a pipeline killed by kill -9 still leaves a complete file. ``flow record`` runs a
:class:`Recorder` in its own process: it subscribes to key expressions, each subscription with a bounded
FifoChannel: a full channel blocks the publisher (``CongestionControl.BLOCK``, as the runtime publishes), so a
recorder that falls behind slows the pipeline down instead of dropping samples. One thread reads all the
channels and is the only one to touch the :class:`~flowcore.recording.RecordingWriter` (it is not
thread-safe). Zenoh's channels have no receive with a timeout, so that thread polls them, sleeping a little
longer each time it finds them all empty (up to ``IDLE_MAX_S``); when traffic stops it still flushes the file
within ``flush_interval_s``, so a kill -9 loses at most about a second.

Each sample's type comes from its encoding (``application/json;<Type>``, see :mod:`flowcore.wire`), or for a
plain Zenoh client from the types the pipeline declares; its event time from the 25-byte attachment header
(a plain client's: its Zenoh timestamp); a pipeline's recorder knows the types of the pipeline's keys.
Watermarks are not recorded; an end of stream marks its key done, and a pipeline's recorder finishes the file
once every pipeline key it records has ended. A gap in a key's sequence numbers counts samples lost before they
reached the recorder (a publisher that drops); the first sample seen on a key sets its sequence, so joining a
live stream late is no loss.

Its modules: :mod:`~flowcore.recorder.live` (``flow record``'s :class:`Recorder`), :mod:`~flowcore.recorder.run`
(a run's :class:`RecorderProcess` and its child), :mod:`~flowcore.recorder.tracks` (what both share).
"""

from flowcore.recorder.live import Recorder
from flowcore.recorder.run import (
    PIPELINE_ATTACHMENT,
    RecorderProcess,
    for_run,
    pipeline_keys,
    recording_group_of,
)

__all__ = [
    "PIPELINE_ATTACHMENT",
    "Recorder",
    "RecorderProcess",
    "for_run",
    "pipeline_keys",
    "recording_group_of",
]
