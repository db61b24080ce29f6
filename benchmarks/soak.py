"""Soak: a pipeline across groups for minutes at its full rate, and a group killed and started anew many times.

Stream: ``gen`` (group sensors, a 7-value Vector at rate max) -> ``learner`` (group compute, a map) -> ``sink``
(group main, a print that prints almost nothing) under ``flow run --spawn-groups``, with block queues. A
calibration run of ``--calibrate`` samples measures the rate, and the generator's count is set so the stream lasts
about ``--minutes``. Every ``--every`` s the resident memory of each process of the run (the supervisor and its
groups) is sampled; for each, the slope of a least-squares line through its samples after the first tenth of the run
(start-up), MB/min. Loss: what ``gen`` sent minus what ``learner`` took, and minus what ``sink`` took, from the run's
summary (none under block).

Restarts: the same groups live (gen paced at 1 kHz on the wall clock), compute with ``on_failure: restart``; its
process is killed (kill -9) ``--restarts`` times, each time once it has started anew and its operator took samples
again. Processes, threads and resident memory of the run's processes, before the first kill and after the last
restart, once each has settled for ``--settle`` s: a leak per reconnection shows in the groups that stayed (sensors,
main) and the supervisor.

    python -m benchmarks.soak [--minutes 10] [--restarts 50] [--every 2] [--series rss.csv]
"""

from __future__ import annotations

import argparse
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil

from flowcore import bus, files

FLOW = [sys.executable, "-m", "flowcore.cli"]
MB = 1 << 20
SERIES = files.Kind("memory series (soak's CSV)", b"process,seconds,rss_bytes\n", False, ".csv")
"""What ``--series`` writes: it replaces an earlier series, and no other file (:mod:`flowcore.files`)."""


def pipeline_text(count: int, live: bool, restarts: int = 0, namespace: str = "soak") -> str:
    pace = ", rate_hz: 1000, realtime: true" if live else ""
    groups = f"groups: {{compute: {{on_failure: restart, max_restarts: {restarts}}}}}" if restarts else ""
    return f"""
name: soak
namespace: {namespace}
{groups}
operators:
  - {{name: gen, type: generator, group: sensors, params: {{message: Vector, channels: 7, count: {count}{pace}}}, outputs: {{out: x}}}}
  - {{name: learner, type: map, group: compute, params: {{gain: 2.0}}, inputs: {{in: x}}, outputs: {{out: y}}}}
  - {{name: sink, type: print, group: main, params: {{every: 1000000000}}, inputs: {{in: y}}}}
"""


