"""benchmarks.seeds: a benchmark's seeds as Ray tasks, in a fresh process of its own (it starts its own Ray)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("ray")

ROOT = Path(__file__).resolve().parent.parent

SCRIPT = """
import argparse, json, os, sys, time
import ray
from benchmarks import seeds

def probe(seed):
    time.sleep(0.3)
    return {"seed": seed, "env": {name: os.environ.get(name) for name in seeds.ONE_THREAD}}

names = [*seeds.ONE_THREAD, "PYTHONPATH"]
before = {name: os.environ.get(name) for name in names}
results = seeds.map_seeds(probe, range(2))
logs = os.path.join(ray.init(ignore_reinit_error=True).address_info["session_dir"], "logs")
started = [name for name in os.listdir(logs) if name.startswith("worker-") and name.endswith(".out")]
print(json.dumps({"results": results, "cpus": ray.cluster_resources()["CPU"], "workers": len(started),
                  "environment_kept": {name: os.environ.get(name) for name in names} == before}))
compare = argparse.Namespace(compare_sequential=True, sequential=False)
seeds.run_seeds(probe, range(2), options=compare, numbers=lambda result: result["seed"])
"""


def test_the_workers_run_on_this_machine_on_one_thread_and_none_is_started_twice(tmp_path):
    environment = {**os.environ, "PYTHONPATH": str(ROOT)}  # the driver's own; the workers get it from map_seeds
    environment["RAY_ADDRESS"] = "127.0.0.1:9"  # no cluster there: the seeds start a Ray of this machine all the same
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT], cwd=tmp_path, env=environment, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-3000:]
    first, compared = done.stdout.splitlines()[-2:]
    seen = json.loads(first)
    assert [result["seed"] for result in seen["results"]] == [0, 1]
    for result in seen["results"]:  # BLAS and OpenMP on one thread in the workers
        assert result["env"] == {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    assert seen["environment_kept"], "map_seeds left its variables in the driver's environment"
    # Ray starts a worker for each CPU before any task; given as a job's runtime_env, the environment would make it
    # start one again for each task
    assert seen["workers"] <= seen["cpus"], seen
    assert "the numbers identical" in compared, compared
    walls = re.search(r"wall s a seed, through Ray ([\d.]+), ([\d.]+), one after another ([\d.]+), ([\d.]+)", compared)
    assert walls and all(float(wall) >= 0.3 for wall in walls.groups()), compared
    offsets = re.search(r"the first seed began ([\d.]+) s after the start .* the last ended ([\d.]+) s", compared)
    assert offsets, compared
