"""Pictures of .rrd files without a display or a browser: the Rerun viewer's own headless mode.

``rerun --headless`` renders through Vulkan. The .rrd is named on the command line: the viewer opens it through its
catalog, which reads the file's index at once and fetches the chunks as the views ask for them. Given on standard
input instead, the whole file goes through the viewer's input channel, which stalls on a recording of about
100 MB (docs/rerun.md, "Pictures without a display"). The pictures are taken through the viewer's control API
(``rerun.Viewer``) once it has the recording (nothing left loading, every timeline's end the same on three looks
in a row), again and again until three in a row are the same: the views have fetched what they draw.
``--screenshot-to`` alone takes one after the first frames (plots cut short, or flat). On a machine without a
GPU, Mesa's software driver (lavapipe, Debian package ``mesa-vulkan-drivers``) does it (the GL fallback crashes).
``RUST_LOG=error`` keeps the viewer's notices off the picture and a private ``XDG_RUNTIME_DIR`` its warnings off
the terminal. The viewer plays a file it opens from its start; told to follow the data (a blueprint has no play
state), it shows the end of the recording, and so does the picture.
"""

from __future__ import annotations

import glob
import io
import itertools
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import flowcore
from flowcore import files

INSTALL_HINT = (
    "install a Vulkan driver: on Debian/Ubuntu `apt-get install mesa-vulkan-drivers` (software rendering, no GPU "
    "needed), or your GPU vendor's Vulkan driver"
)
_ICD_FOLDERS = (
    "/usr/share/vulkan/icd.d",
    "/etc/vulkan/icd.d",
    "/usr/local/share/vulkan/icd.d",
    "~/.local/share/vulkan/icd.d",
)


class ScreenshotError(RuntimeError):
    """The viewer cannot render here (no Vulkan driver, no rerun executable) or did not write the picture."""


def vulkan_drivers() -> list[str]:
    """The Vulkan driver manifests the loader would find (VK_DRIVER_FILES / VK_ICD_FILENAMES or the usual folders)."""
    listed = os.environ.get("VK_DRIVER_FILES") or os.environ.get("VK_ICD_FILENAMES")
    if listed:
        return [path for path in listed.split(os.pathsep) if Path(path).is_file()]
    return sorted(path for folder in _ICD_FOLDERS for path in glob.glob(os.path.expanduser(folder) + "/*.json"))


def rerun_executable() -> str:
    """The ``rerun`` command that came with rerun-sdk (beside this Python first, then on PATH)."""
    beside = Path(sys.executable).parent / "rerun"
    found = str(beside) if beside.is_file() else shutil.which("rerun")
    if found is None:
        raise ScreenshotError("the rerun command is not installed; it comes with the rerun-sdk package")
    return found


def check_target(png_path, inputs: dict[str, str]) -> Path:
    """``png_path`` once a screenshot may be written there (:func:`flowcore.files.check`: none of ``inputs``, no
    folder, no file other than a PNG); ScreenshotError says why not."""
    try:
        return files.check(png_path, files.PNG, inputs, what="--screenshot")
    except files.WriteRefused as error:
        raise ScreenshotError(str(error)) from None


def screenshot(
    rrd_path,
    png_path,
    *,
    width: int = 1600,
    height: int = 900,
    timeout_s: float = 120.0,
    inputs: dict[str, str] | None = None,
) -> Path:
    """Render ``rrd_path`` as the viewer shows it (its blueprint, the end of the data) into ``png_path``.

    The picture is written beside ``png_path`` and renamed over it once whole; ``png_path`` is never ``rrd_path``
    or one of ``inputs`` (path -> what it is), nor a file other than a PNG (:mod:`flowcore.files`)."""
    rrd_path = Path(rrd_path)
    png_path = check_target(png_path, {str(rrd_path): "the .rrd it pictures", **(inputs or {})})
    if not rrd_path.is_file():
        raise ScreenshotError(f"{rrd_path}: no such .rrd file")
    empty = not rrd_path.stat().st_size
    if empty or not files.is_kind(rrd_path, files.RRD):  # else the viewer waits, drawing nothing
        raise ScreenshotError(
            f"{rrd_path}: not a Rerun .rrd ({'empty' if empty else 'it does not begin as one'}); give one that "
            f"`flow view` or Rerun wrote"
        )
    if not vulkan_drivers():
        raise ScreenshotError(f"no Vulkan driver to render {rrd_path} without a display; {INSTALL_HINT}")
    try:
        with files.Output(png_path, files.PNG) as picture:
            _render(rrd_path, picture.path, width, height, timeout_s)
            if not picture.path.stat().st_size:
                raise ScreenshotError(f"the viewer did not write {png_path}")
    except files.WriteRefused as error:  # a file not flowcore's came to png_path meanwhile: both kept
        raise ScreenshotError(str(error)) from None
    return png_path


