"""An emit puts its sample on Zenoh only while a Zenoh subscriber matches the output's key (a put that reaches no one
is skipped): a subscriber that comes while the run goes on gets every sample emitted once it matches."""

import threading

import zenoh

from conftest import load_text, subscribed_outside, wait_for
from flowcore.runtime import Runtime
from flowcore.wire import DATA, HEADER


class CountingPublisher:
    """A publisher that counts the data samples put through it, and is the Zenoh publisher otherwise."""

    def __init__(self, publisher):
        self.publisher, self.data_puts = publisher, 0

    def put(self, payload, *, attachment=None, **options):
        if attachment is not None and HEADER.unpack(bytes(attachment))[0] == DATA:
            self.data_puts += 1
        return self.publisher.put(payload, attachment=attachment, **options)

    def __getattr__(self, name):
        return getattr(self.publisher, name)


def test_a_subscriber_that_comes_during_a_run_gets_what_is_emitted_once_it_matches(tmp_path, namespace):
    pipe = load_text(
        tmp_path,
        f"""
name: reach
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, rate_hz: 50, duration_s: 20, realtime: true}},
     outputs: {{out: x}}}}
""",
    )
    runtime = Runtime(pipe, log=lambda line: None)
    output = runtime.runners[0].outputs.outputs["out"]
    assert not output.heard  # no subscriber yet: what it emits goes to no one, and is not put
    output.publisher = counting = CountingPublisher(output.publisher)
    run = threading.Thread(target=runtime.run)
    run.start()
    try:
        assert wait_for(lambda: output.next_seq >= 3, 10)
        assert counting.data_puts == 0  # emitted while nobody listened: skipped, not put
        heard = runtime.session.declare_subscriber(f"{namespace}/x", zenoh.handlers.FifoChannel(1024))
        assert wait_for(lambda: subscribed_outside(runtime, "gen", "out"), 10)
        matched = output.next_seq  # every sample numbered from here on is emitted after the subscriber matched
        assert wait_for(lambda: output.next_seq >= matched + 5, 10)
        numbers = []
        while (sample := heard.try_recv()) is not None:
            kind, _, seq, _ = HEADER.unpack(sample.attachment.to_bytes())
            numbers += [seq] if kind == DATA else []
    finally:
        runtime.stop()
        run.join(10)
    assert set(range(matched + 1, matched + 5)) <= set(numbers), (matched, numbers)
    assert counting.data_puts >= 4  # and put once somebody did
