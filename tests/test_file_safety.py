"""A user's files are never destroyed: every command that writes, as a user types it, on real files.

No command writes over one of its own inputs, nor over a file of another kind than it writes; what it writes goes
to a file beside the target, renamed over it only once complete (flowcore/files.py).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from conftest import load_text, run_within, wait_for
from flowcore import Operator, files, registry
from flowcore.files import partial_of
from flowcore.pipeline import PipelineError, load
from flowcore.recording import RecordingError, RecordingWriter, inspect, read
from flowcore.runtime import Runtime

ROOT = Path(__file__).resolve().parent.parent
PIPELINE = """name: safe
namespace: {namespace}
{extra}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: {count}, rate_hz: {rate}, waveform: ramp,
                                           realtime: {realtime}}},
     outputs: {{out: x}}}}
"""


def flow(*args: str, timeout: float = 60, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "flowcore.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        **kwargs,
    )


def start(*args: str) -> subprocess.Popen:
    """A flow command in a process of its own, with the default actions of SIGHUP (a terminal's closing ends it)
    and SIGINT (Ctrl-C), also where the tests run under nohup, which ignores SIGHUP for every process it starts, or
    in the background of a shell, which ignores SIGINT."""

    def defaults() -> None:
        for signum in (signal.SIGHUP, signal.SIGINT):
            signal.signal(signum, signal.SIG_DFL)

    return subprocess.Popen(
        [sys.executable, "-m", "flowcore.cli", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        preexec_fn=defaults,
    )


def pipeline_file(
    tmp_path: Path, namespace: str, extra: str = "", count: int = 20, rate: float = 1000, realtime: bool = False
) -> Path:
    """A pipeline whose generator sends ``count`` Scalars, at ``rate`` Hz on the wall clock if ``realtime``."""
    path = tmp_path / "p.yaml"
    path.write_text(
        PIPELINE.format(namespace=namespace, extra=extra, count=count, rate=rate, realtime=str(realtime).lower())
    )
    return path


def recording(path: Path, count: int = 5) -> Path:
    with RecordingWriter(path) as writer:
        for index in range(count):
            writer.write("lab/x", "Scalar", b'{"value": %d}' % index, index * 1_000_000)
    return path


def rrd_of(path: Path, recording_id: str | None = None) -> bytes:
    """A small .rrd at ``path``, written by Rerun with ``recording_id`` (flowcore's mark by default: an earlier
    .rrd of flowcore's), and its bytes."""
    import rerun as rr

    stream = rr.RecordingStream("earlier", recording_id=recording_id or files.rrd_recording_id())
    stream.save(path)
    stream.log("x", rr.Scalars(1.0))
    stream.flush()
    stream.disconnect()
    return path.read_bytes()


def unchanged(path: Path, before: bytes) -> bool:
    return path.is_file() and path.read_bytes() == before


def ros2_bag(path: Path) -> Path:
    """An MCAP file another program wrote, as rosbag2 does: its header's library is not flowcore's."""
    from mcap.writer import Writer

    with open(path, "wb") as file:
        writer = Writer(file)
        writer.start(profile="ros2", library="rosbag2")
        writer.finish()
    return path


def test_a_ros2_bag_is_not_replaced_by_a_recording_nor_a_recovered_file(tmp_path, namespace):
    """A recording replaced any MCAP file: a ROS 2 bag given as --record (or as flow recover's output) was gone."""
    bag = ros2_bag(tmp_path / "session1.mcap")
    before = bag.read_bytes()
    source = recording(tmp_path / "x.mcap", count=10)
    for result in (flow("recover", source, bag), flow("run", pipeline_file(tmp_path, namespace), "--record", bag)):
        assert (
            result.returncode == 2
            and "that flowcore did not write (its header names 'rosbag2' as its writer" in result.stderr
        ), result
    assert unchanged(bag, before) and recording(tmp_path / "x.mcap", count=3)  # a flowcore recording still is


@pytest.mark.parametrize("header", ["a library name not UTF-8", "a header past 1 MiB"])
def test_an_mcap_file_whose_header_names_no_writer_that_can_be_read_is_not_replaced(tmp_path, header):
    """A header that did not read as one (a writer's name not UTF-8, a header longer than the check reads) was taken
    for a file cut inside its header, which holds nothing, and replaced: another program's bag went with it."""
    from mcap.writer import Writer

    bag = tmp_path / "session1.mcap"
    with open(bag, "wb") as file:
        writer = Writer(file)
        writer.start(profile="ros2" if header.startswith("a library") else "x" * (1 << 20), library="rosbag2")
        writer.finish()
    if header.startswith("a library"):
        bag.write_bytes(bag.read_bytes().replace(b"rosbag2", b"ros\xffbag", 1))
    before = bag.read_bytes()
    result = flow("recover", recording(tmp_path / "x.mcap", count=3), bag)
    assert result.returncode == 2 and one_line(result.stderr), result.stderr
    assert "that flowcore did not write (it begins with an MCAP header that cannot be read" in result.stderr
    assert unchanged(bag, before)


def one_line(text: str) -> bool:
    return len(text.strip().splitlines()) == 1 and "Traceback" not in text


def no_bigger_files_than(size: int):
    """For a subprocess: files of at most ``size`` bytes, a write past it failing (SIGXFSZ ignored), as on a full
    disk."""
    import resource

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (size, size))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    return limit


# --- never over an input --------------------------------------------------------------------------------------


@pytest.mark.parametrize("flag", ["--screenshot", "-o"])
def test_flow_view_refuses_to_write_over_the_recording_it_views(tmp_path, flag):
    mcap = recording(tmp_path / "x.mcap")
    before = mcap.read_bytes()
    result = flow("view", mcap, flag, mcap)
    assert result.returncode == 2, result.stderr
    assert f"{mcap}: is the file it views ({mcap})" in result.stderr and one_line(result.stderr)
    assert unchanged(mcap, before) and not (tmp_path / "x.rrd").exists()  # refused before anything was converted


def test_flow_view_refuses_a_hard_link_of_its_input_as_the_rrd(tmp_path):
    mcap = recording(tmp_path / "x.mcap")
    os.link(mcap, tmp_path / "link.rrd")
    before = mcap.read_bytes()
    result = flow("view", mcap, "-o", tmp_path / "link.rrd")
    assert result.returncode == 2 and "is the file it views" in result.stderr, result.stderr
    assert unchanged(mcap, before)


def test_flow_view_refuses_an_output_that_is_a_link_to_nothing_in_one_line(tmp_path):
    mcap = recording(tmp_path / "x.mcap", count=10)
    (tmp_path / "views.rrd").symlink_to(tmp_path / "gone.rrd")
    result = flow("view", mcap, "-o", tmp_path / "views.rrd")
    assert result.returncode == 2 and one_line(result.stderr), result.stderr
    assert f"views.rrd: is a link to {tmp_path / 'gone.rrd'}, which does not exist" in result.stderr
    assert os.readlink(tmp_path / "views.rrd") == str(tmp_path / "gone.rrd")


def test_flow_view_screenshot_refuses_the_rrd_it_pictures(tmp_path):
    rrd = tmp_path / "x.rrd"
    rrd.write_bytes(b"RRF2 not really")
    result = flow("view", rrd, "--screenshot", rrd)
    assert result.returncode == 2 and "is the file it views" in result.stderr, result.stderr
    assert rrd.read_bytes() == b"RRF2 not really"


def test_flow_run_refuses_to_record_over_the_pipeline_it_runs(tmp_path, namespace):
    pipe = pipeline_file(tmp_path, namespace)
    before = pipe.read_bytes()
    result = flow("run", pipe, "--record", pipe)
    assert result.returncode == 2, result.stderr
    assert f"flow run --record {pipe}: is the pipeline run ({pipe})" in result.stderr
    assert unchanged(pipe, before)


@pytest.mark.parametrize("section", ["record: {{path: '{pipe}'}}", "rerun: {{mode: save, path: '{pipe}'}}"])
def test_a_record_or_rerun_section_naming_the_pipeline_itself_is_refused(tmp_path, namespace, section):
    pipe = tmp_path / "p.yaml"
    pipe.write_text(
        PIPELINE.format(namespace=namespace, extra=section.format(pipe=pipe), count=20, rate=1000, realtime="false")
    )
    before = pipe.read_bytes()
    result = flow("run", pipe)
    assert result.returncode == 2, result.stderr
    assert f"{pipe}: is the pipeline run ({pipe})" in result.stderr
    assert unchanged(pipe, before)


@pytest.mark.parametrize(
    "target, why",
    [
        ("p.yaml", "is the pipeline run"),
        ("notes.txt", "exists and is not an MCAP recording"),
        ("folder", "is a folder; name the file to write in it"),
        ("dangling.mcap", "is a link to {tmp_path}/gone/x.mcap, which does not exist"),
        (
            "bag.mcap",
            "exists and is an MCAP recording that flowcore did not write (its header names 'rosbag2' as its writer",
        ),
    ],
    ids=[
        "the pipeline itself",
        "a file of another kind",
        "a folder",
        "a link to nothing (a traceback before)",
        "a ROS 2 bag (replaced before)",
    ],
)
def test_validating_a_pipeline_refuses_a_record_path_the_recorder_would_refuse(tmp_path, namespace, target, why):
    """The pipeline's check of its record: path is the one rule of flowcore.files: what a run would refuse to
    write, `flow validate` refuses at the line (its own copy compared the path with parameters only)."""
    (tmp_path / "notes.txt").write_text("my notes\n")
    (tmp_path / "folder").mkdir()
    (tmp_path / "dangling.mcap").symlink_to(tmp_path / "gone" / "x.mcap")
    ros2_bag(tmp_path / "bag.mcap")
    why = why.format(tmp_path=tmp_path)
    pipe = tmp_path / "p.yaml"
    pipe.write_text(
        PIPELINE.format(
            namespace=namespace, extra=f"record: {{path: '{tmp_path / target}'}}", count=20, rate=1000, realtime="false"
        )
    )
    with pytest.raises(PipelineError) as refused:
        load(pipe)
    assert f"{pipe}:3: record: path {tmp_path / target}: {why}" in str(refused.value), refused.value
    assert (tmp_path / "notes.txt").read_text() == "my notes\n"


@pytest.mark.parametrize(
    "target, why",
    [
        ("p.yaml", "is the pipeline run"),
        ("notes.txt", "exists and is not a Rerun .rrd"),
        ("run.mcap", "is the run's recording"),
    ],
    ids=["the pipeline itself", "a file of another kind", "the record: section's recording"],
)
def test_validating_a_pipeline_refuses_a_rerun_save_path_a_run_would_refuse(tmp_path, namespace, target, why):
    """rerun: {mode: save, path: ...} is checked at load by the same rule as record: path, the recording among
    what it must not write over."""
    (tmp_path / "notes.txt").write_text("my notes\n")
    pipe = tmp_path / "p.yaml"
    extra = f"record: {{path: '{tmp_path / 'run.mcap'}'}}\nrerun: {{mode: save, path: '{tmp_path / target}'}}"
    pipe.write_text(PIPELINE.format(namespace=namespace, extra=extra, count=20, rate=1000, realtime="false"))
    with pytest.raises(PipelineError) as refused:
        load(pipe)
    assert f"{pipe}:4: rerun: path {tmp_path / target}: {why}" in str(refused.value), refused.value
    assert (tmp_path / "notes.txt").read_text() == "my notes\n"


def test_a_record_or_views_target_given_in_place_of_the_sections_is_checked_in_place_of_theirs(tmp_path, namespace):
    """flow run --record, flowcore.run(record=...) and a sweep's runs write elsewhere than the YAML's record: path
    (flow run --rerun, views=False: its rerun: path): the file there is not theirs to refuse, the one given is
    (flow validate still refuses the YAML's)."""
    from flowcore.api import RunRefused, prepare

    (tmp_path / "notes.txt").write_text("my notes\n")
    pipe = tmp_path / "p.yaml"
    extra = f"record: {{path: '{tmp_path / 'notes.txt'}'}}\nrerun: {{mode: save, path: '{tmp_path / 'notes.txt'}'}}"
    pipe.write_text(PIPELINE.format(namespace=namespace, extra=extra, count=20, rate=1000, realtime="false"))
    with pytest.raises(PipelineError):
        load(pipe)
    assert prepare(pipe, record=tmp_path / "new.mcap", rerun_given=True).spec.record is not None
    assert prepare(pipe, record=tmp_path / "new.mcap", views=False).spec.rerun is None
    with pytest.raises(PipelineError, match="rerun: path"):
        prepare(pipe, record=tmp_path / "new.mcap")  # the views still save to the section's path
    with pytest.raises(RunRefused, match=f"record {pipe}: is the pipeline run"):
        prepare(pipe, record=pipe, views=False)
    assert (tmp_path / "notes.txt").read_text() == "my notes\n"


def test_flow_recover_refuses_its_input_as_its_output(tmp_path):
    mcap = recording(tmp_path / "x.mcap")
    before = mcap.read_bytes()
    result = flow("recover", mcap, mcap)
    assert result.returncode == 2 and "is the recording it recovers" in result.stderr, result.stderr
    assert unchanged(mcap, before)


# --- never over a file of another kind ------------------------------------------------------------------------


def test_flow_record_refuses_to_write_over_a_yaml(tmp_path):
    notes = tmp_path / "existing.yaml"
    notes.write_text("name: keep me\n")
    result = flow("record", "nobody/**", "-o", notes, "--duration", "0.2")
    assert result.returncode == 2, result.stderr
    assert f"{notes}: exists and is not an MCAP recording" in result.stderr and "move that file away" in result.stderr
    assert notes.read_text() == "name: keep me\n" and not partial_of(notes).exists()


def test_flow_run_refuses_to_record_over_a_file_it_did_not_make(tmp_path, namespace):
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    result = flow("run", pipeline_file(tmp_path, namespace), "--record", notes)
    assert result.returncode == 2 and f"{notes}: exists and is not an MCAP recording" in result.stderr, result.stderr
    assert notes.read_text() == "my notes\n"


@pytest.mark.parametrize("name", ["notes.png", "notes.txt"])
def test_flow_view_refuses_a_screenshot_or_rrd_over_a_file_it_did_not_make(tmp_path, name):
    mcap = recording(tmp_path / "x.mcap")
    notes = tmp_path / name
    notes.write_text("my notes\n")
    flag = "--screenshot" if name.endswith(".png") else "-o"
    result = flow("view", mcap, flag, notes)
    assert result.returncode == 2 and "is not a" in result.stderr and one_line(result.stderr), result.stderr
    assert notes.read_text() == "my notes\n"


def test_flow_recover_refuses_to_write_over_a_file_it_did_not_make(tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    result = flow("recover", recording(tmp_path / "x.mcap"), notes)
    assert result.returncode == 2 and "is not an MCAP recording" in result.stderr, result.stderr
    assert notes.read_text() == "my notes\n"


def test_an_earlier_recording_is_replaced_as_said_at_the_start(tmp_path, namespace):
    pipe, mcap = pipeline_file(tmp_path, namespace, count=20), tmp_path / "run.mcap"
    recording(mcap, count=3)
    result = flow("run", pipe, "--record", mcap)
    assert result.returncode == 0, result.stderr
    assert f"to {mcap}; it replaces the earlier MCAP recording there once complete" in result.stderr
    assert inspect(mcap).message_count == 20 and not partial_of(mcap).exists()


@pytest.mark.parametrize("command", ["view", "run"])
def test_an_earlier_rrd_is_replaced_as_said_at_the_start(tmp_path, namespace, command):
    """flow view -o and flow run --rerun save name the .rrd they replace by its kind's noun."""
    rrd = tmp_path / "views.rrd"
    earlier = rrd_of(rrd)
    if command == "view":
        result = flow("view", recording(tmp_path / "x.mcap"), "-o", rrd)
    else:
        result = flow("run", pipeline_file(tmp_path, namespace, count=5), "--rerun", "save", rrd)
    assert result.returncode == 0, result.stderr
    said = "; it replaces the earlier Rerun .rrd there once complete"
    assert f"{rrd}{')' * (command == 'run')}{said}" in result.stderr, result.stderr
    assert rrd.read_bytes() != earlier
    assert files.rrd_recording_id_of(rrd).startswith(files.RRD_MARK)  # flowcore's own: a later write replaces it


@pytest.mark.parametrize("command", ["view", "run"])
def test_an_rrd_another_program_wrote_is_never_replaced(tmp_path, namespace, command):
    """flow view -o and a run's views replaced any .rrd, a user's own script's among them (an .rrd carries no
    writer's name): flowcore's carry a recording id of its own, and an .rrd without one is refused, kept as it was."""
    rrd = tmp_path / "views.rrd"
    theirs = rrd_of(rrd, recording_id="my-experiment-3")
    if command == "view":
        result = flow("view", recording(tmp_path / "x.mcap"), "-o", rrd)
    else:
        result = flow("run", pipeline_file(tmp_path, namespace, count=5), "--rerun", "save", rrd)
    assert result.returncode == 2 and one_line(result.stderr), result.stderr
    assert (
        f"{rrd}: exists and is a Rerun .rrd that flowcore did not write (its recording id 'my-experiment-3' does not "
        f"begin 'flowcore-'" in result.stderr
    ), result.stderr
    assert unchanged(rrd, theirs)


@pytest.mark.parametrize("software", [None, "GIMP 2.10"], ids=["no Software text", "another program's"])
def test_a_png_another_program_wrote_is_never_replaced_by_a_screenshot(tmp_path, software):
    """A screenshot replaced any PNG (a figure of the user's paper at the path given): flowcore's pictures say
    flowcore in their Software text, and a PNG that does not is refused before the viewer starts."""
    from PIL import Image, PngImagePlugin

    text = PngImagePlugin.PngInfo()
    if software:
        text.add_text("Software", software)
    figure = tmp_path / "figure.png"
    Image.new("RGB", (4, 4)).save(figure, pnginfo=text)
    before = figure.read_bytes()
    rrd_of(tmp_path / "x.rrd")
    result = flow("view", tmp_path / "x.rrd", "--screenshot", figure, timeout=30)
    said = f"its Software text is {software!r}" if software else "it has no Software text saying flowcore"
    assert result.returncode == 2 and one_line(result.stderr), result.stderr
    assert f"{figure}: exists and is a PNG picture that flowcore did not write ({said}" in result.stderr
    assert unchanged(figure, before)


def test_a_picture_flowcore_wrote_may_be_replaced(tmp_path):
    """The mark a screenshot puts on its picture is the one the check reads: a second screenshot to the same path
    replaces the first."""
    from PIL import Image

    from flowcore.viewer.screenshot import _marked

    plain, picture = tmp_path / "plain.png", tmp_path / "shot.png"
    Image.new("RGB", (4, 4)).save(plain)
    picture.write_bytes(_marked(plain.read_bytes()))
    assert files.check(picture, files.PNG) == picture
    assert Image.open(picture).tobytes() == Image.open(plain).tobytes()  # the same picture, only marked
    with pytest.raises(files.WriteRefused, match="no Software text"):
        files.check(plain, files.PNG)


@pytest.mark.parametrize("gone", ["removed", "moved, another file in its place"])
def test_a_recording_whose_partial_file_went_while_it_was_written_is_saved_all_the_same(tmp_path, gone):
    """A cleanup's `rm *.partial` while a recorder wrote: its end failed with a FileNotFoundError after saying it had
    recorded every sample to the target, which did not exist. What it wrote is read back from the file still open
    and saved to the target; a file that took the partial's name is not renamed over it."""
    target = tmp_path / "run.mcap"
    writer = RecordingWriter(target)
    for index in range(100):
        writer.write("lab/x", "Scalar", b'{"value": %d}' % index, index)
    if gone == "removed":
        partial_of(target).unlink()
    else:
        partial_of(target).rename(tmp_path / "elsewhere.mcap")
        partial_of(target).write_text("my notes\n")
    writer.close()
    assert [message.payload for message in read(target)] == [b'{"value": %d}' % index for index in range(100)]
    assert (
        writer.rescued == f"{partial_of(target)} was removed or moved away while it was written; what it held is "
        f"saved to {target} all the same"
    )
    left = sorted(path.name for path in tmp_path.iterdir())
    if gone == "removed":
        assert left == ["run.mcap"]
    else:
        assert left == ["elsewhere.mcap", "run.mcap", "run.mcap.partial"]
        assert partial_of(target).read_text() == "my notes\n"


def test_a_file_put_at_the_target_while_a_recording_was_written_is_not_replaced(tmp_path):
    """A ROS 2 bag copied to a recording's path while it was written (checked only at the start) was replaced at
    its end, silently (review). The bag stays, the recording stays whole in its partial file, and the refusal names
    both."""
    target = tmp_path / "session.mcap"
    writer = RecordingWriter(target)
    for index in range(100):
        writer.write("lab/x", "Scalar", b'{"value": %d}' % index, index)
    before = ros2_bag(target).read_bytes()
    with pytest.raises(files.WriteRefused, match="rosbag2") as refused:
        writer.close()
    assert f"what this command wrote is whole in {partial_of(target)}" in str(refused.value)
    assert unchanged(target, before)
    assert [message.payload for message in read(partial_of(target))] == [
        b'{"value": %d}' % index for index in range(100)
    ]


def test_a_file_that_comes_to_a_new_target_after_its_last_check_is_not_replaced(tmp_path, monkeypatch):
    """Between the commit's check and its rename a file could still come, and was replaced. Where no file was
    there, the recording comes in by a hard link, which fails on one that came: both kept, said."""
    target, theirs = tmp_path / "session.mcap", ros2_bag(tmp_path / "theirs.mcap").read_bytes()
    writer = RecordingWriter(target)
    writer.write("lab/x", "Scalar", b'{"value": 1}', 0)
    checked = files.check

    def checked_then_theirs(path, kind, *args, **kwargs):
        said = checked(path, kind, *args, **kwargs)
        Path(path).write_bytes(theirs)  # in the microseconds after the check
        return said

    monkeypatch.setattr(files, "check", checked_then_theirs)
    with pytest.raises(files.WriteRefused, match="a file came there as this command saved what it wrote") as refused:
        writer.close()
    assert unchanged(target, theirs) and refused.value.kept == partial_of(target)
    assert [message.payload for message in read(partial_of(target))] == [b'{"value": 1}']


def test_a_recorders_report_of_a_target_that_refused_it_names_where_the_recording_is(tmp_path):
    """Its partial removed as well, the recording is kept in the rescue's copy, not in PATH.partial: the report's
    first line names that (it said PATH.partial), and a stream that did not end is still said."""
    from flowcore.recorder.tracks import Track, close_writer, report_of

    target = tmp_path / "session.mcap"
    writer = RecordingWriter(target)
    for index in range(5):
        writer.write("lab/x", "Scalar", b'{"value": %d}' % index, index)
    partial_of(target).unlink()
    before = ros2_bag(target).read_bytes()
    failure, kept = close_writer(writer, complete=True)
    assert kept is not None and kept.parent == tmp_path and kept != partial_of(target) and unchanged(target, before)
    assert [message.payload for message in read(kept)] == [b'{"value": %d}' % index for index in range(5)]
    track = Track("lab/x", 0, "Scalar")
    track.recorded = 5
    lines = report_of(target, [track], failure, {"lab/y"}, writer.rescued, kept).splitlines()
    assert lines[0] == f"recorder: 5 samples on 1 key to {kept}, 0 lost"
    assert lines[1].startswith(f"recorder: not saved to {target}: ") and f"is whole in {kept}" in lines[1]
    assert lines[2] == "recorder: stopped before the end of stream of lab/y"


def test_a_file_put_at_the_target_of_a_picture_while_it_was_written_is_not_replaced(tmp_path):
    """The same for a file written beside its target: the user's picture stays, and so does the one written."""
    from PIL import Image

    target = tmp_path / "figure.png"
    output = files.Output(target, files.PNG)
    output.file.write(b"\x89PNG\r\n\x1a\n flowcore's")
    Image.new("RGB", (4, 4)).save(target)
    before = target.read_bytes()
    with pytest.raises(files.WriteRefused, match="no Software text") as refused:
        output.commit()
    kept = Path(str(refused.value).rpartition("what this command wrote is whole in ")[2])
    assert unchanged(target, before) and kept.read_bytes() == b"\x89PNG\r\n\x1a\n flowcore's"


def test_a_recording_written_in_a_with_block_that_raises_leaves_the_earlier_one_whole(tmp_path):
    """`with RecordingWriter(path)` renamed what was written over the earlier recording whatever ended the block: a
    Ctrl-C in `python -m recordings.generate` replaced a shipped recording with a third of it, which read as whole.
    Ended by an exception, it keeps what it wrote at PATH.partial and the earlier recording as it was."""
    target = recording(tmp_path / "run.mcap", count=50)
    before = target.read_bytes()
    with pytest.raises(KeyboardInterrupt):
        with RecordingWriter(target) as writer:
            writer.write("lab/x", "Scalar", b'{"value": 1}', 1)
            raise KeyboardInterrupt
    assert unchanged(target, before) and partial_of(target).stat().st_size > 0


def test_every_file_the_repository_ships_of_a_kind_flowcore_writes_is_marked_as_flowcores():
    """The shipped pictures and weights were written before the marks: regenerating them as the docs say
    (`flow view ... --screenshot docs/images/...png`, `python -m operators.swivel.in_dcnn train ...`) was refused as
    writing over a file flowcore did not make."""
    from operators.weights_file import WEIGHTS

    root = Path(__file__).resolve().parents[1]
    shipped = subprocess.run(["git", "ls-files"], cwd=root, capture_output=True, text=True, check=True).stdout.split()
    kinds = {".png": files.PNG, ".rrd": files.RRD, ".pt": WEIGHTS, ".mcap": files.MCAP}
    checked = [name for name in shipped if Path(name).suffix in kinds]
    assert len([name for name in checked if not name.endswith(".mcap")]) >= 6, checked  # 3 pictures, 3 weights
    assert [name for name in checked if not files.ours(root / name, kinds[Path(name).suffix])] == []


# --- folders --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("folder", ["newdir/", "existing"])
def test_record_into_a_folder_asks_for_the_file_name(tmp_path, namespace, folder):
    (tmp_path / "existing").mkdir()
    target = f"{tmp_path}/{folder}"
    result = flow("run", pipeline_file(tmp_path, namespace), "--record", target)
    assert result.returncode == 2, result.stderr
    assert "is a folder; name the file to write in it, e.g." in result.stderr and one_line(result.stderr)
    assert not (tmp_path / "newdir").exists() and (tmp_path / "existing").is_dir()


def test_flow_record_refused_leaves_no_folder_behind(tmp_path):
    """A refused write makes nothing: the recorder's folder is made only once the file may be written there."""
    result = flow("record", "nobody/**", "-o", f"{tmp_path}/new/sub/", "--duration", "0.2")
    assert result.returncode == 2 and "is a folder; name the file to write in it" in result.stderr, result.stderr
    assert one_line(result.stderr) and list(tmp_path.iterdir()) == []


def test_flow_view_screenshot_into_a_folder_is_a_one_line_error(tmp_path):
    mcap = recording(tmp_path / "x.mcap")
    result = flow("view", mcap, "--screenshot", tmp_path)
    assert result.returncode == 2, result.stderr
    assert f"flow view --screenshot {tmp_path}: is a folder" in result.stderr and one_line(result.stderr)


def test_flow_view_of_an_rrd_with_nothing_to_do_says_what_to_do(tmp_path):
    rrd = tmp_path / "x.rrd"
    rrd.write_bytes(b"RRF2")
    result = flow("view", rrd)
    assert result.returncode == 2 and f"`rerun {rrd}`" in result.stderr and "--screenshot" in result.stderr
    assert one_line(result.stderr)


# --- temporary file, renamed at the end -----------------------------------------------------------------------


def test_a_recording_that_fails_mid_run_leaves_the_earlier_one_whole(tmp_path, namespace):
    mcap = recording(tmp_path / "run.mcap")
    before = mcap.read_bytes()
    pipe = pipeline_file(tmp_path, namespace, count=50_000, rate=1e6)
    # the limit is inherited by the recorder's process
    result = flow("run", pipe, "--record", mcap, timeout=120, preexec_fn=no_bigger_files_than(200_000))
    assert result.returncode == 1 and "File too large" in result.stderr, result.stderr
    assert unchanged(mcap, before)
    said = f"recorder: {mcap} is as it was; what was written before the failure is in {partial_of(mcap)} (`flow "
    assert said + f"recover {partial_of(mcap)} {mcap}` saves its whole chunks)" in result.stderr, result.stderr
    saved = flow("recover", partial_of(mcap), tmp_path / "saved.mcap")  # (it said only why it failed)
    assert saved.returncode == 0 and inspect(tmp_path / "saved.mcap").complete, saved.stderr


def test_a_recorder_killed_leaves_its_partial_recording_which_recover_saves(tmp_path, namespace):
    mcap = tmp_path / "run.mcap"
    recorder = start("record", f"{namespace}/**", "-o", mcap)
    try:
        assert wait_for(lambda: partial_of(mcap).exists(), 20)
        publisher = flow("run", pipeline_file(tmp_path, namespace, count=300, rate=1000))
        assert publisher.returncode == 0, publisher.stderr
        assert wait_for(lambda: sum(1 for _ in read(partial_of(mcap))) == 300, 20)  # flushed within a second
    finally:
        recorder.send_signal(signal.SIGKILL)
        recorder.communicate()
    assert not mcap.exists()
    again = flow("record", f"{namespace}/**", "-o", mcap, "--duration", "0.2")
    assert again.returncode == 2, again.stderr
    assert f"`flow recover {partial_of(mcap)} {mcap}`" in again.stderr  # a cut recording is never written over
    saved = flow("recover", partial_of(mcap), mcap)
    assert saved.returncode == 0, saved.stderr
    assert len(list(read(mcap))) == 300
    assert f"{partial_of(mcap)} is kept as it was: remove it once you have looked at {mcap}" in saved.stdout
    # (the next recording's refusal told to recover it again) and the refusal says to remove it once saved
    assert "then remove it (or remove it unsaved), and record again" in again.stderr


def test_two_runs_recording_to_one_path_at_once_the_second_is_refused_at_its_start(tmp_path, namespace):
    mcap = tmp_path / "run.mcap"
    first = start("run", pipeline_file(tmp_path, namespace, count=1000, rate=100, realtime=True), "--record", mcap)
    try:
        assert wait_for(lambda: partial_of(mcap).exists(), 30)
        other = tmp_path / "other"
        other.mkdir()
        second = flow("run", pipeline_file(other, namespace + "b", count=50, rate=1000), "--record", mcap)
        assert second.returncode == 2, second.stderr
        assert f"{mcap}: another command is writing it now" in second.stderr
    finally:
        _, err = first.communicate(timeout=60)
    assert first.returncode == 0, err
    assert "recorder: 1000 samples on 1 key" in err
    assert [message.key for message in read(mcap)] == [f"{namespace}/x"] * 1000


def test_rerun_serve_says_a_viewer_must_connect_before_the_run_ends(tmp_path, namespace):
    result = flow("run", pipeline_file(tmp_path, namespace), "--rerun", "serve", "--quiet")
    assert result.returncode == 0, result.stderr
    line = next(line for line in result.stderr.splitlines() if line.startswith("showing"))
    assert (
        "open it with `rerun rerun+http://127.0.0.1:9876/relay` on this machine before the run ends: the server "
        "stops with the run" in line
    ), line


@pytest.mark.parametrize("kind", [files.MCAP, files.PNG], ids=["streamed", "written at once"])
def test_a_written_file_is_as_readable_as_a_plain_open_would_make_it_and_a_replaced_one_keeps_its_mode(tmp_path, kind):
    from PIL import Image

    from flowcore.viewer.screenshot import _marked

    target, picture = tmp_path / f"out{kind.suffix}", tmp_path / "picture.png"
    Image.new("RGB", (4, 4)).save(picture)
    ours = kind.magic if kind is files.MCAP else _marked(picture.read_bytes())  # what flowcore writes: its mark
    mask = os.umask(0o027)
    try:
        with files.Output(target, kind) as output:
            output.file.write(ours)
    finally:
        os.umask(mask)
    assert target.stat().st_mode & 0o777 == 0o640  # the umask's (mkstemp alone gives 0o600: no group could read it)
    target.unlink()
    mask = os.umask(0o022)
    try:
        with files.Output(target, kind) as output:
            output.file.write(ours)
    finally:
        os.umask(mask)
    assert target.stat().st_mode & 0o777 == 0o644
    target.chmod(0o604)
    with files.Output(target, kind) as output:
        output.file.write(ours + b"again")
    assert target.read_bytes() == ours + b"again" and target.stat().st_mode & 0o777 == 0o604


def test_a_recover_that_fails_at_its_last_write_leaves_no_temporary_file(tmp_path):
    """The last bytes of a file written at once reach the disk when it is committed: a full disk there removes the
    temporary file as a failure before it does (flow recover left a hidden .NAME.*.tmp.mcap beside the target)."""
    source, earlier = recording(tmp_path / "x.mcap", count=50), recording(tmp_path / "out.mcap", count=2)
    before = earlier.read_bytes()
    result = flow("recover", source, earlier, preexec_fn=no_bigger_files_than(1000))
    assert result.returncode == 2 and f"flow recover: {earlier}: cannot write: File too large" in result.stderr
    assert unchanged(earlier, before)
    assert sorted(path.name for path in tmp_path.iterdir()) == ["out.mcap", "x.mcap"]


def test_a_runs_rrd_that_meets_a_full_disk_says_why_and_leaves_the_earlier_one_whole(tmp_path, namespace):
    """A run's views saved to an .rrd that cannot be written whole: the run exited 1 with no word of why, its last
    line saying the samples were shown (save PATH); it names the file, the failure and where the part written is.
    Rerun's file writer, failing, sometimes leaves its flush waiting for ever: then the views' process is killed
    after 30 s, and that is said."""
    rrd = tmp_path / "views.rrd"
    earlier = rrd_of(rrd)
    pipe = pipeline_file(tmp_path, namespace, count=100_000)
    result = flow("run", pipe, "--rerun", "save", rrd, timeout=120, preexec_fn=no_bigger_files_than(500_000))
    assert result.returncode == 1, result.stderr
    said = result.stderr.splitlines()[-1]
    assert said in (
        f"rerun: 100000 samples on 1 key fed to the views; the Rerun sink stopped: {rrd}: the .rrd could not be "
        f"written whole (File-writer thread shut down prematurely); what was there is as it was, and what was written "
        f"before the failure is in {rrd}.partial",
        f"rerun: views of 1 key (save {rrd}): the views' process did not finish within 30.0 s and was killed",
    ), said
    assert rrd.read_bytes() == earlier and partial_of(rrd).stat().st_size == 500_000


@pytest.mark.parametrize("leftover", ["link", "hard link", "file"])
def test_a_streamed_write_never_writes_through_a_partial_file_it_did_not_make(tmp_path, leftover):
    """TARGET.partial, where a run's .rrd is written, may be a link to another of the user's .rrd files (truncated
    and written over through it) or a file of another kind: the write is refused and the file kept."""
    rrd, partial = tmp_path / "views.rrd", partial_of(tmp_path / "views.rrd")
    mine = tmp_path / ("notes.txt" if leftover == "file" else "other.rrd")
    mine.write_bytes(b"my notes\n" if leftover == "file" else b"RRF2 my other views")
    before = mine.read_bytes()
    if leftover == "link":
        partial.symlink_to(mine)
    else:
        os.link(mine, partial)
    if leftover == "file":
        mine.unlink()  # the partial is the one name of a file flowcore did not write
    result = flow("view", recording(tmp_path / "x.mcap"), "-o", rrd)
    assert result.returncode == 2 and f"{rrd}: {partial} " in result.stderr and one_line(result.stderr), result.stderr
    assert "writes over no file it did not make" in result.stderr
    assert partial.read_bytes() == before and not rrd.exists()


def test_a_run_whose_views_cannot_start_leaves_the_earlier_recording_whole(tmp_path, namespace):
    """The recorder starts before the views: a views' tap refused (no viewer listening, no display for spawn, an
    .rrd path refused) stopped the run at its start, and the recorder, told to finish, replaced the earlier
    recording with an empty one."""
    mcap = recording(tmp_path / "run.mcap")
    before = mcap.read_bytes()
    with socket.socket() as probe:  # a port nothing listens on
        probe.bind(("127.0.0.1", 0))
        nobody = f"rerun+http://127.0.0.1:{probe.getsockname()[1]}/relay"
    result = flow("run", pipeline_file(tmp_path, namespace), "--record", mcap, "--rerun", "connect", nobody)
    assert result.returncode == 2 and f"no viewer listens at {nobody}" in result.stderr, result.stderr
    assert unchanged(mcap, before) and sorted(path.name for path in tmp_path.iterdir()) == ["p.yaml", "run.mcap"]


class FailsInSetup(Operator):
    outputs = {"out": "Scalar"}

    def setup(self) -> None:
        raise RuntimeError("no such device")


registry.register("test_fails_in_setup", FailsInSetup)


ANOTHER_GROUP = "{name: gain, type: map, group: other, inputs: {in: x}, outputs: {out: y}}"  # never started here


def unready(folder: Path, namespace: str, second: str):
    """A pipeline of a generator and ``second``, an operator that fails its setup or one of another group."""
    return load_text(
        folder,
        f"""
name: unready
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{count: 5}}, outputs: {{out: x}}}}
  - {second}
""",
    )


@pytest.mark.parametrize("stop", ["an operator fails its setup", "Ctrl-C while it waits for another group"])
def test_a_run_that_stops_before_its_sources_go_keeps_the_earlier_recording_and_rrd(tmp_path, namespace, stop):
    """A run stopped before any source goes: the recorder and the views, both started, keep nothing; what was at
    their paths stays as it was (the stop closed the session, and the taps, their subscriptions ended, replaced
    them by empty files)."""
    mcap, rrd = recording(tmp_path / "run.mcap"), tmp_path / "run.rrd"
    earlier = rrd_of(rrd)
    before = mcap.read_bytes()
    second = "{name: broken, type: test_fails_in_setup, outputs: {out: y}}"
    if stop.startswith("Ctrl-C"):
        second = ANOTHER_GROUP
    pipe = unready(tmp_path, namespace, second)
    lines: list[str] = []
    runtime = Runtime(pipe, ["main"], log=lines.append, record_path=str(mcap), rerun=("save", str(rrd)))
    if stop.startswith("Ctrl-C"):
        threading.Thread(
            target=lambda: wait_for(lambda: runtime.runners[0].ready.is_set(), 30) and runtime.stop(signal.SIGINT)
        ).start()
    code = run_within(runtime, 60, "the run did not end")
    assert code == (130 if stop.startswith("Ctrl-C") else 1), lines
    assert "nothing recorded, the run did not start" in runtime.summary(), runtime.summary()
    assert unchanged(mcap, before) and rrd.read_bytes() == earlier
    assert sorted(path.name for path in tmp_path.iterdir()) == ["p.yaml", "run.mcap", "run.rrd"]


def test_a_ctrl_c_as_a_group_says_it_is_ready_ends_the_run_as_a_ctrl_c_does(tmp_path, namespace):
    """Ctrl-C closes the session; one that came as the group declared its ready tokens raised Zenoh's "session
    closed" out of run() (the test above, once in CI). Made to come exactly then, the run ends 130, nothing kept."""
    mcap = recording(tmp_path / "run.mcap")
    before = mcap.read_bytes()
    pipe = unready(tmp_path, namespace, ANOTHER_GROUP)
    runtime = Runtime(pipe, ["main"], log=lambda line: None, record_path=str(mcap))
    session = runtime.presence.session

    class StoppedAsItDeclares:
        def liveliness(self):
            runtime.stop(signal.SIGINT)  # closes the session the tokens are declared on
            return session.liveliness()

        def __getattr__(self, name):
            return getattr(session, name)

    runtime.presence.session = StoppedAsItDeclares()
    assert run_within(runtime, 60, "the run did not end") == 130
    assert unchanged(mcap, before)


def test_the_soak_benchmark_refuses_a_series_over_a_file_it_did_not_make_at_its_start(tmp_path, capsys):
    """benchmarks/soak.py --series wrote its CSV over whatever file was there, after minutes of soak."""
    from benchmarks import soak

    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    with pytest.raises(SystemExit) as exited:
        soak.main(["--series", str(notes)])
    assert exited.value.code == 2 and notes.read_text() == "my notes\n"
    assert f"--series {notes}: exists and is not a memory series (soak's CSV)" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["recover", "view"])
def test_a_path_below_a_file_is_refused_naming_the_file(tmp_path, command):
    """flow recover and flow view -o said only "File exists" for notes.txt/x.mcap."""
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    target = notes / ("x.mcap" if command == "recover" else "x.rrd")
    result = flow(command, recording(tmp_path / "x.mcap"), *(["-o"] if command == "view" else []), target)
    assert result.returncode == 2 and one_line(result.stderr), result.stderr
    assert f"{target}: {notes} is a file, not a folder; give a path in a folder" in result.stderr
    assert notes.read_text() == "my notes\n"


@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGHUP], ids=["kill -9", "its terminal closed"])
def test_a_run_killed_before_its_sources_go_leaves_the_earlier_recording_whole(tmp_path, namespace, signum):
    """A run waiting for another group's operators is killed (kill -9, or SIGHUP: its terminal or ssh went): its
    recorder, in a process of its own, reads the end of its input as a finished run's and replaced the earlier
    recording with an empty one; told nothing of a start, it keeps nothing."""
    mcap = recording(tmp_path / "run.mcap")
    before = mcap.read_bytes()
    pipe = tmp_path / "p.yaml"
    pipe.write_text(
        f"""name: waits
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{count: 5}}, outputs: {{out: x}}}}
  - {{name: gain, type: map, group: other, inputs: {{in: x}}, outputs: {{out: y}}}}
"""
    )
    run = start("run", pipe, "--group", "main", "--record", mcap)
    try:
        assert wait_for(lambda: partial_of(mcap).exists(), 30), "the recorder never started"
    finally:
        run.send_signal(signum)
        run.communicate(timeout=30)
    assert wait_for(lambda: not partial_of(mcap).exists(), 30), "the recorder never finished"
    assert unchanged(mcap, before) and sorted(path.name for path in tmp_path.iterdir()) == ["p.yaml", "run.mcap"]


