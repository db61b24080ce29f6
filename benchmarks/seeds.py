"""A benchmark's seeds as Ray tasks, two at a time on two cores, or one after another (``--sequential``): the same
function of the seed either way, so the same numbers.

Each seed's call runs with torch on one thread in both ways (torch's sums over two threads may differ in the last
bit from one thread's); numpy's BLAS has one thread in a Ray worker (:data:`ONE_THREAD`, its environment) and, in
this process, the pool numpy started with: ``OPENBLAS_NUM_THREADS=1 python -m benchmarks...`` gives both ways one.
The workers get that environment as Ray's own processes do, from this process while Ray starts, not as a job's
``runtime_env``: Ray starts a worker for each CPU before any task, without a job's environment, and for a job that
has one it would start each worker again. What the calls return comes back in the order of the seeds.
``--compare-sequential`` runs the seeds both ways in one run, says whether every number the benchmark compares
(:func:`numbers`) is the same, and prints both wall times, their ratio, each seed's CPU and wall seconds both ways,
and how long the Ray way took before its first seed began (Ray's start, its workers', their imports) and after its
last ended. A seed's CPU seconds too depend on what runs beside it (two seeds side by side on two cores each cost
more than one alone), so they are not free of the machine's load.

    results = seeds.map_seeds(one_seed, range(4), sequential=args.sequential)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterable, NamedTuple

import numpy as np

from flowcore import sweeps

ROOT = Path(__file__).resolve().parent.parent
ONE_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""The Ray workers' BLAS and OpenMP on one thread each (read when a library loads, so too late for this process)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--sequential`` and ``--compare-sequential``, for a benchmark's command line."""
    ways = parser.add_mutually_exclusive_group()
    ways.add_argument(
        "--sequential",
        action="store_true",
        help="the seeds one after another in this process, in place of Ray tasks (the same numbers)",
    )
    ways.add_argument(
        "--compare-sequential",
        action="store_true",
        help="the seeds through Ray and one after "
        "another, in one run: whether the numbers are the same, and both wall times",
    )


@contextmanager
def one_thread():
    """torch, where it is loaded, on one thread within the block (a Ray task's BLAS has one: its environment)."""
    torch = sys.modules.get("torch")
    threads = torch.get_num_threads() if torch else None
    if torch:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        if torch:
            torch.set_num_threads(threads)


@contextmanager
def environment(variables: dict[str, str]):
    """``os.environ`` with ``variables`` set within the block, and as it was after it."""
    before = {name: os.environ.get(name) for name in variables}
    os.environ.update(variables)
    try:
        yield
    finally:
        for name, value in before.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


class Timed(NamedTuple):
    """A seed's result, the CPU seconds its process spent on it, and when it began and ended (``time.time()``)."""

    result: Any
    cpu_s: float
    began: float
    ended: float


def _call(function: Callable, seed: int, args: tuple, timed: bool = False) -> Any:
    """``function(seed, *args)`` on one thread; with ``timed``, as :class:`Timed`."""
    with one_thread():
        began, start = time.time(), time.process_time()
        result = function(seed, *args)
        return Timed(result, time.process_time() - start, began, time.time()) if timed else result


def map_seeds(function: Callable, seeds: Iterable[int], *args, sequential: bool = False, timed: bool = False) -> list:
    """``[function(seed, *args) for seed in seeds]``, as Ray tasks (one CPU each, no retries; Ray started on this
    machine at the first call unless it runs already, until the process exits, even where ``RAY_ADDRESS`` names a
    cluster; its workers with :data:`ONE_THREAD` and this repository on their path) unless ``sequential``; with
    ``timed``, each as :class:`Timed`."""
    seeds = list(seeds)
    if sequential:
        return [_call(function, seed, args, timed) for seed in seeds]
    try:
        import ray
    except ImportError:
        raise SystemExit('the seeds run as Ray tasks: pip install -e ".[cluster]", or give --sequential') from None
    if not ray.is_initialized():  # once for the benchmark's process: Ray stops when it exits
        path = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
        # Ray's processes, the workers among them, inherit the environment: a Ray of this machine, whatever
        # RAY_ADDRESS names
        with environment({"PYTHONPATH": path, **ONE_THREAD}):
            ray.init(address="local", include_dashboard=False, _system_config=sweeps.WORKERS)
    task = ray.remote(num_cpus=1, max_retries=0)(_call)
    return ray.get([task.remote(function, seed, args, timed) for seed in seeds])


def run_seeds(
    function: Callable,
    seeds: Iterable[int],
    *args,
    options: argparse.Namespace | None,
    numbers: Callable[[Any], Any] = lambda result: result,
) -> list:
    """:func:`map_seeds` as the benchmark's options (:func:`add_arguments`; None: through Ray) ask; with
    ``--compare-sequential`` both ways, timed, their ``numbers(result)`` compared (the Ray run's results are
    returned)."""
    if options is None or not options.compare_sequential:
        return map_seeds(function, seeds, *args, sequential=bool(options and options.sequential))
    seeds = list(seeds)
    began = time.time()
    parallel = map_seeds(function, seeds, *args, timed=True)
    ended = time.time()
    one_by_one = map_seeds(function, seeds, *args, sequential=True, timed=True)
    through_ray, sequential = ended - began, time.time() - ended
    same = all(identical(numbers(a.result), numbers(b.result)) for a, b in zip(parallel, one_by_one))

    def each(runs: list[Timed], seconds: Callable[[Timed], float]) -> str:
        return ", ".join(f"{seconds(run):.1f}" for run in runs)

    print(
        f"seeds {seeds[0]}..{seeds[-1]}: through Ray {through_ray:.1f} s (Ray's start included), one after another "
        f"{sequential:.1f} s: {sequential / through_ray:.2f}x; the numbers {'identical' if same else 'DIFFER'}; "
        f"CPU s a seed, through Ray {each(parallel, lambda run: run.cpu_s)}, one after another "
        f"{each(one_by_one, lambda run: run.cpu_s)}; wall s a seed, through Ray "
        f"{each(parallel, lambda run: run.ended - run.began)}, one after another "
        f"{each(one_by_one, lambda run: run.ended - run.began)}; through Ray the first seed began "
        f"{min(run.began for run in parallel) - began:.1f} s after the start (Ray's, its workers', their imports), "
        f"the last ended {ended - max(run.ended for run in parallel):.1f} s before the end",
        flush=True,
    )
    return [run.result for run in parallel]


def identical(a: Any, b: Any) -> bool:
    """Whether two results hold the same numbers, bit for bit: dicts, lists and tuples item by item, arrays and
    tensors element by element (NaN equal to NaN), anything else by ``==``.

    >>> identical({"rmse": [0.1, float("nan")]}, {"rmse": [0.1, float("nan")]}), identical((1, "a"), [1, "a"])
    (True, True)
    >>> identical({"a": np.arange(3.0)}, {"a": np.arange(3.0) + 1e-9})
    False
    """
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(identical(a[key], b[key]) for key in a)
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and all(map(identical, a, b))
    if hasattr(a, "detach"):  # a torch tensor
        a, b = a.detach().numpy(), b.detach().numpy()
    if isinstance(a, (np.ndarray, float, np.floating)):
        return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
    return a == b
