"""Pictures of .rrd files without a display or a browser: the Rerun viewer's own headless mode.

``rerun --headless --screenshot-to`` renders through Vulkan. The .rrd goes in on standard input: a file named on
the command line is opened through the viewer's catalog, which fetches chunks only as views ask for them, and the
picture is taken before they arrive (empty plots, "Loading..." logs). on a machine without a GPU, Mesa's software driver
(lavapipe, Debian package ``mesa-vulkan-drivers``) does it (the GL fallback crashes).
``RUST_LOG=error`` keeps the viewer's notices off the picture and a private ``XDG_RUNTIME_DIR`` its warnings off
the terminal; the blueprint's time panel follows the data (``play_state: following``), so the picture shows the
end of the recording.
"""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

INSTALL_HINT = (
    "install a Vulkan driver: on Debian/Ubuntu `apt-get install mesa-vulkan-drivers` (software rendering, no GPU "
    "needed), or your GPU vendor's Vulkan driver"
)
_ICD_FOLDERS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d",
                "~/.local/share/vulkan/icd.d")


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


def screenshot(rrd_path, png_path, *, width: int = 1600, height: int = 900, timeout_s: float = 120.0) -> Path:
    """Render ``rrd_path`` as the viewer shows it (its blueprint, the end of the data) into ``png_path``."""
    rrd_path, png_path = Path(rrd_path), Path(png_path)
    if not rrd_path.is_file():
        raise ScreenshotError(f"{rrd_path}: no such .rrd file")
    if not vulkan_drivers():
        raise ScreenshotError(f"no Vulkan driver to render {rrd_path} without a display; {INSTALL_HINT}")
    png_path.parent.mkdir(parents=True, exist_ok=True)
    png_path.unlink(missing_ok=True)
    command = [rerun_executable(), "--headless", "--bind", "127.0.0.1", "--port", "auto",
               "--window-size", f"{width}x{height}", "--screenshot-to", str(png_path), "-"]
    with tempfile.TemporaryDirectory(prefix="rerun-runtime-") as runtime_dir, open(rrd_path, "rb") as rrd:
        os.chmod(runtime_dir, 0o700)
        environment = {**os.environ, "RUST_LOG": "error", "XDG_RUNTIME_DIR": runtime_dir}
        try:
            done = subprocess.run(command, stdin=rrd, env=environment, capture_output=True, text=True,
                                  timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise ScreenshotError(f"the viewer did not render {rrd_path} within {timeout_s:.0f} s") from None
    if done.returncode != 0 or not png_path.is_file():
        output = (done.stderr or done.stdout).strip()[-2000:]
        raise ScreenshotError(
            f"the viewer failed to render {rrd_path} (exit status {done.returncode}); if it says no adapter or "
            f"driver: {INSTALL_HINT}\n{output}"
        )
    return png_path