def test_a_run_that_went_replaces_the_earlier_recording_even_with_nothing_recorded(tmp_path, namespace):
    """The recording of a run whose sources went is the run's, as it said at its start, though nothing came on
    the keys it records (an external key nobody publishes): told the run went, the recorder keeps it."""
    mcap = recording(tmp_path / "run.mcap")
    pipe = tmp_path / "p.yaml"
    pipe.write_text(
        f"""name: quiet
namespace: {namespace}
external: {{{namespace}/ext: Scalar}}
record: {{path: '{mcap}', keys: [{namespace}/ext]}}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 5}}, outputs: {{out: x}}}}
"""
    )
    result = flow("run", pipe)
    assert result.returncode == 0 and "it replaces the earlier MCAP recording" in result.stderr, result.stderr
    assert "did not start" not in result.stderr and inspect(mcap).message_count == 0


def test_an_rrd_another_program_put_at_the_target_while_flow_view_wrote_is_kept(tmp_path, monkeypatch):
    """An .rrd of another program's moved to flow view's output while it converts stays, and the conversion's .rrd
    is kept beside it, said in one line (the commit's refusal went past the view's handlers: a traceback)."""
    from flowcore.viewer import convert
    from flowcore.viewer.config import RerunConfig
    from flowcore.viewer.sink import RerunError

    rrd, source, theirs = tmp_path / "views.rrd", recording(tmp_path / "x.mcap", count=50), tmp_path / "theirs.rrd"
    before = rrd_of(theirs, recording_id="someone-else")
    opened = convert.open_stream

    def opened_then_replaced(*args, **kwargs):
        stream = opened(*args, **kwargs)
        os.replace(theirs, rrd)  # while the conversion writes its partial file
        return stream

    monkeypatch.setattr(convert, "open_stream", opened_then_replaced)
    with pytest.raises(RerunError, match="someone-else") as refused:
        convert.view(source, RerunConfig(mode="save", path=str(rrd)))
    assert unchanged(rrd, before) and f"what this command wrote is whole in {partial_of(rrd)}" in str(refused.value)
    assert partial_of(rrd).stat().st_size > 0


