"""The hand-off between operators of one process: an input takes a key that an operator of its own process
publishes straight from that operator, as ROS 2's intra-process communication does."""

from __future__ import annotations

import queue
from collections import deque

import zenoh


class Handoff:
    """An input's channel from an operator of the same process: the producer hands over each sample's header and
    payload, the very bytes it publishes on Zenoh, without their trip through Zenoh's routing and its channel.

    A thread blocked on an empty handoff waits on a SimpleQueue, which the producer rings only when it waits, and no
    payload is copied into Zenoh's buffers and out again (docs/performance.md, "In one process"). ``size`` bounds a
    drop_oldest input (the oldest go, and the gap in sequence numbers counts them); a block input's producer keeps
    within its queue by credit, as it would across processes. It stands in for a Zenoh channel, down to its end:
    closed when the run stops, its ``recv`` raises ZError as a closed subscriber's does, so the operator ends the
    same way (its ``on_end`` runs) whatever feeds it.
    """

    __slots__ = ("_samples", "_bell", "_waiting", "_closed")

    def __init__(self, size: int | None = None):
        self._samples: deque = deque(maxlen=size)
        self._bell: queue.SimpleQueue = queue.SimpleQueue()
        self._waiting = self._closed = False

    def put(self, header: bytes, payload: bytes) -> None:
        """Hand over one sample (the producer's thread, under its emit lock)."""
        self._samples.append((header, payload))
        if self._waiting:
            self._waiting = False
            self._bell.put(None)

    def try_recv(self) -> tuple[bytes, bytes] | None:
        return self._samples.popleft() if self._samples else None

    def recv(self) -> tuple[bytes, bytes]:
        """The next sample, waiting for it; ZError once the run has stopped. Says it waits before it looks a last
        time, so a sample handed over in between rings the bell (a ring for a sample taken anyway only makes one
        wait return at once)."""
        while not self._samples:
            if self._closed:
                raise zenoh.ZError("the run stopped")
            self._waiting = True
            if self._samples:
                self._waiting = False
                break
            self._bell.get()
        return self._samples.popleft()

    def close(self) -> None:
        self._closed = True
        self._bell.put(None)
