"""``flow import`` of BVH motion capture: known joint rotations give known arm points, swivel angles (with their
sign) and hand poses; frames without a swivel angle are left out and counted; bad files, an existing output and
the input as output are refused by name, and nothing is left behind."""

from __future__ import annotations

import math
import re
import subprocess
import sys

import numpy as np
import orjson
import pytest

from flowcore import cli, recording
from operators.mocap import EXAMPLE, BVHArm, BVHError

FOREARM_CM = 30 * math.sqrt(2)  # long enough to put the wrist straight below the shoulder with the elbow bent

HIERARCHY = EXAMPLE[: EXAMPLE.index("MOTION")].replace("OFFSET -27 0 0", f"OFFSET {-FOREARM_CM:.6f} 0 0")
# Rest pose: Y up, facing +Z, the right arm along -X (a T-pose), in cm. Each frame: root position, root rotation,
# then RightArm, RightForeArm, RightHand, LeftArm, each as Z, X, Y rotations (degrees).
FRAMES = {
    "rest, a straight arm": "0 90 0  0 0 0  0 0 0  0 0 0  0 0 0  0 0 0",
    "upper arm down, forearm forward": "0 90 0  0 0 0  90 0 0  0 0 90  0 0 0  0 0 0",
    "upper arm out to the right, forearm forward": "0 90 0  0 0 0  0 0 0  0 0 90  0 0 0  0 0 0",
    "upper arm forward, forearm to the right": "0 90 0  0 0 0  0 0 90  0 0 -90  0 0 0  0 0 0",
    "wrist straight below the shoulder": "0 90 0  0 0 0  0 0 90  135 0 0  0 0 0  0 0 0",
    "the second, the body turned and moved": "10 95 -5  0 0 40  90 0 0  0 0 90  0 0 0  0 0 0",
    "the elbow at 177 degrees": "0 90 0  0 0 0  0 0 0  3 0 0  0 0 0  0 0 0",
    "the wrist below the shoulder, the body leaning 3 degrees": "0 90 0  3 0 0  0 0 90  135 0 0  0 0 0  0 0 0",
}
FORWARD, LEFT, UP = np.eye(3)
FOREARM = FOREARM_CM / 100


def bvh_text(frames=FRAMES.values(), declared: int | None = None) -> str:
    frames = list(frames)
    return (
        HIERARCHY
        + f"MOTION\nFrames: {len(frames) if declared is None else declared}\nFrame Time: 0.01\n"
        + "".join(frame + "\n" for frame in frames)
    )


@pytest.fixture
def capture_file(tmp_path):
    path = tmp_path / "reach.bvh"
    path.write_text(bvh_text())
    return path


