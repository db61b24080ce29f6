"""MCAP file I/O of flowcore.recording next to the bare mcap library, in one run, for 7-joint JointState samples.

Writing: RecordingWriter.write (channel lookup, sequence numbers, flush check) vs Writer.add_message.
Reading: flowcore.recording.read (key filter, payload as RecordedMessage) vs SeekingReader.iter_messages, both in
log-time order. Each side runs ROUNDS times, alternating, and the best round counts.

    python -m benchmarks.recording_io [samples]
"""

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import Writer

from flowcore import messages
from flowcore.recording import RecordingWriter, read

ROUNDS = 3
KEYS = ("arm/state", "arm/command")  # two interleaved channels, as a recorder usually sees


def payload() -> bytes:
    return messages.encode({"position": np.random.default_rng(0).random(7)})


def bare_write(path: Path, count: int, data: bytes) -> float:
    start = time.perf_counter()
    with open(path, "wb") as file:
        writer = Writer(file)
        writer.start()
        schema = writer.register_schema("JointState", *messages.get("JointState").mcap_schema())
        channel_ids = [writer.register_channel("/" + key, "json", schema) for key in KEYS]
        for i in range(count):
            writer.add_message(channel_ids[i & 1], i, data, i, i >> 1)
        writer.finish()
    return count / (time.perf_counter() - start)


def flowcore_write(path: Path, count: int, data: bytes) -> float:
    start = time.perf_counter()
    with RecordingWriter(path) as recording:
        for i in range(count):
            recording.write(KEYS[i & 1], "JointState", data, i)
    return count / (time.perf_counter() - start)


def bare_read(path: Path, count: int) -> float:
    start = time.perf_counter()
    with open(path, "rb") as file:
        seen = sum(1 for _ in make_reader(file).iter_messages(log_time_order=True))
    assert seen == count
    return count / (time.perf_counter() - start)


def flowcore_read(path: Path, count: int) -> float:
    start = time.perf_counter()
    seen = sum(1 for _ in read(path, keys=["arm/**"]))
    assert seen == count
    return count / (time.perf_counter() - start)


def main(count: int) -> None:
    data = payload()
    with tempfile.TemporaryDirectory() as folder:
        bare_path, ours_path = Path(folder) / "bare.mcap", Path(folder) / "ours.mcap"
        rates = {name: [] for name in ("bare write", "flowcore write", "bare read", "flowcore read")}
        for _ in range(ROUNDS):
            rates["bare write"].append(bare_write(bare_path, count, data))
            rates["flowcore write"].append(flowcore_write(ours_path, count, data))
            rates["bare read"].append(bare_read(bare_path, count))
            rates["flowcore read"].append(flowcore_read(ours_path, count))
    best = {name: max(values) for name, values in rates.items()}
    print(f"{count} JointState samples of {len(data)} bytes, best of {ROUNDS} rounds")
    for name, rate in best.items():
        print(f"  {name:15s} {rate / 1e3:7.1f} k msgs/s")
    print(f"  write ratio flowcore/bare {best['flowcore write'] / best['bare write']:.2f}")
    print(f"  read ratio  flowcore/bare {best['flowcore read'] / best['bare read']:.2f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 200_000)