def test_a_file_put_at_flow_recovers_or_a_screenshots_target_meanwhile_is_a_one_line_refusal(tmp_path, monkeypatch):
    """The commit's refusal of a file that came to the target went past flow recover's and the screenshot's
    handlers: a traceback (review). Each says it as its own error, the file there and the one written both kept."""
    from flowcore.recording import recovery
    from flowcore.viewer import screenshot

    source, bag = recording(tmp_path / "x.mcap", count=20), tmp_path / "saved.mcap"
    theirs, copy = ros2_bag(tmp_path / "theirs.mcap").read_bytes(), recovery.shutil.copyfileobj
    monkeypatch.setattr(recovery.shutil, "copyfileobj", lambda *args: (bag.write_bytes(theirs), copy(*args)))
    with pytest.raises(RecordingError, match="rosbag2.*it was put there while this command wrote"):
        recovery.recover(source, bag)
    assert unchanged(bag, theirs)

    from PIL import Image

    figure, rrd = tmp_path / "figure.png", tmp_path / "x.rrd"
    rrd_of(rrd)
    monkeypatch.setattr(screenshot, "vulkan_drivers", lambda: True)
    monkeypatch.setattr(
        screenshot,
        "_render",
        lambda rrd_path, png, *args: (Image.new("RGB", (4, 4)).save(figure), png.write_bytes(b"rendered")),
    )
    with pytest.raises(screenshot.ScreenshotError, match="no Software text.*it was put there while this command"):
        screenshot.screenshot(rrd, figure)
    assert Image.open(figure).size == (4, 4)


