"""A user's files are never destroyed: the one guard of every command that writes a file.

Every writer of flowcore (the recorder, the Rerun .rrd of a run or of ``flow view``, a screenshot, ``flow
recover``) asks :func:`check` first and writes through :class:`Output`. The rules:

- never over one of the command's own inputs (the same file, by path or by inode: a hard link, a symlink);
- never over an existing file of another kind than the command writes (told by the file's first bytes, not its
  name), nor over one of the same kind that flowcore did not write, as the file itself says (:attr:`Kind.not_ours`):
  an MCAP recording replaces only a recording whose header names flowcore as its writer (a ROS 2 bag, a Foxglove
  file is never replaced), an .rrd only one whose recording id flowcore gave (:func:`rrd_recording_id`), a PNG only
  one whose ``Software`` text says flowcore (:data:`PNG_SOFTWARE`); an empty file holds nothing to lose; a YAML, a
  script, anything else is refused, named, with what to do;
- never into a folder named as the file (``--record out/``): the file's name is asked for; nor below a file
  (``notes.txt/run.mcap``);
- the bytes go to a temporary file beside the target, renamed over it only once complete, so a write that fails
  or is interrupted leaves the earlier file whole.

A recording that is streamed (the recorder's MCAP, a run's .rrd) is written to ``TARGET.partial``, held with an
exclusive lock while it is written: a second command writing the same target at the same time is refused at its
start, and a run killed outright (kill -9 of the recorder itself) leaves its partial recording there, readable by
``flow recover TARGET.partial TARGET``. Such a leftover MCAP is never written over: the next recording to that
target is refused until it is recovered or removed, and a ``TARGET.partial`` that flowcore did not leave there (a
link, a hard link, a file of another kind) is never written through. Other outputs (a screenshot, a recovered
file) go to a hidden temporary file beside the target, removed if the write fails.

A target that is a device or a pipe (``/dev/null``, ``/dev/stdout``) is written in place: it cannot be renamed over.

>>> import tempfile
>>> folder = Path(tempfile.mkdtemp())
>>> (folder / "run.yaml").write_text("name: run")
9
>>> try:
...     check(folder / "run.yaml", MCAP)
... except WriteRefused as error:
...     print(str(error).split(": ", 1)[1][:35])
exists and is not an MCAP recording
>>> with Output(check(folder / "run.mcap", MCAP), MCAP) as output:
...     _ = output.file.write(b"\\x89MCAP0\\r\\n")
>>> sorted(path.name for path in folder.iterdir())
['run.mcap', 'run.yaml']
"""

from __future__ import annotations

import errno
import fcntl
import io
import os
import shutil
import stat
import tempfile
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Header


class WriteRefused(Exception):
    """A command would write over one of its inputs, over a file it did not make, or where another writes now."""

    kept: Path | None = None
    """Refused as it was to be renamed over its target (:meth:`Output.commit`): where what was written is kept."""


@dataclass(frozen=True)
class Kind:
    """What a command writes: what messages call it (``noun``, after ``article``), the bytes such a file starts
    with, whether it streams (a recording written as it arrives, whose ``.partial`` is kept when cut short), its
    suffix, and ``not_ours``: why a file of this kind (not empty) is not one flowcore wrote, in words, or None where
    flowcore wrote it, as the file itself says (a mark flowcore puts in each one it writes); a kind without it
    replaces any file of its kind.

    >>> MCAP.name, MCAP.noun
    ('an MCAP recording', 'MCAP recording')
    """

    noun: str
    magic: bytes
    streamed: bool
    suffix: str
    article: str = "a"
    not_ours: Callable[[Path], str | None] | None = None

    @property
    def name(self) -> str:
        """The noun with its article: "an MCAP recording"."""
        return f"{self.article} {self.noun}"


PARTIAL = ".partial"
_HEADER_READ = 1 << 20  # the most of an MCAP file's header record read for its library
RRD_MARK = "flowcore-"  # how the recording id of every .rrd flowcore writes begins
PNG_SOFTWARE = "flowcore"  # how the PNG ``Software`` text (a keyword of the PNG standard) of flowcore's pictures begins


def _mcap_not_ours(path: Path) -> str | None:
    """An MCAP file whose header names another library than flowcore (an MCAP file cut inside its header says
    nothing, and holds no message: it may be replaced)."""
    writer = mcap_writer(path)
    if writer is None or writer.startswith("flowcore"):
        return None
    if writer == UNREADABLE_HEADER:
        return f"it begins with {UNREADABLE_HEADER}, so no writer is named"
    return f"its header names {writer!r} as its writer: a ROS 2 bag, a Foxglove file"