def test_known_joint_rotations_give_the_known_arm_swivel_angle_and_hand_pose(capture_file):
    capture = BVHArm().read(capture_file)
    assert capture.frames == 8
    assert capture.left_out == {"straight arm": 2, "axis along gravity": 2}
    np.testing.assert_allclose(capture.time_s, [0.01, 0.02, 0.03, 0.05])
    down, right = -0.3 * UP, -0.3 * LEFT
    expected = [  # shoulder, elbow, wrist, hand (m) in the body frame: x forward, y left, z up, at the shoulder
        [0 * UP, down, down + FOREARM * FORWARD, down + (FOREARM + 0.08) * FORWARD],
        [0 * UP, right, right + FOREARM * FORWARD, right + (FOREARM + 0.08) * FORWARD],
        [0 * UP, 0.3 * FORWARD, 0.3 * FORWARD - FOREARM * LEFT, 0.3 * FORWARD - (FOREARM + 0.08) * LEFT],
        [0 * UP, down, down + FOREARM * FORWARD, down + (FOREARM + 0.08) * FORWARD],
    ]
    np.testing.assert_allclose(capture.points, expected, atol=1e-9)
    # The elbow at its lowest point; out to the right of the shoulder-wrist axis (negative: right-handed about it,
    # for a right arm reaching forward); to its left.
    np.testing.assert_allclose(np.degrees(capture.swivel), [0.0, -90.0, 90.0, 0.0], atol=1e-9)
    pose = capture.hand_pose()
    # Fingers forward, back of the hand to the right, thumb up: the handshake, theta_x = +90 degrees.
    np.testing.assert_allclose(np.degrees(pose[0, 3:]), [90.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(pose[3], pose[0], atol=1e-9)  # the body frame turns and moves with the body


def test_a_hand_without_length_continues_the_forearm_a_hands_length_long(tmp_path, capture_file):
    """An End Site at the wrist (as Xsens-style exports have) gives the hand the forearm's direction at rest and
    human_arm's 8 cm, which is this skeleton's hand: the same points and hand poses."""
    no_length = tmp_path / "no_length.bvh"
    no_length.write_text(capture_file.read_text().replace("OFFSET -8 0 0", "OFFSET 0 0 0"))
    with_length, without = BVHArm().read(capture_file), BVHArm().read(no_length)
    np.testing.assert_allclose(without.points, with_length.points, atol=1e-12)
    np.testing.assert_allclose(without.hand_pose(), with_length.hand_pose(), atol=1e-12)


def test_the_unit_is_found_from_the_upper_arm_or_given(tmp_path, capture_file):
    in_metres = tmp_path / "metres.bvh"
    scaled = (
        HIERARCHY.replace("-20 40 0", "-0.2 0.4 0")
        .replace("20 40 0", "0.2 0.4 0")
        .replace("-30 0 0", "-0.3 0 0")
        .replace("30 0 0", "0.3 0 0")
        .replace(f"{-FOREARM_CM:.6f}", f"{-FOREARM:.8f}")
        .replace("-8 0 0", "-0.08 0 0")
    )
    in_metres.write_text(bvh_text().replace(HIERARCHY, scaled).replace("10 95 -5", "0.1 0.95 -0.05"))
    np.testing.assert_allclose(BVHArm().read(in_metres).points, BVHArm().read(capture_file).points, atol=1e-7)
    np.testing.assert_allclose(BVHArm(unit="mm").read(capture_file).points[0, 1], [0, 0, -0.03], atol=1e-12)


def messages_of(path):
    found = {}
    for message in recording.read(path):
        found.setdefault(message.key, []).append((message.time_ns, orjson.loads(message.payload)))
    return found


def test_flow_import_writes_the_arm_the_hand_pose_and_the_swivel_and_counts_what_it_left_out(
    tmp_path, capture_file, capsys
):
    output = tmp_path / "reach.mcap"
    assert cli.main(["import", str(capture_file), "-o", str(output)]) == 0
    said = capsys.readouterr().out
    assert "8 frames, 4 written, 2 left out: straight arm, 2 left out: axis along gravity" in said
    found = messages_of(output)
    assert sorted(found) == [f"swivel/reach/{key}" for key in ("arm", "events", "hand", "hand_pose", "swivel_angle")]
    times = [10_000_000, 20_000_000, 30_000_000, 50_000_000]
    assert [t for t, _ in found["swivel/reach/swivel_angle"]] == times
    np.testing.assert_allclose(
        [np.degrees(data["value"]) for _, data in found["swivel/reach/swivel_angle"]],
        [0.0, -90.0, 90.0, 0.0],
        atol=1e-9,
    )
    arm = found["swivel/reach/arm"][1][1]
    assert arm["name"] == ["shoulder", "elbow", "wrist", "hand"] and arm["frame_id"] == "body"
    np.testing.assert_allclose(arm["points"][1], [0.0, -0.3, 0.0], atol=1e-9)
    np.testing.assert_allclose(found["swivel/reach/hand_pose"][0][1]["values"][3:], [math.pi / 2, 0, 0], atol=1e-9)
    ((_, start),) = found["swivel/reach/events"]
    assert start["kind"] == "trajectory_start"
    assert start["data"] == {
        "trajectory": "reach",
        "source": "reach.bvh",
        "frames": 8,
        "written": 4,
        "left out: straight arm": 2,
        "left out: axis along gravity": 2,
    }
    assert sorted(path.name for path in tmp_path.iterdir()) == ["reach.bvh", "reach.mcap"]


def truncated(text: str) -> str:
    """``text`` with its last line cut in its middle."""
    text = text.rstrip("\n")
    start = text.rindex("\n") + 1
    return text[: start + (len(text) - start) // 2]


def with_a_word(text: str) -> str:
    """``text`` with the second value of its last frame a word."""
    lines = text.rstrip("\n").split("\n")
    values = lines[-1].split()
    values[1] = "abc"
    return "\n".join([*lines[:-1], " ".join(values)]) + "\n"


@pytest.mark.parametrize(
    "content, message",
    [
        (
            "hello, world\n",
            "notes.bvh:1: not a BVH file: it starts with 'hello,', where a BVH file starts with HIERARCHY",
        ),
        ("", "notes.bvh:1: not a BVH file: it starts with 'nothing'"),
        (bvh_text(declared=9), f"notes.bvh:{bvh_text().count(chr(10)) + 1}: truncated: Frames: 9 declared, 8 frames"),
        (
            truncated(bvh_text()),
            f"notes.bvh:{bvh_text().count(chr(10))}: truncated or malformed motion: this frame has",
        ),
        (HIERARCHY, f"notes.bvh:{HIERARCHY.count(chr(10))}: truncated: no MOTION section"),
        (
            with_a_word(bvh_text()),
            f"notes.bvh:{bvh_text().rstrip(chr(10)).count(chr(10)) + 1}: motion value 'abc' is not a number",
        ),
        (
            bvh_text().replace("RightHand", "Tail").replace("RightForeArm", "Spine").replace("RightArm", "Neck"),
            "notes.bvh:2: no right arm wrist: no joint named RightHand or RightWrist",
        ),
        (
            bvh_text().replace("LeftArm", "Tail"),
            "notes.bvh:6: no left shoulder to turn the body frame with: no joint 'LeftArm'",
        ),
        (
            bvh_text().replace("      OFFSET -30 0 0\n", ""),
            "of the joint RightForeArm, at line 10 in file .*notes.bvh: unexpected token 'JOINT'",
        ),
    ],
)
def test_a_bad_file_is_refused_naming_the_file_and_line_and_nothing_is_written(tmp_path, capsys, content, message):
    source, output = tmp_path / "notes.bvh", tmp_path / "out.mcap"
    source.write_text(content)
    pattern = message.replace("(", r"\(").replace(")", r"\)")
    with pytest.raises(BVHError, match=pattern):
        BVHArm().read(source)
    assert cli.main(["import", str(source), "-o", str(output)]) == 2
    assert re.search(f"^flow import: .*{pattern}", capsys.readouterr().err)
    assert sorted(path.name for path in tmp_path.iterdir()) == ["notes.bvh"]


def test_an_existing_output_or_the_input_itself_is_refused_and_left_as_it_was(tmp_path, capture_file, capsys):
    existing = tmp_path / "earlier.mcap"
    with recording.RecordingWriter(existing) as earlier:  # a recording of flowcore's, which a recording could replace
        earlier.write("lab/x", "Scalar", b'{"value": 1}', 0)
    before = existing.read_bytes()
    assert cli.main(["import", str(capture_file), "-o", str(existing)]) == 2
    assert "exists; an import writes a new recording and replaces no file" in capsys.readouterr().err
    assert existing.read_bytes() == before
    original = capture_file.read_bytes()
    assert cli.main(["import", str(capture_file), "-o", str(capture_file)]) == 2
    assert "is the file imported" in capsys.readouterr().err
    assert capture_file.read_bytes() == original
    assert cli.main(["import", str(capture_file), "-o", str(tmp_path)]) == 2
    assert "is a folder; name the file to write in it" in capsys.readouterr().err
    assert sorted(path.name for path in tmp_path.iterdir()) == ["earlier.mcap", "reach.bvh"]


@pytest.mark.parametrize(
    "arguments, message",
    [
        (["-p", "unit=furlong"], "unit: Input should be 'auto', 'm', 'cm', 'mm' or 'in'"),
        (["-p", "elbows=RightForeArm"], "elbows: Extra inputs are not permitted"),
        (["-p", "wrist=RightFoot"], "no right arm wrist: no joint named 'RightFoot'"),
    ],
)
def test_a_bad_option_is_refused_by_name(tmp_path, capture_file, capsys, arguments, message):
    assert cli.main(["import", str(capture_file), "-o", str(tmp_path / "out.mcap"), *arguments]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out.mcap").exists()


def test_a_file_no_importer_reads_is_refused_naming_what_they_read(tmp_path, capsys):
    source = tmp_path / "capture.c3d"
    source.write_bytes(b"\x02\x50")
    assert cli.main(["import", str(source), "-o", str(tmp_path / "out.mcap")]) == 2
    assert "no importer reads .c3d; importers read .bvh" in capsys.readouterr().err


def operator_modules_after(code: str) -> set[str]:
    """The modules of operators/ that running ``code`` in a fresh interpreter loads."""
    probe = code + "; import sys; print(' '.join(m for m in sys.modules if m.split('.')[0] == 'operators'))"
    return set(subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout.split())


def test_the_engine_finds_the_importer_by_entry_point_and_imports_no_operator():
    assert operator_modules_after("from flowcore import cli; cli.parser()") == set()
    found = "from flowcore import importing; assert importing.importers()['.bvh'].__name__ == 'BVHImporter'"
    assert operator_modules_after(found) == {
        "operators",
        "operators.mocap",
        "operators.swivel",
        "operators.swivel.human_arm",
    }
