# The smallest pipeline: a sine generator, a gain, a printing sink.
name: hello
namespace: hello
operators:
  - name: source
    type: generator
    params: {waveform: sine, channels: 3, rate_hz: 20, count: 40, frequency_hz: 0.5, realtime: true}
    outputs: {out: signal}
  - name: gain
    type: map
    params: {gain: 2.0}
    inputs: {in: signal}
    outputs: {out: doubled}
  - name: sink
    type: print
    params: {every: 4}
    inputs: {in: doubled}