BEFORE_MARKS = "a picture, an .rrd, a sweep's table or weights that flowcore wrote before 2026-12-25 carries no mark"


def _png_not_ours(path: Path) -> str | None:
    software = png_software(path)
    if software is not None and software.startswith(PNG_SOFTWARE):
        return None
    said = f"its Software text is {software!r}" if software else "it has no Software text saying flowcore"
    return f"{said}; {BEFORE_MARKS}"


def _rrd_not_ours(path: Path) -> str | None:
    recording_id = rrd_recording_id_of(path)
    if recording_id is not None and recording_id.startswith(RRD_MARK):
        return None
    if recording_id is None:
        return "Rerun cannot read a recording in it"
    return f"its recording id {recording_id!r} does not begin {RRD_MARK!r}; {BEFORE_MARKS}"


MCAP = Kind("MCAP recording", b"\x89MCAP", True, ".mcap", "an", _mcap_not_ours)
RRD = Kind("Rerun .rrd", b"RRF", True, ".rrd", not_ours=_rrd_not_ours)
PNG = Kind("PNG picture", b"\x89PNG\r\n\x1a\n", False, ".png", not_ours=_png_not_ours)
RECOVERED = Kind("MCAP recording", b"\x89MCAP", False, ".mcap", "an", _mcap_not_ours)  # flow recover: written at once


def png_software(path: Path) -> str | None:
    """A PNG file's ``Software`` text (what wrote it, where its writer says); None where it has none, or is no
    whole PNG."""
    import warnings

    from PIL import Image, UnidentifiedImageError

    try:
        with warnings.catch_warnings():  # a picture of many pixels: its text is read, not its pixels
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path, formats=["PNG"]) as picture:
                software = picture.info.get("Software")
    except (UnidentifiedImageError, OSError, SyntaxError, Image.DecompressionBombError):  # cut short, damaged, huge
        return None
    return software if isinstance(software, str) else None


def rrd_recording_id_of(path: Path) -> str | None:
    """The recording id of an .rrd file's first recording, by Rerun's own reader (its footer, else a scan of a file
    cut short); None where Rerun reads none."""
    import warnings

    from rerun.chunk import RrdReader

    try:
        with warnings.catch_warnings():  # a file without its footer (cut short) is read by a scan: no warning needed
            warnings.simplefilter("ignore")
            stores = RrdReader(path).recordings()
    except (RuntimeError, OSError):
        return None
    return stores[0].recording_id if stores else None


def rrd_recording_id() -> str:
    """A new recording id for a Rerun stream that flowcore saves: unique (a run's views never merge with another's
    in a viewer), and marked, so :func:`check` tells an .rrd flowcore wrote from one that a user's script wrote.

    >>> rrd_recording_id().startswith(RRD_MARK), rrd_recording_id() != rrd_recording_id()
    (True, True)
    """
    return RRD_MARK + uuid.uuid4().hex


def partial_of(target) -> Path:
    """Where a streamed recording to ``target`` is written until it is complete."""
    target = Path(target)
    return target.with_name(target.name + PARTIAL)


_MOVE_IT = "; give another path, or move that file away first"


