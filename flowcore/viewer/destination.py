"""Where the Rerun views go, as the command line asks: ``flow run --rerun MODE [PATH|URL]`` in place of the
pipeline's ``rerun:`` destination, and ``flow view RECORDING``'s views (those the recording was made with, or the
default ones) sent to a viewer or saved to an .rrd beside it.

:func:`run_destination` reads the words of ``--rerun``; :func:`recording_views` chooses what ``flow view`` shows
and where. Both raise :class:`DestinationError` with the one line that says what is wrong.

>>> run_destination(["save", "out/demo.rrd"]), run_destination(["serve"]), run_destination(None)
(('save', 'out/demo.rrd'), ('serve', None), None)
>>> run_destination(["spawn", "here"])
Traceback (most recent call last):
...
flowcore.viewer.destination.DestinationError: spawn takes no path or URL (got here)
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Callable, get_args

from flowcore import files
from flowcore.viewer.config import Mode, RerunConfig


class DestinationError(ValueError):
    """A destination of the views that cannot be (no display to spawn a viewer on, an .rrd that must not be
    written); its text is the one line a command prints."""


def _stderr(line: str) -> None:
    print(line, file=sys.stderr)


def run_destination(words: list[str] | None) -> tuple[Mode, str | None] | None:
    """``flow run --rerun save [PATH] | spawn | serve | connect [URL]`` as (mode, target), None without the flag;
    the target is the .rrd's path (save) or the viewer's URL (connect)."""
    if not words:
        return None
    mode, target = words[0], (words[1] if len(words) > 1 else None)
    if mode not in get_args(Mode) or len(words) > 2:
        raise DestinationError(f"expected save [PATH] | spawn | serve | connect [URL], got {' '.join(words)}")
    if target is not None and mode in ("spawn", "serve"):
        raise DestinationError(f"{mode} takes no path or URL (got {target})")
    return mode, target


def recording_views(
    source: Path,
    *,
    spawn: bool = False,
    connect: str | None = None,
    output: str | None = None,
    inputs: dict[str, str],
    say: Callable[[str], None] = _stderr,
) -> RerunConfig:
    """The views ``flow view`` makes of the recording ``source``, and where they go.

    Parameters
    ----------
    source : Path
        The MCAP recording: the views are those of the pipeline attached to it
        (:func:`~flowcore.viewer.recorded.recorded_config`), else the default ones.
    spawn : bool
        Open a viewer on this machine's display (``--spawn``).
    connect : str, optional
        Send to the viewer at this URL (``--connect URL``).
    output : str, optional
        Otherwise save to this .rrd (``-o``; default: beside the recording, with the suffix .rrd), never over one
        of ``inputs`` nor over a file other than an .rrd (:mod:`flowcore.files`); an earlier .rrd there is said
        through ``say`` to be replaced once the new one is complete.
    inputs : dict of str to str
        The command's files, described (``{"run.mcap": "the file it views"}``).
    say : callable
        Gets each line worth telling (a recorded ``rerun:`` section not usable, an .rrd replaced).

    Examples
    --------
    >>> import tempfile
    >>> folder = tempfile.TemporaryDirectory()
    >>> recording = Path(folder.name, "run.mcap")
    >>> recording_views(recording, inputs={}).path == str(recording.with_suffix(".rrd"))
    True
    >>> recording_views(recording, connect="rerun+http://10.0.0.2:9876/relay", inputs={}).url
    'rerun+http://10.0.0.2:9876/relay'
    >>> recording_views(recording, output=str(recording), inputs={str(recording): "the file it views"})
    ... # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    flowcore.viewer.destination.DestinationError: flow view -o ...: is the file it views (...); this command never writes over its own input: give another path to write
    >>> folder.cleanup()
    """
    from flowcore.viewer.recorded import recorded_config  # these import rerun-sdk: loaded only here, not by flow run
    from flowcore.viewer.sink import has_display

    if spawn and not has_display():  # the sink's own refusal names flow run's modes
        raise DestinationError(
            f"flow view --spawn needs a display and neither DISPLAY nor WAYLAND_DISPLAY is set; leave --spawn "
            f"out to write {output or source.with_suffix('.rrd')} (open it later with `rerun FILE.rrd`), "
            f"or give --connect URL (a viewer running elsewhere) or --screenshot PNG"
        )
    config = recorded_config(source, say) or RerunConfig()
    if spawn:
        return config.with_destination("spawn")
    if connect:
        return config.with_destination("connect", connect)
    return config.with_destination("save", _rrd(source, output, inputs, say))


def _rrd(source: Path, output: str | None, inputs: dict[str, str], say: Callable[[str], None]) -> str:
    """The .rrd ``flow view`` saves the views of ``source`` to, once it is safe to write (:mod:`flowcore.files`);
    that it replaces an earlier one is said."""
    path = output or str(source.with_suffix(".rrd"))
    try:
        files.check(path, files.RRD, inputs, what="flow view -o" if output else "flow view")
    except files.WriteRefused as error:
        raise DestinationError(str(error)) from None
    if replaced := files.replaced_note(path, files.RRD):
        say(f"flow view: saving the views to {path}{replaced}")
    return path
