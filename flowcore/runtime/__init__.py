"""The runtime: one thread per operator (or one for the operators that share it), wired over Zenoh keys, ended by
end of stream.

Its modules, each named for its job:

- :mod:`~flowcore.runtime.process`: the runtime of one process (:class:`Runtime`), its start, watch and close;
- :mod:`~flowcore.runtime.context`: what the parts of one process's run share (:class:`~flowcore.runtime.context.RunContext`);
- :mod:`~flowcore.runtime.runner`: one operator on its own thread, its lifecycle and error policy;
- :mod:`~flowcore.runtime.inputs`: input ports, each sample folded into its port's state and checked;
- :mod:`~flowcore.runtime.merge`: merging them into the stream the handler gets (event time, arrival, feedback);
- :mod:`~flowcore.runtime.outputs`: emitting, punctuating and ending outputs;
- :mod:`~flowcore.runtime.credit`: how far a producer may run ahead of its block consumers;
- :mod:`~flowcore.runtime.handoff`: the hand-off between operators of one process;
- :mod:`~flowcore.runtime.shared_thread`: operators that share a thread (``thread: NAME``), a call between them;
- :mod:`~flowcore.runtime.loops`: loops of keys closed by feedback inputs;
- :mod:`~flowcore.runtime.watchdog`: operators that wait on each other;
- :mod:`~flowcore.runtime.presence`: which operators of the other groups are up or have ended, and what this group
  does when one goes away;
- :mod:`~flowcore.runtime.supervisor`: every group in a process of its own (``flow run --spawn-groups``), and
  what its ``on_failure`` does when it dies or hangs;
- :mod:`~flowcore.runtime.stats`: the run summary's counts and the faults that stop a run.

Each operator input of a key published in another process is a Zenoh subscriber with a bounded channel; an input of a
key that an operator of this process publishes takes it from that operator directly (ROS 2's intra-process communication
does the same); every sample still goes to the taps, and out on Zenoh whenever a subscriber matches its key (the other
groups, ``flow echo``, any Zenoh client). An operator's thread takes what is queued without giving up the GIL and
blocks when nothing is: a plain thread, not an asyncio loop, which costs less a sample (docs/performance.md).
"""

from flowcore.runtime.process import Runtime, run_pipeline, stopped_by_signals
from flowcore.runtime.stats import Fault, Stats

__all__ = ["Fault", "Runtime", "Stats", "run_pipeline", "stopped_by_signals"]
