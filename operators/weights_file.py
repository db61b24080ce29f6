"""A model's weights file (``torch.save``'s zip archive), written as flowcore writes every file: never over one of
the command's inputs, never over a file that is not such weights (an earlier model's weights are replaced: that is
what training does), through a temporary file beside the target renamed over it once complete
(:mod:`flowcore.files`).

>>> import tempfile, torch
>>> folder = Path(tempfile.mkdtemp())
>>> (folder / "notes.pt").write_text("mine")
4
>>> try:
...     save_weights({"w": torch.zeros(2)}, folder / "notes.pt")
... except WriteRefused as error:
...     print(str(error).split(": ", 1)[1][:42])
exists and is not a PyTorch weights file (
>>> save_weights({"w": torch.zeros(2)}, folder / "model.pt").name
'model.pt'
"""

from __future__ import annotations

import io
import os
import zipfile
from pathlib import Path
from typing import Mapping

from flowcore.files import Kind, Output, WriteRefused, check

WEIGHTS = Kind("PyTorch weights file (torch.save's archive)", b"PK\x03\x04", False, ".pt")


def check_weights(path, inputs: Mapping[str, object] | None = None) -> Path:
    """``path`` as a Path once weights may be written there (:func:`flowcore.files.check`; a zip archive that
    torch.save did not write is not weights either); else WriteRefused. ``inputs``: the command's inputs,
    described (``{"run.mcap": "the recording trained on"}``). A folder that cannot be written is refused too."""
    target = check(path, WEIGHTS, inputs)
    if target.is_file() and target.stat().st_size and not _written_by_torch(target):
        raise WriteRefused(
            f"{path}: exists and is a zip archive that torch.save did not write (flowcore writes over "
            f"no file it did not make); give another path, or move that file away first"
        )
    folder = next(parent for parent in target.absolute().parents if parent.is_dir())
    if not os.access(folder, os.W_OK):  # told before the training, not after it
        raise WriteRefused(f"{path}: {folder} cannot be written (read-only, or not yours); give another path")
    return target


def save_weights(state: dict, path, inputs: Mapping[str, object] | None = None) -> Path:
    """Write ``state`` with torch.save to ``path`` (checked by :func:`check_weights`), the same bytes for the same
    state: the archive is named after no file."""
    import torch  # only what writes weights needs torch

    target = check_weights(path, inputs)
    buffer = io.BytesIO()  # torch.save names the archive after a file; a buffer's is always "archive"
    torch.save(state, buffer)
    with Output(target, WEIGHTS) as output:
        output.file.write(buffer.getvalue())
    return target


def _written_by_torch(path: Path) -> bool:
    try:
        with zipfile.ZipFile(path) as archive:
            return any(name.endswith("/data.pkl") for name in archive.namelist())
    except zipfile.BadZipFile:
        return False
