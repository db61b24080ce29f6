"""A model's weights file (``torch.save``'s zip archive), written as flowcore writes every file: never over one of
the command's inputs, never over a file it did not make (an earlier model's weights that flowcore saved are replaced:
that is what training does; a user's own ``torch.save`` file is not), through a temporary file beside the target
renamed over it once complete (:mod:`flowcore.files`). Every state :func:`save_weights` writes carries
:data:`MARK`, which tells it from another program's weights; :func:`load_weights` reads it back, refusing another
model's.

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
>>> torch.save({"w": torch.zeros(2)}, folder / "theirs.pt")
>>> try:
...     save_weights({"w": torch.ones(2)}, folder / "theirs.pt")
... except WriteRefused as error:
...     print(str(error).split("(", 2)[2][:44])
its state has no 'written_by': 'flowcore' in
"""

from __future__ import annotations

import io
import os
import zipfile
from pathlib import Path
from typing import Mapping

from flowcore import InputError
from flowcore.files import BEFORE_MARKS, Kind, Output, WriteRefused, check

MARK = ("written_by", "flowcore")  # the key and value that every state save_weights writes holds, last


def _not_ours(path: Path) -> str | None:
    """Why ``path``, a zip archive, is not weights that :func:`save_weights` wrote; None where it is."""
    if not _written_by_torch(path):
        return "a zip archive that torch.save did not write"
    import torch

    try:  # mapped, not read: a large state is not copied to look at one key
        state = torch.load(path, weights_only=True, map_location="cpu", mmap=True)
    except Exception as error:  # torch's UnpicklingError, RuntimeError: not ours to say more of
        return f"torch cannot read it: {str(error).splitlines()[0]}"
    if isinstance(state, dict) and state.get(MARK[0]) == MARK[1]:
        return None
    return f"its state has no {MARK[0]!r}: {MARK[1]!r} in it, as every model flowcore saves has; {BEFORE_MARKS}"


WEIGHTS = Kind("PyTorch weights file (torch.save's archive)", b"PK\x03\x04", False, ".pt", not_ours=_not_ours)


def check_weights(path, inputs: Mapping[str, object] | None = None) -> Path:
    """``path`` as a Path once weights may be written there (:func:`flowcore.files.check`: no file but weights
    that flowcore saved, :data:`MARK`); else WriteRefused. ``inputs``: the command's inputs,
    described (``{"run.mcap": "the recording trained on"}``). A folder that cannot be written is refused too."""
    target = check(path, WEIGHTS, inputs)
    folder = next(parent for parent in target.absolute().parents if parent.is_dir())
    if not os.access(folder, os.W_OK):  # told before the training, not after it
        raise WriteRefused(f"{path}: {folder} cannot be written (read-only, or not yours); give another path")
    return target


def save_weights(state: dict, path, inputs: Mapping[str, object] | None = None) -> Path:
    """Write ``state`` and :data:`MARK` with torch.save to ``path`` (checked by :func:`check_weights`), the same
    bytes for the same state: the archive is named after no file."""
    import torch  # only what writes weights needs torch

    target = check_weights(path, inputs)
    buffer = io.BytesIO()  # torch.save names the archive after a file; a buffer's is always "archive"
    torch.save({**state, MARK[0]: MARK[1]}, buffer)
    with Output(target, WEIGHTS) as output:
        output.file.write(buffer.getvalue())
    return target


def readable_weights(path, saved_by: str) -> str:
    """``path`` where it is weights of torch.save's, else :class:`~flowcore.InputError` (a ValueError, as a parameter's
    validator raises) saying what it is and what to give (a model ``saved_by``, ``INDCNN.save``): an operator's
    ``weights`` parameter, checked with the pipeline, before it runs."""
    where = Path(path)
    if not where.is_file():
        what = "is a folder" if where.is_dir() else "no such file"
        raise InputError(f"{path}: {what}; give a model saved by {saved_by}")
    if not _written_by_torch(where):
        raise InputError(f"{path}: not a model saved by {saved_by} (not torch.save's archive)")
    return path


def load_weights(path, saved_by: str, keys: tuple[str, ...]) -> dict:
    """The state a model's ``saved_by`` (``INDCNN.save``) wrote to ``path``, read with torch.load's ``weights_only``
    (no code in the file runs); ValueError naming the file where it is not such a state: not torch.save's, one
    torch cannot read, or one without ``keys`` (another model's). It is an :class:`~flowcore.InputError`: a run
    that meets it says so in a line, not as a bug."""
    import torch  # only what reads weights needs torch

    readable_weights(path, saved_by)
    try:
        state = torch.load(path, weights_only=True)
    except Exception as error:  # torch's UnpicklingError and RuntimeError; its advice to load unsafely is not ours
        raise InputError(
            f"{path}: not a model saved by {saved_by} (torch cannot read it: {str(error).splitlines()[0]})"
        ) from None
    missing = [key for key in keys if not (isinstance(state, dict) and key in state)]
    if missing:
        raise InputError(f"{path}: not a model saved by {saved_by} (it has no {', '.join(missing)}: another model's)")
    return state


def _written_by_torch(path: Path) -> bool:
    try:
        with zipfile.ZipFile(path) as archive:
            return any(name.endswith("/data.pkl") for name in archive.namelist())
    except zipfile.BadZipFile:
        return False