def check(target, kind: Kind, inputs: Mapping[str, object] | None = None, *, what: str = "") -> Path:
    """``target`` as a Path, once it is safe for a command that writes ``kind`` to write it; else WriteRefused.

    Parameters: ``target`` the path as the user gave it (a trailing ``/`` is kept: it names a folder); ``kind`` what
    is written; ``inputs`` the command's inputs, described (``{"pipeline.yaml": "the pipeline run"}``); ``what``
    the flag or section that named the target, to start the message with (``--record``).
    """
    said = f"{what} {target}" if what else str(target)
    text = os.fspath(target)
    path = Path(text)
    if text.endswith(("/", os.sep)) or path.is_dir():
        raise WriteRefused(f"{said}: is a folder; name the file to write in it, e.g. {path / ('NAME' + kind.suffix)}")
    above = next((parent for parent in path.parents if os.path.lexists(parent)), None)
    if above is not None and not above.is_dir():
        raise WriteRefused(f"{said}: {above} is a file, not a folder; give a path in a folder")
    for source, description in (inputs or {}).items():
        if _same(path, Path(source)):
            raise WriteRefused(
                f"{said}: is {description} ({source}); this command never writes over its own "
                f"input: give another path to write"
            )
    if path.is_symlink() and not path.exists():
        raise WriteRefused(
            f"{said}: is a link to {os.readlink(path)}, which does not exist (flowcore writes over no file it did not "
            f"make); give another path, or remove the link first"
        )
    if path.exists():
        mode = path.stat().st_mode
        if not stat.S_ISREG(mode):
            if stat.S_ISCHR(mode) or stat.S_ISFIFO(mode):
                return path  # a device or a pipe: written in place
            raise WriteRefused(f"{said}: exists and is not a file; give the path of a file to write")
        if not is_kind(path, kind):
            raise WriteRefused(
                f"{said}: exists and is not {kind.name} (flowcore writes over no file it did not make){_MOVE_IT}"
            )
        if not_ours := _not_ours(path, kind):
            raise WriteRefused(
                f"{said}: exists and is {kind.name} that flowcore did not write ({not_ours}; flowcore writes over no "
                f"file it did not make){_MOVE_IT}"
            )
    return path


UNREADABLE_HEADER = "an MCAP header that cannot be read"  # what mcap_writer says of one: no writer it can name


def mcap_writer(path: Path) -> str | None:
    """The library an MCAP file's header names (``flowcore 0.1.0``, ``rosbag2``...): what wrote it; None where the
    file ends before a whole header record after its magic (a file cut inside it, which holds no message);
    :data:`UNREADABLE_HEADER` where the record is there and does not read as a header (another opcode, a length past
    ``_HEADER_READ``, fields that do not decode): no file flowcore wrote."""
    with open(path, "rb") as file:
        head = file.read(8 + 9)  # the magic (\x89MCAP0\r\n), then the header record's opcode and length
        if len(head) < 17:
            return None
        if head[8] != Opcode.HEADER:
            return UNREADABLE_HEADER
        length = int.from_bytes(head[9:17], "little")
        if length > _HEADER_READ:
            return UNREADABLE_HEADER
        body = file.read(length)
    if len(body) != length:  # cut inside its header
        return None
    try:
        return Header.read(ReadDataStream(io.BytesIO(body))).library
    except (McapError, UnicodeDecodeError):
        return UNREADABLE_HEADER


def replaces(target) -> bool:
    """Whether writing ``target`` replaces an earlier file (what a command says at its start)."""
    path = Path(target)
    return path.is_file() and path.stat().st_size > 0


def replaced_note(target, kind: Kind) -> str:
    """What a command that writes ``kind`` to ``target`` adds to the line saying so at its start: that it replaces
    the earlier file there once complete (:func:`replaces`), else nothing.

    >>> import tempfile
    >>> earlier = Path(tempfile.mkdtemp(), "run.mcap")
    >>> replaced_note(earlier, MCAP)
    ''
    >>> _ = earlier.write_bytes(MCAP.magic)
    >>> replaced_note(earlier, MCAP)
    '; it replaces the earlier MCAP recording there once complete'
    """
    return f"; it replaces the earlier {kind.noun} there once complete" if replaces(target) else ""


