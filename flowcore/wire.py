"""What a flowcore sample looks like on Zenoh.

The payload is the message's JSON (a Tensor's ``.npy`` bytes), exactly the bytes that
go into MCAP. Everything else rides in the Zenoh attachment, a fixed 25-byte header:

====== ======= ===========================================================
offset type    meaning
====== ======= ===========================================================
0      uint8   kind: 0 data, 1 watermark (no payload), 2 end of stream
1      int64   event time, ns: when the thing happened, not when it was sent
9      uint64  sequence number per publisher: gaps count as drops
17     int64   producer watermark, ns: the producer emits nothing earlier
====== ======= ===========================================================

The encoding is ``application/json;<MessageType>`` (``application/x-npy;Tensor``),
so any Zenoh client can tell the type of a sample without knowing the pipeline.
"""

from __future__ import annotations

import struct
import time

DATA, WATERMARK, END = 0, 1, 2
HEADER = struct.Struct("<BqQq")
HEADER_SIZE = HEADER.size  # looked up once: Struct.size is a descriptor call, too dear for every received sample
JSON_MEDIA, NPY_MEDIA = "application/json", "application/x-npy"  # what flowcore's encodings say before the type
MEDIA_TYPES = (JSON_MEDIA, NPY_MEDIA)


class Sample:
    """One decoded sample as an operator's handler sees it.

    ``data`` is the validated payload (a dict; a read-only numpy array for a
    Tensor), ``payload`` the raw bytes,
    ``time_ns`` the event time, ``key`` the Zenoh key it arrived on, ``port`` the
    operator's input port.
    """

    __slots__ = ("key", "port", "time_ns", "data", "payload")

    def __init__(self, key: str, port: str, time_ns: int, data: dict, payload: bytes):
        self.key = key
        self.port = port
        self.time_ns = time_ns
        self.data = data
        self.payload = payload

    def __repr__(self) -> str:
        return f"Sample(key={self.key!r}, port={self.port!r}, time_ns={self.time_ns}, data={self.data!r:.80})"


def header_of(zsample) -> bytes | None:
    """The sample's 25-byte header, or None for a plain Zenoh client's sample: no attachment, or one that is not
    ours (any other length), which is then no header rather than a crash."""
    attachment = zsample.attachment
    if attachment is None:
        return None
    header = attachment.to_bytes()
    return header if len(header) == HEADER_SIZE else None


def zenoh_time_ns(zsample) -> int:
    """Event time of a sample without our header (a plain Zenoh client's): its Zenoh timestamp, else now."""
    stamp = zsample.timestamp
    if stamp is None:
        return time.time_ns()
    ntp = stamp.get_time_as_ntp64()
    return ntp.as_secs() * 1_000_000_000 + ntp.subsec_nanos()


def type_of_encoding(encoding: str) -> str | None:
    """The message type named in a Zenoh encoding string, or None if it is not ours."""
    media_type, _, type_name = encoding.partition(";")
    return type_name if media_type in MEDIA_TYPES and type_name else None