class Run:
    """``flow run --spawn-groups`` of a pipeline text, its stderr lines read as they come."""

    def __init__(self, folder: Path, text: str):
        path = folder / f"soak{time.monotonic_ns()}.yaml"
        path.write_text(text)
        self.started = time.monotonic()
        self.process = subprocess.Popen(
            [*FLOW, "run", str(path), "--spawn-groups"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
        )
        self.lines: list[str] = []
        self.reader = threading.Thread(
            target=lambda: self.lines.extend(line.rstrip("\n") for line in self.process.stderr), daemon=True
        )
        self.reader.start()

    def processes(self) -> dict[str, psutil.Process]:
        """The supervisor and its groups' processes, by name (group names from their command lines)."""
        found = {"supervisor": psutil.Process(self.process.pid)}
        for child in found["supervisor"].children(recursive=True):
            try:
                command = child.cmdline()
            except psutil.Error:
                continue
            name = command[command.index("--group") + 1] if "--group" in command else f"pid {child.pid}"
            found[name] = child
        return found

    def wait_line(self, pattern: str, after: int = 0, timeout: float = 120) -> tuple[int, str]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for index in range(after, len(self.lines)):
                if re.search(pattern, self.lines[index]):
                    return index, self.lines[index]
            time.sleep(0.02)
        raise SystemExit(f"no line matched {pattern!r}; stderr so far:\n" + "\n".join(self.lines[-30:]))

    def finish(self, timeout: float) -> str:
        self.process.wait(timeout)
        self.reader.join(10)
        return "\n".join(self.lines)


def summary_counts(err: str) -> dict[str, tuple[int, int, int]]:
    """Operator -> (in, out, dropped) from a run's summary table."""
    counts = {}
    for line in err.splitlines():
        if match := re.match(r"^(gen|learner|sink) +\S+ +(\d+) +(\d+) +(\d+)", line):
            counts[match.group(1)] = tuple(int(match.group(n)) for n in (2, 3, 4))
    return counts


def timed_run(folder: Path, samples: int) -> float:
    """Seconds a run of ``samples`` through the three groups takes, start-up included."""
    run = Run(folder, pipeline_text(samples, live=False))
    err = run.finish(600)
    if run.process.returncode != 0:
        raise SystemExit(err)
    return time.monotonic() - run.started


def rate(folder: Path, samples: int) -> float:
    """Samples a second through the three groups: a run of ``samples`` less one of a thousand (the start-up)."""
    return (samples - 1000) / max(timed_run(folder, samples) - timed_run(folder, 1000), 1e-3)


def slope_mb_per_min(times: list[float], rss: list[int]) -> float:
    return float(np.polyfit(np.asarray(times) / 60, np.asarray(rss) / MB, 1)[0])


def stream(folder: Path, minutes: float, every_s: float, calibrate: int, series: Path | None) -> None:
    per_s = rate(folder, calibrate)
    count = int(per_s * minutes * 60)
    print(f"stream: calibrated at {per_s:,.0f} samples/s; {count:,} samples for about {minutes} min")
    run = Run(folder, pipeline_text(count, live=False))
    samples: dict[str, list[tuple[float, int]]] = {}
    while run.process.poll() is None:
        for name, process in run.processes().items():
            try:
                samples.setdefault(name, []).append((time.monotonic() - run.started, process.memory_info().rss))
            except psutil.Error:
                pass
        time.sleep(every_s)
    err = run.finish(60)
    took_s = time.monotonic() - run.started
    counts = summary_counts(err)
    if run.process.returncode != 0 or len(counts) != 3:
        raise SystemExit(err)
    print(
        f"stream: ran {took_s / 60:.1f} min, {counts['gen'][1] / took_s:,.0f} samples/s, exit {run.process.returncode}"
    )
    print(
        "| process | samples | RSS at a tenth, MB | at half, MB | last, MB | slope after the first tenth, MB/min "
        "| over the second half |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, taken in samples.items():
        tenth, half = ([(at, rss) for at, rss in taken if at >= took_s * part] for part in (0.1, 0.5))
        if len(half) >= 3:
            print(
                f"| {name} | {len(taken)} | {tenth[0][1] / MB:.1f} | {half[0][1] / MB:.1f} | {taken[-1][1] / MB:.1f} "
                f"| {slope_mb_per_min(*zip(*tenth)):+.3f} | {slope_mb_per_min(*zip(*half)):+.3f} |"
            )
    if series:
        with files.Output(series, SERIES) as out:
            out.file.write(
                SERIES.magic
                + "".join(f"{name},{at:.1f},{rss}\n" for name, taken in samples.items() for at, rss in taken).encode()
            )
    sent, took, sank = counts["gen"][1], counts["learner"][0], counts["sink"][0]
    print(
        f"loss under block: gen sent {sent:,}, learner took {took:,} (lost {sent - took}), sink took {sank:,} "
        f"(lost {sent - sank}); dropped: {', '.join(f'{name} {c[2]}' for name, c in counts.items())}"
    )


def footprint(run: Run) -> dict[str, tuple[int, int]]:
    """(threads, resident bytes) of each process of the run."""
    found = {}
    for name, process in run.processes().items():
        try:
            found[name] = (process.num_threads(), process.memory_info().rss)
        except psutil.Error:
            pass
    return found


class Flowing:
    """A plain subscriber's count of the samples on a key: whether a stream flows."""

    def __init__(self, key: str):
        self.session = bus.open_session()
        self.count = 0
        self.subscriber = self.session.declare_subscriber(key, self._take)

    def _take(self, sample) -> None:
        self.count += 1

    def more_than(self, count: int, timeout: float = 120) -> None:
        deadline = time.monotonic() + timeout
        while self.count <= count:
            if time.monotonic() > deadline:
                raise SystemExit("the stream stopped flowing")
            time.sleep(0.01)


def restarts(folder: Path, times: int, settle_s: float) -> None:
    namespace = f"soak{time.monotonic_ns() % 10**9}"
    flowing = Flowing(f"{namespace}/y")
    run = Run(folder, pipeline_text(10**9, live=True, restarts=times, namespace=namespace))
    flowing.more_than(0)  # every group has started: the learner's output reaches the sink's key
    index, line = run.wait_line(r"^group compute: started, pid \d+")
    time.sleep(settle_s)
    before = footprint(run)
    began = time.monotonic()
    for restart in range(1, times + 1):
        pid = int(line.split("pid ")[1].split()[0])
        psutil.Process(pid).kill()
        index, line = run.wait_line(rf"^group compute: started, pid \d+ \(restart {restart} of {times}\)", index + 1)
        flowing.more_than(flowing.count)  # back: it took samples again
        if restart % 10 == 0 or restart == times:
            print(
                f"after restart {restart}: "
                + ", ".join(
                    f"{name} {threads} threads {rss / MB:.1f} MB"
                    for name, (threads, rss) in sorted(footprint(run).items())
                ),
                flush=True,
            )
    took_s = time.monotonic() - began
    time.sleep(settle_s)
    after = footprint(run)
    zombies = sum(
        1
        for child in psutil.Process(run.process.pid).children(recursive=True)
        if child.status() == psutil.STATUS_ZOMBIE
    )
    run.process.send_signal(signal.SIGINT)
    err = run.finish(60)
    flowing.session.close()
    missed = sum(int(n) for n in re.findall(r"'learner/in' missed at most (\d+) samples", err))
    print(
        f"restarts: {times} kill -9 of group compute in {took_s:.0f} s; run exit {run.process.returncode} "
        f"(130: stopped by Ctrl-C, as asked); learner/in missed at most {missed:,} samples in all; zombies {zombies}"
    )
    print(f"processes: {len(before)} before, {len(after)} after")
    print("| process | threads before | threads after | RSS before, MB | RSS after, MB |")
    print("|---|---|---|---|---|")
    for name in sorted(set(before) | set(after)):
        threads_before, rss_before = before.get(name, (0, 0))
        threads_after, rss_after = after.get(name, (0, 0))
        print(f"| {name} | {threads_before} | {threads_after} | {rss_before / MB:.1f} | {rss_after / MB:.1f} |")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="how long the stream runs (default 10)")
    parser.add_argument("--restarts", type=int, default=50, help="how many times compute is killed (default 50)")
    parser.add_argument("--every", type=float, default=2.0, help="seconds between memory samples (default 2)")
    parser.add_argument("--calibrate", type=int, default=200_000, help="samples of the calibration run")
    parser.add_argument("--settle", type=float, default=5.0, help="seconds each footprint waits to settle")
    parser.add_argument("--series", type=Path, help="a CSV file for every memory sample of the stream")
    parser.add_argument("--skip", choices=["stream", "restarts"], help="leave one part out")
    args = parser.parse_args(argv)
    if args.series:
        try:  # refused before minutes of soak, not after them
            files.check(args.series, SERIES, what="--series")
        except files.WriteRefused as error:
            parser.error(str(error))
    with tempfile.TemporaryDirectory() as folder:
        if args.skip != "stream":
            stream(Path(folder), args.minutes, args.every, args.calibrate, args.series)
        if args.skip != "restarts":
            restarts(Path(folder), args.restarts, args.settle)


if __name__ == "__main__":
    main()
