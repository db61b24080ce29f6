"""A pipeline run timed for a benchmark: the shared part of the benchmarks that time a whole run."""

from __future__ import annotations

import time

from flowcore import pipeline
from flowcore.runtime import Runtime


def timed_run(pipe: pipeline.Pipeline) -> tuple[float, Runtime]:
    """The wall time (s) of ``pipe``'s ``run()`` (its start included, its Zenoh session and operators made before),
    and its runtime; RuntimeError, with the faults, if the run fails."""
    runtime = Runtime(pipe, log=lambda line: None)
    start = time.perf_counter()
    if runtime.run() != 0:
        raise RuntimeError(f"the benchmark pipeline failed: {runtime.faults}")
    return time.perf_counter() - start, runtime