def _render(rrd_path: Path, png_path: Path, width: int, height: int, timeout_s: float) -> None:
    """Run the headless viewer on ``rrd_path`` and have it write ``png_path`` once it holds everything."""
    port = _free_port()
    command = [
        rerun_executable(),
        "--headless",
        "--bind",
        "127.0.0.1",
        "--port",
        str(port),
        "--window-size",
        f"{width}x{height}",
        str(rrd_path.resolve()),
    ]
    deadline = time.monotonic() + timeout_s
    with tempfile.TemporaryDirectory(prefix="rerun-runtime-") as runtime_dir, tempfile.TemporaryFile("w+") as output:
        os.chmod(runtime_dir, 0o700)
        environment = {**os.environ, "RUST_LOG": "error", "XDG_RUNTIME_DIR": runtime_dir}
        # A session of its own: the rerun command may be a wrapper that starts the viewer as its child, and both go.
        viewer = subprocess.Popen(
            command, stdin=subprocess.DEVNULL, env=environment, stdout=output, stderr=output, start_new_session=True
        )
        try:
            client = _when_loaded(viewer, f"rerun+http://127.0.0.1:{port}/relay", deadline)
            client.set_time(play_state="following")  # the end of the data, not the start it plays from
            _settled_picture(client, Path(runtime_dir), png_path, deadline)
        except TimeoutError:
            raise ScreenshotError(
                f"the viewer had not drawn all of {rrd_path} ({rrd_path.stat().st_size / 1e6:.0f} MB) within "
                f"{timeout_s:.0f} s (still loading, or its picture still changing): with no GPU (Mesa's software "
                f"Vulkan) every frame is drawn on the CPU, so a long recording on a busy machine takes longer; open it "
                f"with `rerun {rrd_path}`"
            ) from None
        except Exception as error:  # the viewer ended (no adapter) or refused the request
            output.seek(0)
            raise ScreenshotError(
                f"the viewer failed to render {rrd_path} ({error}); if it says no adapter or driver: "
                f"{INSTALL_HINT}\n{output.read().strip()[-2000:]}"
            ) from None
        finally:
            os.killpg(viewer.pid, signal.SIGKILL)
            viewer.wait()


def _settled_picture(client, folder: Path, png_path: Path, deadline: float, same_in_a_row: int = 3) -> None:
    """Take pictures into ``folder`` until ``same_in_a_row`` of them are the same, and copy that one to
    ``png_path``; TimeoutError at ``deadline``."""
    last, same = None, 0
    for index in itertools.count():
        if time.monotonic() > deadline:
            raise TimeoutError
        shot = folder / f"shot{index % 2}.png"
        client.save_screenshot(str(shot))
        picture = shot.read_bytes()
        same = same + 1 if picture == last else 1
        last = picture
        if same >= same_in_a_row:
            png_path.write_bytes(_marked(picture))
            return
        time.sleep(0.5)


def _marked(picture: bytes) -> bytes:
    """``picture``, a PNG, with the ``Software`` text that tells a picture flowcore wrote (:func:`flowcore.files.check`
    replaces no other PNG)."""
    from PIL import Image, PngImagePlugin

    text = PngImagePlugin.PngInfo()
    text.add_text("Software", f"{files.PNG_SOFTWARE} {flowcore.__version__}")
    marked = io.BytesIO()
    with Image.open(io.BytesIO(picture), formats=["PNG"]) as image:
        image.save(marked, format="PNG", pnginfo=text)
    return marked.getvalue()


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _when_loaded(viewer: subprocess.Popen, url: str, deadline: float):
    """A client of the viewer at ``url`` once it holds all of its input (see the module's docstring)."""
    from rerun import Viewer

    seen, same = None, 0
    while same < 3:
        if time.monotonic() > deadline:
            raise TimeoutError
        if viewer.poll() is not None:
            raise RuntimeError(f"it exited with status {viewer.returncode}")
        try:
            state = Viewer(url).get_state()
        except Exception:  # not listening yet
            time.sleep(0.2)
            continue
        ends = [[(timeline.name, timeline.end) for timeline in recording.timelines] for recording in state.recordings]
        same = same + 1 if ends == seen and ends and not state.loading else 0
        seen = ends
        time.sleep(0.5)
    return Viewer(url)