def test_an_rrd_that_fails_at_its_last_write_leaves_the_earlier_one_whole(tmp_path):
    """Rerun writes the .rrd on a thread of its own, and says that it failed (a full disk) only at the last flush:
    flow view renamed the .rrd cut short over the earlier one all the same, and ended in a traceback."""
    rrd = tmp_path / "views.rrd"
    earlier = rrd_of(rrd)
    source = recording(tmp_path / "x.mcap", count=200_000)
    result = flow("view", source, "-o", rrd, timeout=120, preexec_fn=no_bigger_files_than(500_000))
    assert result.returncode == 2 and f"{rrd}: the .rrd could not be written whole" in result.stderr, result.stderr
    assert "Traceback" not in result.stderr and rrd.read_bytes() == earlier
    assert "nothing is left of it" in result.stderr and not partial_of(rrd).exists()  # the recording holds it all


@pytest.mark.parametrize(
    "signum, said",
    [(signal.SIGINT, "Ctrl-C"), (signal.SIGTERM, "SIGTERM"), (signal.SIGHUP, "SIGHUP (its terminal closed)")],
    ids=["Ctrl-C", "SIGTERM", "its terminal closed"],
)
def test_flow_view_stopped_by_ctrl_c_says_so_and_leaves_the_earlier_rrd_alone(tmp_path, signum, said):
    """Ctrl-C while flow view converts: it ended in a traceback and left VIEWS.rrd.partial, a half conversion
    that the recording it came from holds whole; it says it stopped, exits 130, and leaves the folder as it was.
    SIGTERM (timeout, a CI's cancel) and SIGHUP killed it, the partial left behind: they stop it as Ctrl-C does."""
    rrd = tmp_path / "views.rrd"
    earlier = rrd_of(rrd)
    source = recording(tmp_path / "x.mcap", count=1_500_000)
    view = start("view", source, "-o", rrd)
    try:
        assert wait_for(lambda: partial_of(rrd).exists(), 60), "the conversion never began"
        view.send_signal(signum)
        _, err = view.communicate(timeout=60)
    finally:
        view.kill()
    assert view.returncode == 128 + signum and err.splitlines()[-1] == f"flow view: stopped by {said}", err
    assert rrd.read_bytes() == earlier and sorted(path.name for path in tmp_path.iterdir()) == [
        "views.rrd",
        "x.mcap",
    ]