def _umask() -> int:
    """The process's umask, read without changing it (Linux's /proc), else by setting it and back."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def mode_for(target: Path) -> int:
    """The permissions a file written to ``target`` gets: those of the file it replaces, else what a plain
    ``open(target, "w")`` would give (0o666 less the umask), so a recording is as readable as any file the user
    writes."""
    try:
        return stat.S_IMODE(os.stat(target).st_mode)
    except FileNotFoundError:
        return 0o666 & ~_umask()


def _same(path: Path, other: Path) -> bool:
    try:
        return os.path.samefile(path, other)
    except OSError:  # one of them does not exist: compare where they would be
        return path.resolve() == other.resolve()


def is_kind(path: Path, kind: Kind) -> bool:
    """Whether ``path`` holds what ``kind`` writes (by its first bytes), or nothing at all."""
    with open(path, "rb") as file:
        return _holds(file.read(len(kind.magic)), kind)


def ours(path: Path, kind: Kind) -> bool:
    """Whether ``path`` holds what ``kind`` writes, as flowcore wrote it (:attr:`Kind.not_ours`), or nothing at all:
    a file a command that writes ``kind`` may replace."""
    return is_kind(path, kind) and _not_ours(path, kind) is None


def _not_ours(path: Path, kind: Kind) -> str | None:
    """Why ``path``, a file of ``kind``, is not one flowcore wrote (:attr:`Kind.not_ours`); None where it is, where
    it is empty, or where the kind has no mark."""
    return kind.not_ours(path) if kind.not_ours is not None and path.stat().st_size else None


def _holds(head: bytes, kind: Kind) -> bool:
    """Whether a file starting with ``head`` holds what ``kind`` writes, or nothing at all."""
    return not head or head == kind.magic


_NOT_MADE = (
    "%s, where this command writes until the file is complete (flowcore writes over no file it did not make); "
    "move it away, then write again"
)


def in_place(path: Path) -> bool:
    """Whether ``path`` is a device or a pipe, written in place, not through a temporary file."""
    try:
        mode = path.stat().st_mode
    except OSError:
        return False
    return stat.S_ISCHR(mode) or stat.S_ISFIFO(mode)


def being_written(path) -> bool:
    """Whether a command writes ``path`` now: a streamed output's ``TARGET.partial`` while its :class:`Output` holds
    its lock (a recorder that runs). False for any other file, and for one that cannot be opened."""
    try:
        descriptor = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        return False
    try:
        fcntl.flock(descriptor, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    finally:
        os.close(descriptor)  # its lock with it
    return False


def _put(source: Path, target: Path, existed: bool) -> bool:
    """Rename ``source`` to ``target``; where no file was at ``target`` (``existed``) when it was checked, by a hard
    link and the unlink of ``source``, which fails where a file came since: False then, both left as they are. Where
    the file system has no hard links, a rename."""
    if not existed:
        try:
            os.link(source, target, follow_symlinks=False)
        except FileExistsError:
            return False
        except OSError:  # no hard links on this file system (EPERM, ENOTSUP): the rename below
            pass
        else:
            os.unlink(source)
            return True
    os.replace(source, target)
    return True


def _beside(target: Path) -> tuple[Path, io.BufferedWriter]:
    """A hidden temporary file beside ``target``, open to write, with the permissions the target gets
    (:func:`mode_for`; mkstemp's file is the owner's alone)."""
    descriptor, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=f".tmp{target.suffix}")
    os.fchmod(descriptor, mode_for(target))
    return Path(name), os.fdopen(descriptor, "wb")


class Output:
    """The file a command writes to ``target`` (checked by :func:`check`) until it is complete: ``file`` (binary,
    open) or ``path`` (for a writer that opens it itself: Rerun's); :meth:`commit` renames it over the target,
    :meth:`abandon` removes it, or keeps a streamed recording's partial file where it is. As a context manager it
    commits on success and abandons on an exception.

    A streamed ``kind`` is written to ``TARGET.partial`` under an exclusive lock, taken here: WriteRefused when
    another command holds it, when a leftover partial MCAP of a recording cut short is there (it is never
    written over), or when the partial path is a link, a hard link or a file of another kind. Other kinds go to a hidden temporary file beside the target.
    """

    def __init__(self, target, kind: Kind, *, what: str = ""):
        self.target, self.kind = Path(target), kind
        said = f"{what} {target}" if what else str(target)
        if in_place(self.target):
            self.path, self.file = self.target, open(self.target, "wb")
            return
        self.target.parent.mkdir(parents=True, exist_ok=True)
        if not kind.streamed:
            self.path, self.file = _beside(self.target)
            return
        self.path = partial_of(self.target)
        while True:
            try:
                descriptor = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o600)
            except OSError as error:
                if error.errno != errno.ELOOP:
                    raise
                raise WriteRefused(f"{said}: {self.path} {_NOT_MADE % 'is a link'}") from None
            try:
                fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(descriptor)
                raise WriteRefused(
                    f"{said}: another command is writing it now (it holds {self.path}); wait until "
                    f"it has finished, or write to another path"
                ) from None
            try:
                same = os.fstat(descriptor).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(descriptor)  # the one before renamed it away between our open and our lock: take a new one
        leftover = os.fstat(descriptor)
        if not stat.S_ISREG(leftover.st_mode) or leftover.st_nlink > 1:
            os.close(descriptor)  # truncating it would empty the file under its other name
            held = "is a hard link" if stat.S_ISREG(leftover.st_mode) else "is not a file"
            raise WriteRefused(f"{said}: {self.path} {_NOT_MADE % held}")
        if leftover.st_size and not _holds(os.pread(descriptor, len(kind.magic), 0), kind):
            os.close(descriptor)
            raise WriteRefused(f"{said}: {self.path} {_NOT_MADE % f'exists and is not {kind.name}'}")
        if leftover.st_size and kind is MCAP:
            os.close(descriptor)
            raise WriteRefused(
                f"{said}: {self.path} is left by a recording that was cut short (killed); save what "
                f"it holds with `flow recover {self.path} {self.target}`, then remove it (or remove it "
                f"unsaved), and record again"
            )
        os.ftruncate(descriptor, 0)
        os.fchmod(descriptor, mode_for(self.target))
        self.file = os.fdopen(descriptor, "wb")

    def commit(self) -> Path:
        """The file is complete: rename it over the target (the lock is held until then) and close it. When its
        last bytes cannot be written (a full disk), it is abandoned and the error raised: the target stays as it
        was. Where the temporary file was removed or moved away meanwhile (a cleanup's ``rm *.partial``), what it
        holds is read back from the file still open here, written beside the target and renamed over it, and
        :attr:`rescued` says so: nothing written is lost, and no file that took the partial's name is renamed.

        The target is checked again first (:func:`check`): where a file flowcore did not write was put there while
        this one was written, WriteRefused says so, that file stays, and so does what was written, at the path the
        message names (:attr:`WriteRefused.kept`). Where no file was there, what was written comes in by a hard link,
        which fails where one came since the check, rather than replace it (a rename where the file system has no
        hard links)."""
        try:
            if not self.file.closed:
                self.file.flush()
            if self.path != self.target:
                named = self._still_named()
                existed = os.path.lexists(self.target)
                written = self.path if named else self._rescue()
                try:
                    check(self.target, self.kind)
                except WriteRefused as refused:
                    raise self._kept(written, str(refused).removesuffix(_MOVE_IT)) from None
                if not _put(written, self.target, existed):
                    raise self._kept(written, f"{self.target}: a file came there as this command saved what it wrote")
                if not named:
                    self.rescued = (
                        f"{self.path} was removed or moved away while it was written; what it held is saved to "
                        f"{self.target} all the same"
                    )
        except WriteRefused:
            raise
        except BaseException:
            self.abandon()
            raise
        self.file.close()
        return self.target

    def _kept(self, written: Path, found: str) -> WriteRefused:
        """The refusal of a target that a file took while this one was written (``found``: what is there): both are
        kept, this one at ``written``, and the file is closed."""
        self._close(remove=False)
        refusal = WriteRefused(
            f"{found} (it was put there while this command wrote, and is kept); what this command wrote is whole in "
            f"{written}"
        )
        refusal.kept = written
        return refusal

    rescued: str | None = None
    """What :meth:`commit` did where the temporary file was gone from its path, in words; None where it was there."""

    def _still_named(self) -> bool:
        """Whether the file written is still the one at :attr:`path`."""
        try:
            named, written = os.stat(self.path), os.fstat(self.file.fileno())
        except FileNotFoundError:
            return False
        return (named.st_dev, named.st_ino) == (written.st_dev, written.st_ino)

    def _rescue(self) -> Path:
        """Copy the file still open here, whose name went while it was written, to a temporary file beside the
        target (never through the name it had: what is there now is not this file); where the copy is."""
        name, copy = _beside(self.target)
        try:
            with open(self.file.fileno(), "rb", closefd=False) as source, copy:
                source.seek(0)
                shutil.copyfileobj(source, copy, 1 << 20)
        except BaseException:
            name.unlink(missing_ok=True)
            raise
        return name

    def abandon(self) -> None:
        """The write failed: the target stays as it was. A streamed recording's partial file stays (what it holds
        is recoverable); any other temporary file is removed."""
        self._close(remove=self.path != self.target and not self.kind.streamed)

    def discard(self) -> None:
        """Nothing worth keeping was written (a write that failed at its start): remove the temporary file."""
        self._close(remove=self.path != self.target)

    def _close(self, remove: bool) -> None:
        """Close the file of a failed write, ``remove`` it first; bytes still buffered that cannot be written (the
        failure itself, often) are let go: the file is given up already."""
        if remove:
            self.path.unlink(missing_ok=True)
        try:
            self.file.close()
        except OSError:
            pass

    def __enter__(self) -> Output:
        return self

    def __exit__(self, kind, error, traceback) -> None:
        if error is None:
            self.commit()
        else:
            self.abandon()
