"""A benchmark's seeds as Ray tasks, two at a time on two cores, or one after another (``--sequential``): the same
function of the seed either way, so the same numbers.

Each seed's call runs with torch on one thread in both ways (torch's sums over two threads may differ in the last
bit from one thread's); numpy's BLAS has one thread in a Ray worker (its environment) and, in this process, the
pool numpy started with: ``OPENBLAS_NUM_THREADS=1 python -m benchmarks...`` gives both ways one. What the calls
return comes back in the order of the seeds. ``--compare-sequential`` runs the seeds both ways in one run, says
whether every number the benchmark compares (:func:`numbers`) is the same, and prints both wall times, their
ratio, and each seed's CPU seconds both ways: these too depend on what runs beside the seed (two seeds side by side
on two cores each cost more than one alone), so they are not free of the machine's load.

    results = seeds.map_seeds(one_seed, range(4), sequential=args.sequential)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from flowcore import sweeps

ROOT = Path(__file__).resolve().parent.parent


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


def _call(function: Callable, seed: int, args: tuple, cpu: bool = False) -> Any:
    """``function(seed, *args)`` on one thread; with ``cpu``, (its result, the CPU seconds its process spent on it)."""
    with one_thread():
        start = time.process_time()
        result = function(seed, *args)
        return (result, time.process_time() - start) if cpu else result


def map_seeds(function: Callable, seeds: Iterable[int], *args, sequential: bool = False, cpu: bool = False) -> list:
    """``[function(seed, *args) for seed in seeds]``, as Ray tasks (one CPU each, no retries; Ray started on this
    machine at the first call unless it runs already, until the process exits) unless ``sequential``; with ``cpu``,
    each as (result, CPU seconds)."""
    seeds = list(seeds)
    if sequential:
        return [_call(function, seed, args, cpu) for seed in seeds]
    try:
        import ray
    except ImportError:
        raise SystemExit('the seeds run as Ray tasks: pip install -e ".[cluster]", or give --sequential') from None
    if not ray.is_initialized():  # once for the benchmark's process: Ray stops when it exits
        ray.init(
            include_dashboard=False,
            _system_config=sweeps.WORKERS,
            runtime_env={
                "env_vars": {
                    "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
                    "OPENBLAS_NUM_THREADS": "1",
                    "OMP_NUM_THREADS": "1",
                    "MKL_NUM_THREADS": "1",
                }
            },
        )
    task = ray.remote(num_cpus=1, max_retries=0)(_call)
    return ray.get([task.remote(function, seed, args, cpu) for seed in seeds])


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
    start = time.perf_counter()
    parallel = map_seeds(function, seeds, *args, cpu=True)
    through_ray = time.perf_counter() - start
    start = time.perf_counter()
    one_by_one = map_seeds(function, seeds, *args, sequential=True, cpu=True)
    sequential = time.perf_counter() - start
    same = all(identical(numbers(a), numbers(b)) for (a, _), (b, _) in zip(parallel, one_by_one))
    print(
        f"seeds {seeds[0]}..{seeds[-1]}: through Ray {through_ray:.1f} s (Ray's start included), one after another "
        f"{sequential:.1f} s: {sequential / through_ray:.2f}x; the numbers {'identical' if same else 'DIFFER'}; "
        f"CPU s a seed, through Ray {', '.join(f'{cpu:.1f}' for _, cpu in parallel)}, one after another "
        f"{', '.join(f'{cpu:.1f}' for _, cpu in one_by_one)}",
        flush=True,
    )
    return [result for result, _ in parallel]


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
