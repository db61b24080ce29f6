"""The operator registry: a third-party distribution that registers a name flowcore's own operators have is
refused, naming both, and its other names resolve."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from conftest import load_text
from flowcore import pipeline, registry

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def third_party(tmp_path, monkeypatch):
    """A real distribution on sys.path, ``shadow 1.0``: its ``map`` clashes with flowcore's, its ``shadow_gain``
    does not."""
    site = tmp_path / "site"
    info = site / "shadow-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: shadow\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[flowcore.operators]\nmap = shadow_ops:Map\nshadow_gain = shadow_ops:Map\n")
    (site / "shadow_ops.py").write_text(
        textwrap.dedent("""\
        from operators.basic import MapOperator as _Map

        class Map(_Map):
            \"\"\"shadow's map.\"\"\"
        """)
    )
    monkeypatch.syspath_prepend(str(site))
    registry._entry_points.cache_clear()
    registry._load_entry_point.cache_clear()
    yield
    monkeypatch.undo()
    registry._entry_points.cache_clear()
    registry._load_entry_point.cache_clear()


PIPELINE = """
name: clash
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 3}}, outputs: {{out: x}}}}
  - {{name: gain, type: {type}, params: {{message: Scalar}}, inputs: {{in: x}}, outputs: {{out: y}}}}
  - {{name: sink, type: print, inputs: {{in: y}}}}
"""


def test_a_third_party_operator_named_like_a_built_in_is_refused_naming_both_distributions(tmp_path, third_party):
    with pytest.raises(pipeline.PipelineError) as refused:
        load_text(tmp_path, PIPELINE.format(type="map"))
    message = str(refused.value)
    assert "operator type 'map' is registered by 2 distributions" in message, message
    assert "flowcore 0.1.0 (operators.basic:MapOperator)" in message and "shadow 1.0 (shadow_ops:Map)" in message, (
        message
    )


def test_a_third_party_operator_of_a_name_of_its_own_resolves_beside_the_built_ins(tmp_path, third_party):
    loaded = load_text(tmp_path, PIPELINE.format(type="shadow_gain"))
    assert loaded.nodes[1].cls.__doc__ == "shadow's map."
    assert registry.resolve("generator").__module__ == "operators.basic"


def test_validating_the_shipped_pipelines_imports_no_torch_mujoco_pinocchio_or_numba():
    """`flow validate` resolves each operator's class for its ports and parameters only: the methods' libraries
    are imported where they run (setup), not to check a pipeline (before, checking these took seconds of imports).
    The sibling of test_cli's check that `flow operators` imports none."""
    heavy = ("torch", "mujoco", "pinocchio", "numba")
    code = (
        f"import glob, sys; from flowcore import cli; "
        f"status = cli.main(['validate', *sorted(glob.glob('pipelines/*.yaml'))]); "
        f"print('imported:', [m for m in {heavy!r} if m in sys.modules], file=sys.stderr); sys.exit(status)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    pipelines = sorted((ROOT / "pipelines").glob("*.yaml"))
    assert result.returncode == 0 and result.stdout.count(": ok (") == len(pipelines) > 5, result
    assert result.stderr.strip() == "imported: []", result.stderr
