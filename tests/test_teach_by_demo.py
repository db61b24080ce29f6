"""pipelines/teach_by_demo.yaml on the first demonstrations of the teaching recording: the same recording twice,
a learned trajectory like the demonstrations, and a Baxter arm that executes it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import orjson
import yaml

from conftest import load_text, run
from flowcore.recording import read

PIPELINE = Path(__file__).resolve().parent.parent / "pipelines" / "teach_by_demo.yaml"
JOINTS = ["shoulder_pitch", "shoulder_yaw", "shoulder_roll", "elbow_pitch", "elbow_roll"]


def shortened(namespace: str, out: Path, end_s: float = 36.0) -> str:
    """The shipped pipeline on the recording's first ``end_s`` seconds, recorded to ``out``, without Rerun."""
    spec = yaml.safe_load(PIPELINE.read_text())
    spec.update(namespace=namespace, record={"path": str(out)})
    del spec["rerun"]
    replay = next(operator for operator in spec["operators"] if operator["type"] == "replay")
    replay["params"]["end_s"] = end_s
    return yaml.safe_dump(spec, sort_keys=False)


def recorded(tmp_path, namespace: str, attempt: int) -> dict[str, list]:
    out = tmp_path / f"run{attempt}.mcap"
    code, _, runtime = run(load_text(tmp_path, shortened(f"{namespace}x{attempt}", out), f"p{attempt}.yaml"))
    assert code == 0, runtime.faults
    channels: dict[str, list] = {}
    for message in read(out):
        channels.setdefault(message.key.split("/", 1)[1], []).append((orjson.loads(message.payload), message.time_ns))
    return channels


def positions(channel: list) -> np.ndarray:
    return np.array([data["position"] for data, _ in channel])


def test_the_pipeline_learns_the_demonstrated_trajectory_and_the_arm_executes_it(tmp_path, namespace):
    first, second = (recorded(tmp_path, namespace, attempt) for attempt in (0, 1))
    assert first == second
    events = [data for data, _ in first["aligned/demonstrations"]]
    assert len(events) == 6  # the recording's 18 demonstrations take 108 s, one each 6 s: 6 in the first 36 s
    [(summary, _)] = first["learned/summary"]
    assert summary["data"]["demonstrations"] == len(events)
    grown = summary["data"]["nodes"] - 140  # the paper's 6 x 10 + 8 x 10, then groups of 10 to 2 degrees or 240
    # growth does not reach the 2-degree target on these 6 demonstrations: it stops at the 240-node cap
    assert grown == 100 and summary["data"]["training_rmse"] > 0.035
    assert sum(summary["data"]["branches"].values()) == grown // 10 and summary["data"]["fallbacks"] == 0
    learned, reference = positions(first["learned/joint_angles"]), positions(first["learned/reference"])
    assert first["learned/joint_angles"][0][0]["name"] == JOINTS
    assert len(learned) == events[0]["data"]["samples"] == len(reference)
    assert np.sqrt(np.mean((learned - reference) ** 2)) < np.radians(4), "the learned trajectory is not the task's"
    learned_times = [time_ns for _, time_ns in first["learned/joint_angles"]]
    assert learned_times[0] > max(time_ns for _, time_ns in first["aligned/joint_angles"])
    command = positions(first["robot/command"])
    assert command.shape == (len(learned), 7)
    assert np.allclose(command[:, 3], learned[:, 3] + 0.40)  # left_e1 = elbow_pitch + 0.40 (the documented map)
    states = first["robot/state"]
    state_times = np.array([time_ns for _, time_ns in states])
    at = np.minimum(np.searchsorted(state_times, learned_times[10:]), len(states) - 1)
    apart = np.abs(positions(states)[at] - command[10:])
    assert np.median(apart) < np.radians(3), "the arm did not follow the learned trajectory"
    path = np.array([[data["position"][axis] for axis in "xyz"] for data, _ in first["robot/ee_pose"]])
    assert np.linalg.norm(np.diff(path, axis=0), axis=1).sum() > 0.3, "the end effector did not move"
