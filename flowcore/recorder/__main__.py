"""``python -m flowcore.recorder``: the child of a run's :class:`~flowcore.recorder.run.RecorderProcess`."""

from flowcore.recorder.run import main

main()
