"""What both recorders share: what they know about each key (:class:`Track`), the MCAP writer they open
(:func:`open_writer`) and their report (:func:`report_of`)."""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

import zenoh

from flowcore.files import WriteRefused, partial_of
from flowcore.recording import RecordingError, RecordingWriter
from flowcore.wire import samples_lost

_UNSEEN = zenoh.Encoding("flowcore/unseen")  # unequal to any sample's (None would equal the default encoding)


class Track:
    """What the recorder knows about one key: which subscription records it, its type, sequence and counts."""

    __slots__ = ("key", "subscription", "encoding", "type_name", "next_seq", "recorded", "lost", "skipped", "why")

    def __init__(self, key: str, subscription: int, type_name: str = ""):
        self.key, self.subscription = key, subscription
        self.encoding = _UNSEEN  # the last encoding seen, and the type it names
        self.type_name = type_name
        self.next_seq = 0  # the sequence number expected next; 0 until the key's first sample
        self.recorded = self.lost = self.skipped = 0
        self.why = ""

    def follow(self, seq: int) -> None:
        """Note the sequence number ``seq``: count the samples lost since the last one, except before the key's
        first sample, which only sets the sequence (joining a live stream late is no loss)."""
        if self.next_seq:
            self.lost += samples_lost(self.next_seq - 1, seq)
        self.next_seq = seq + 1

    def skip(self, why: str) -> None:
        self.skipped += 1
        self.why = why


def open_writer(target: str | Path, **options) -> RecordingWriter:
    """A :class:`RecordingWriter` on ``target`` (its folder made once the file may be written there);
    RecordingError says why the file cannot be written (:mod:`flowcore.files`: an input, a file of another kind, a
    folder, another recorder writing it), and a refused one leaves nothing behind."""
    path = Path(target)
    try:
        return RecordingWriter(target, **options)
    except WriteRefused as error:
        raise RecordingError(str(error)) from None
    except OSError as error:
        raise RecordingError(f"{path}: cannot write the recording: {error.strerror}") from None


def close_writer(writer: RecordingWriter, complete: bool) -> tuple[str | None, Path | None]:
    """Close ``writer`` (its file replaces the target when ``complete``): (None, None), or why that failed and,
    where the target refused it (a file flowcore did not write was put there meanwhile), where the recording is
    kept whole (:attr:`~flowcore.files.WriteRefused.kept`); a full disk, (why, None)."""
    try:
        writer.close(complete=complete)
    except WriteRefused as refused:
        return str(refused), refused.kept
    except OSError as error:
        return f"{type(error).__name__}: {error}", None
    return None, None


def report_of(
    path: Path,
    tracks: Iterable[Track],
    failure: str | None,
    unended: set[str],
    rescued: str | None = None,
    kept: Path | None = None,
) -> str:
    """A recorder's report: what it recorded on how many keys, lost and refused; why it stopped early, and then
    where what it recorded is kept and how to save it; ``rescued``: how the file was saved though its partial file
    went meanwhile (:attr:`~flowcore.recording.RecordingWriter.rescued`); ``kept``: the ``failure`` is the
    target's refusal at the end (:func:`close_writer`), and what was recorded is whole there."""
    tracks = list(tracks)
    recorded, keys = sum(track.recorded for track in tracks), sum(1 for track in tracks if track.recorded)
    lines = [
        f"recorder: {recorded} sample{'s' * (recorded != 1)} on {keys} key{'s' * (keys != 1)} to "
        f"{kept or path}, {sum(track.lost for track in tracks)} lost"
    ]
    lines += [
        f"recorder: not recorded: {track.skipped} samples on '{track.key}': {track.why}"
        for track in tracks
        if track.skipped
    ]
    if kept:
        lines.append(f"recorder: not saved to {path}: {failure}")
    elif failure:
        lines.append(f"recorder: failed and stopped taking samples: {failure}")
        if (partial := partial_of(path)).is_file() and partial.stat().st_size:
            lines.append(
                f"recorder: {path} is as it was; what was written before the failure is in {partial} (`flow "
                f"recover {partial} {path}` saves its whole chunks)"
            )
    if unended and (kept or not failure):
        lines.append(f"recorder: stopped before the end of stream of {', '.join(sorted(unended))}")
    if rescued:
        lines.append(f"recorder: {rescued}")
    return "\n".join(lines)
