"""docs/operators.md as a third-party author follows it: every block runs, in order, as written.

The package is built from the page's blocks: the first Python block is ``mypackage/threshold.py``, the TOML block
its ``pyproject.toml``, the YAML block ``threshold.yaml`` beside it; the other Python block runs with the package
importable. Of the shell block, the ``flow`` lines run as written in the package's folder. The ``pip install``
lines run as ``--dry-run`` (flowcore's clone is the one this test runs in, and the shared virtual environment is
not the test's to change), and the package is then installed with the same pip into a folder of its own on
PYTHONPATH, as ``pip install --no-deps .`` would install it into a virtual environment.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

from packaging.requirements import Requirement

from conftest import pip_install

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "operators.md"


def blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", PAGE.read_text(), re.S)


def test_every_block_of_the_page_is_one_the_tests_run():
    languages = re.findall(r"```(\w*)\n.*?```", PAGE.read_text(), re.S)
    assert sorted(languages) == ["bash", "python", "python", "toml", "yaml"], languages


def test_the_operator_authors_page_runs_as_written(tmp_path, monkeypatch):
    package = tmp_path / "mypackage-src"
    (package / "mypackage").mkdir(parents=True)
    module, testing = blocks("python")
    (package / "mypackage" / "__init__.py").write_text("")
    (package / "mypackage" / "threshold.py").write_text(module)
    (package / "pyproject.toml").write_text(blocks("toml")[0])
    (package / "threshold.yaml").write_text(blocks("yaml")[0])

    monkeypatch.syspath_prepend(str(package))  # the test block, as the package's own tests would run
    exec(compile(testing, "docs/operators.md", "exec"), {})

    project = tomllib.loads(blocks("toml")[0])["project"]
    requirement = Requirement(project["dependencies"][0])
    assert requirement.name == "flowcore" and requirement.url.startswith("git+https://")
    assert set(project["entry-points"]["flowcore.operators"]) == {"threshold", "steps"}

    site = tmp_path / "site"
    env = {**os.environ, "PYTHONPATH": str(site)}
    outputs = []
    for line in blocks("bash")[0].splitlines():
        command = line.partition("#")[0].split()
        if command[:2] == ["pip", "install"]:
            where = [str(ROOT) if word == "/path/to/flowcore" else word for word in command[2:]]
            result = subprocess.run(
                [sys.executable, "-m", "pip", "install", "--dry-run", "--no-build-isolation", "--no-deps", *where],
                cwd=package,
                capture_output=True,
                text=True,
                timeout=300,
            )
            assert result.returncode == 0, (line, result.stderr)
            if where[-1] == ".":
                pip_install(package, site)
        else:
            assert command[0] == "flow", line
            result = subprocess.run(
                [sys.executable, "-m", "flowcore.cli", *command[1:]],
                cwd=package,
                env=env,
                capture_output=True,
                text=True,
                timeout=120,
            )
            assert result.returncode == 0, (line, result.stderr)
            outputs.append(result)
    described, ran = outputs
    assert (
        "threshold: mypackage.threshold.ThresholdOperator" in described.stdout
        and "level: float, default 0.5" in described.stdout
        and "inputs:  in (Scalar)" in described.stdout
    )
    assert ran.stdout.splitlines() == ['docs_threshold/crossings @ 1.500 s: {"kind":"threshold","text":"> 2.5"}']
    detect = next(line.split() for line in ran.stderr.splitlines() if line.startswith("detect "))
    assert detect[2:4] == ["6", "1"] and "crossings=1" in detect, ran.stderr