@pytest.mark.parametrize("content, said", [(b"garbage\n", "it does not begin as one"), (b"", "empty")])
def test_a_screenshot_of_a_file_that_is_not_an_rrd_is_refused_at_once(tmp_path, content, said):
    """The headless viewer drew nothing of it, and the screenshot waited its 120 s, then blamed a slow machine."""
    (tmp_path / "g.rrd").write_bytes(content)
    result = flow("view", tmp_path / "g.rrd", "--screenshot", tmp_path / "g.png", timeout=30)
    assert result.returncode == 1 and f"g.rrd: not a Rerun .rrd ({said})" in result.stderr, result.stderr
    assert sorted(path.name for path in tmp_path.iterdir()) == ["g.rrd"]


def test_a_screenshot_stopped_by_sigterm_leaves_no_picture_and_no_viewer(tmp_path):
    """SIGTERM (timeout, a CI's cancel) killed flow view --screenshot: its hidden picture stayed, and the headless
    viewer, in a session of its own, ran on for ever; they go as on Ctrl-C."""
    source = recording(tmp_path / "x.mcap", count=2000)
    assert flow("view", source, "-o", tmp_path / "x.rrd").returncode == 0
    shot = start("view", tmp_path / "x.rrd", "--screenshot", tmp_path / "x.png")
    try:
        assert wait_for(lambda: list(tmp_path.glob(".x.png.*")), 60), "the screenshot never began"
        assert wait_for(lambda: _viewers_of(tmp_path / "x.rrd"), 60), "no viewer started"
        shot.send_signal(signal.SIGTERM)
        _, err = shot.communicate(timeout=60)
    finally:
        shot.kill()
    assert shot.returncode == 143 and err.splitlines()[-1] == "flow view: stopped by SIGTERM", err
    assert sorted(path.name for path in tmp_path.iterdir()) == ["x.mcap", "x.rrd"] and not _viewers_of(tmp_path)


