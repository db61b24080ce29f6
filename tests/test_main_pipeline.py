"""The README's first command: a demo recording replayed onto a robot, leaving an MCAP recording and an .rrd."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from test_rerun import read_rrd

from flowcore import recording

ROOT = Path(__file__).resolve().parent.parent


def flow(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "flowcore.cli", *args], capture_output=True, text=True, timeout=120, cwd=ROOT, env=env
    )


def test_swivel_demo_records_and_shows_the_robot_following_the_human(tmp_path):
    mcap, rrd = tmp_path / "demo.mcap", tmp_path / "demo.rrd"
    result = flow("run", "pipelines/swivel_demo.yaml", "--record", str(mcap), "--rerun", "save", str(rrd))
    assert result.returncode == 0, result.stderr
    assert "0 lost" in result.stderr
    counts = {channel.key: channel.count for channel in recording.channels(mcap)}
    assert counts["swivel/train/joints"] == 2000 and counts["robot/command"] == 2000
    assert counts["robot/state"] == counts["robot/ee_pose"] > 1900  # 30 Hz of simulated time
    temporal, static = read_rrd(rrd)
    assert any(path.startswith("/robot/state/robot/") for path in temporal), "the robot is not drawn in 3-D"
    assert "/swivel/train/arm/points" in temporal and "/swivel/train/swivel_angle" in temporal
    assert len(temporal["/swivel/train/swivel_angle"]["sequence"]) == 2000

    converted = tmp_path / "again.rrd"
    view = flow("view", str(mcap), "-o", str(converted))
    assert view.returncode == 0, view.stderr
    again, _ = read_rrd(converted)
    assert set(again) == set(temporal), "flow view and the live sink disagree on what they show"


def test_flow_view_refuses_what_is_not_a_recording(tmp_path):
    bogus = tmp_path / "notes.mcap"
    bogus.write_text("not a recording")
    result = flow("view", str(bogus))
    assert result.returncode == 2 and "not an MCAP file" in result.stderr


def test_run_refuses_a_bad_rerun_destination():
    result = flow("run", "pipelines/hello.yaml", "--rerun", "teleport")
    assert result.returncode == 2 and "expected save [PATH] | spawn | serve | connect [URL]" in result.stderr


def test_spawn_without_a_display_is_refused_before_anything_starts():
    headless = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = flow("run", "pipelines/hello.yaml", "--rerun", "spawn", env=headless)
    assert result.returncode == 2
    assert "neither DISPLAY nor WAYLAND_DISPLAY is set; use save PATH" in result.stderr
    assert result.stderr.startswith("pipelines/hello.yaml: rerun spawn needs a display"), result.stderr  # once
    assert "hello/doubled @" not in result.stdout


def test_views_refused_at_the_start_leave_the_earlier_recording_as_it_was(tmp_path):
    """The README's few-second pipeline run again with views that cannot start (spawn on a machine without a display,
    connect where no viewer listens, the .rrd saved over the recording itself, a blueprint naming no key it has):
    each run is refused, exit 2, and the recording of the run before stays whole; the recorder is not started, so it
    writes no empty recording over it."""
    earlier, demo = tmp_path / "demo.mcap", "pipelines/swivel_demo.yaml"
    first = flow("run", demo, "--record", str(earlier), "--rerun", "save", str(tmp_path / "a.rrd"))
    assert first.returncode == 0, first.stderr
    kept = earlier.read_bytes()
    misfit = tmp_path / "misfit.yaml"
    misfit.write_text(misfits()["blueprint"][0])
    headless = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    for refused in (
        [demo, "--rerun", "spawn"],
        [demo, "--rerun", "connect", "rerun+http://127.0.0.1:1/proxy"],
        [demo, "--rerun", "save", earlier],
        [misfit],
    ):
        result = flow("run", *map(str, refused), "--record", str(earlier), env=headless)
        assert result.returncode == 2, result.stderr
        assert earlier.read_bytes() == kept, refused
        assert not any(line.startswith("recording ") for line in result.stderr.splitlines()), result.stderr
    assert sorted(path.name for path in tmp_path.iterdir()) == ["a.rrd", "demo.mcap", "misfit.yaml"]  # no partial


def misfits() -> dict[str, tuple[str, str]]:
    """pipelines/swivel_demo.yaml with views that fit no key they show, each with the refusal at its line (9)."""
    demo = (ROOT / "pipelines" / "swivel_demo.yaml").read_text()
    return {
        "blueprint": (
            demo.replace("rerun:\n", "rerun:\n  blueprint: {layout: {view: log, keys: [nobody/*]}}\n"),
            "rerun.blueprint: log view: keys ['nobody/*'] match none of the keys (robot/command, robot/ee_pose,",
        ),
        "trails": (
            demo.replace("rerun:\n", "rerun:\n  trails: [robot/state]\n"),
            "rerun.trails: key 'robot/state' carries JointState; a trail is the path of a Pose key (its Pose keys: "
            "robot/ee_pose)",
        ),
        "robots": (
            demo.replace("robot/state: kuka_lwr4", "robot/ee_pose: kuka_lwr4"),
            "rerun.robots: key 'robot/ee_pose' carries Pose; a robot is drawn from a JointState key",
        ),
    }


def test_flow_validate_refuses_views_that_fit_no_key_as_a_run_would(tmp_path):
    """README: '`flow validate` and `flow run` check everything before anything starts'; what a run's views refuse
    at their start (a layout's view, a robot, a trail that fits no key shown), flow validate refuses at its line."""
    for name, (text, said) in misfits().items():
        path = tmp_path / f"{name}.yaml"
        path.write_text(text)
        checked = flow("validate", str(path))
        assert checked.returncode == 2 and f"{path}:9: {said}" in checked.stderr, checked.stderr
