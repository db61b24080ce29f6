"""The Rerun views of one ``flow run`` process: which views it shows, where they go, and the process that shows them.

:func:`view_config` reads the pipeline's ``rerun:`` section (or ``flow run --rerun``) and says whether this process
shows the views: the process that records the pipeline's ``record:`` section
(:func:`~flowcore.recorder.recording_group_of`) does. :func:`viewer_for_run` starts them in a process of their own
(:class:`~flowcore.viewer.process.ViewerProcess`), fed losslessly like the recorder.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import zenoh

from flowcore.files import RRD, replaced_note
from flowcore.pipeline import Pipeline, run_inputs
from flowcore.recorder import recording_group_of
from flowcore.viewer.config import RerunConfig
from flowcore.viewer.process import ViewerProcess


def view_config(
    pipeline: Pipeline, groups: list[str], destination: tuple[str, str | None] | None, record_path: str | None
) -> RerunConfig | None:
    """The Rerun views one ``flow run`` process shows (keys in full), or None when it shows none.

    Parameters
    ----------
    pipeline : Pipeline
        The pipeline run; its ``rerun:`` section says what is shown.
    groups : list of str
        The groups this process runs: only the recording group's process shows the views.
    destination : tuple of (str, str or None), optional
        ``flow run --rerun MODE [PATH|URL]``: where the views go instead of the section's destination; with no
        ``rerun:`` section, the default views go there.
    record_path : str, optional
        ``flow run --record PATH``: an .rrd saved without a path of its own goes beside it, with the suffix .rrd
        (else beside the ``record:`` section's file, else ``out/NAME.rrd``).

    Examples
    --------
    >>> from flowcore.pipeline import loads
    >>> pipeline = loads('''
    ... name: demo
    ... namespace: lab
    ... record: {path: out/demo.mcap, keys: [signal]}
    ... rerun: {mode: save}
    ... operators:
    ...   - {name: source, type: generator, params: {count: 3}, outputs: {out: signal}}
    ... ''')
    >>> view_config(pipeline, ["main"], None, None).path
    'out/demo.rrd'
    >>> view_config(pipeline, ["main"], ("serve", None), "elsewhere.mcap").mode
    'serve'
    >>> view_config(pipeline, ["other"], None, None) is None
    True
    """
    spec = pipeline.spec
    config = spec.rerun
    if destination is not None:
        config = (config or RerunConfig()).with_destination(*destination)
    if config is None or recording_group_of(pipeline) not in groups:
        return None
    config = config.in_namespace(spec.namespace)
    if config.mode == "save" and config.path is None:
        beside = record_path or (spec.record.path if spec.record else f"out/{spec.name}.mcap")
        config = config.with_destination("save", str(Path(beside).with_suffix(".rrd")))
    return config


def viewer_for_run(
    pipeline: Pipeline,
    session: zenoh.Session,
    config: RerunConfig,
    local: set[str],
    log: Callable[[str], None],
    record_path: str | None = None,
) -> ViewerProcess:
    """The live Rerun views of :func:`view_config`, in a process of their own fed losslessly, like a recording.

    The keys shown come from ``session``, and directly from this process's operators for the ``local`` keys they
    publish; the views are finished once every shown key this pipeline publishes has ended. ``log`` gets one line
    saying what is shown where (in mode serve: that a viewer must connect before the run ends). An .rrd saved is
    never one of the run's inputs nor its recording (its ``record:`` section's, or ``record_path``: ``flow run
    --record``), and replaces only an earlier .rrd (:mod:`flowcore.files`).
    """
    published = pipeline.key_types()
    shown = {key: type_name for key, type_name in pipeline.all_key_types().items() if config.shows(key)}
    inputs = run_inputs(pipeline.spec, pipeline.path)
    for recorded in (pipeline.spec.record.path if pipeline.spec.record else None, record_path):
        if recorded:
            inputs[recorded] = "the run's recording"
    replaced = replaced_note(config.path, RRD) if config.mode == "save" else ""
    viewer = ViewerProcess(
        session,
        config,
        shown,
        local=local,
        name=pipeline.spec.name,
        until_ended=[key for key in published if key in shown],
        inputs=inputs,
    )
    where = config.path or viewer.url or config.url or config.mode
    log(
        f"showing {', '.join(config.keys)} in Rerun ({config.mode} {where})"
        + replaced
        + (
            f"; open it with `rerun {viewer.url}` on this machine before the run ends: the server stops with the "
            f"run (for views to open later, save an .rrd)"
            if config.mode == "serve"
            else ""
        )
    )
    return viewer