def _viewers_of(path: Path) -> list[int]:
    """The headless viewers (not zombies) whose command line names ``path``."""
    found = []
    for proc in Path("/proc").iterdir():
        try:
            command = (proc / "cmdline").read_bytes().decode(errors="replace")
            state = (proc / "stat").read_text().rpartition(")")[2].split()[0]
            if "--headless" in command and str(path) in command and state != "Z":
                found.append(int(proc.name))
        except (OSError, ValueError):
            continue
    return found


def test_a_ctrl_c_while_the_views_stream_is_made_leaves_no_half_made_stream(tmp_path, monkeypatch):
    """A Ctrl-C that lands inside Rerun's RecordingStream constructor left a half-made stream, whose finaliser
    printed a traceback under flow view's one line; it is raised once the stream is whole, the .rrd begun given up."""
    import gc

    import rerun as rr

    from flowcore.viewer import sink
    from flowcore.viewer.config import RerunConfig

    class CtrlCInside(rr.RecordingStream):
        def __init__(self, *args, **kwargs):
            signal.raise_signal(signal.SIGINT)  # its handler runs here, before the stream is made
            super().__init__(*args, **kwargs)

    unraisable = []
    monkeypatch.setattr(sys, "unraisablehook", unraisable.append)
    monkeypatch.setattr(sink.rr, "RecordingStream", CtrlCInside)
    rrd = tmp_path / "views.rrd"
    held = signal.signal(signal.SIGINT, signal.default_int_handler)  # Python's, also where a shell's & ignores SIGINT
    try:
        with pytest.raises(KeyboardInterrupt):
            sink.open_stream(RerunConfig(path=str(rrd)), "views")
    finally:
        signal.signal(signal.SIGINT, held)
    gc.collect()
    assert unraisable == [] and list(tmp_path.iterdir()) == []
