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
_unpack = HEADER.unpack  # bound once, as HEADER_SIZE is
SEQ_MASK = (1 << 64) - 1  # a sequence number is a uint64
NEVER = -(1 << 63)
"""The least event time: the watermark of a producer that promises nothing, and of an input that has received nothing."""
JSON_MEDIA, NPY_MEDIA = "application/json", "application/x-npy"  # what flowcore's encodings say before the type
MEDIA_TYPES = (JSON_MEDIA, NPY_MEDIA)


class Sample:
    """One decoded sample as an operator's handler sees it.

    ``data`` is the validated payload (a dict; a read-only numpy array for a
    Tensor), ``payload`` the raw bytes,
    ``time_ns`` the event time, ``key`` the Zenoh key it arrived on, ``port`` the
    operator's input port.
    """

    # Inputs.stream makes a Sample without this __init__ and sets each slot itself: a new field goes there too
    __slots__ = ("key", "port", "time_ns", "data", "payload")

    def __init__(self, key: str, port: str, time_ns: int, data: dict, payload: bytes):
        self.key = key
        self.port = port
        self.time_ns = time_ns
        self.data = data
        self.payload = payload

    def __repr__(self) -> str:
        return f"Sample(key={self.key!r}, port={self.port!r}, time_ns={self.time_ns}, data={self.data!r:.80})"


def header_of(zsample, next_seq: int = 0) -> bytes:
    """The 25-byte header a received Zenoh sample came with, or, for a plain Zenoh client's sample, the one it would
    have had.

    A plain client's sample has no attachment, or one that is not ours (any other length, which is then no header
    rather than a crash); it gets the header of a data sample at its Zenoh timestamp (:func:`zenoh_time_ns`), with
    ``next_seq`` as sequence number (the one a caller that follows the key expects next, so that it counts no loss)
    and a producer watermark of :data:`NEVER` (a plain client promises nothing about its next samples).

    Examples
    --------
    >>> import zenoh
    >>> from flowcore import bus
    >>> session = bus.open_session({"listen": {"endpoints": []}})  # meets no other session
    >>> samples = session.declare_subscriber("demo/wire", zenoh.handlers.FifoChannel(4))
    >>> session.put("demo/wire", b"{}", attachment=HEADER.pack(END, 5, 7, 5))
    >>> session.put("demo/wire", b"{}")
    >>> HEADER.unpack(header_of(samples.recv()))
    (2, 5, 7, 5)
    >>> kind, time_ns, seq, watermark = HEADER.unpack(header_of(samples.recv(), next_seq=8))
    >>> kind == DATA and time_ns > 0 and seq == 8 and watermark == NEVER
    True
    >>> session.close()
    """
    attachment = zsample.attachment
    if attachment is not None:
        header = attachment.to_bytes()
        if len(header) == HEADER_SIZE:
            return header
    return HEADER.pack(DATA, zenoh_time_ns(zsample), next_seq & SEQ_MASK, NEVER)  # after 2**64 - 1 comes 0


def received(zsample, next_seq: int) -> tuple[int, int, int, int]:
    """The header fields of a received Zenoh sample, decoded: what a subscriber needs to know besides the payload.

    Parameters
    ----------
    zsample : zenoh.Sample
        The sample as a subscription gives it.
    next_seq : int
        The sequence number a plain Zenoh client's sample gets (it has none): the one the caller expects next on
        its key, so that such samples count no loss.

    Returns
    -------
    tuple of int
        (kind, event time ns, sequence number, producer watermark); for a plain client's sample (data, its Zenoh
        timestamp or now, ``next_seq``, :data:`NEVER`), as :func:`header_of` makes it.
    """
    return _unpack(header_of(zsample, next_seq))


def samples_lost(last_seq: int, seq: int) -> int:
    """How many samples of one publisher were lost between the sequence number seen last and ``seq``, seen now:
    the numbers skipped (none for the next one, nor for one seen again, as after a producer that started anew).

    >>> samples_lost(4, 5), samples_lost(4, 8), samples_lost(4, 2)
    (0, 3, 0)
    """
    return seq - last_seq - 1 if seq > last_seq + 1 else 0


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
