"""The loop rules: a loop of keys only through a feedback input, a feedback input only where it closes a loop, and
which operators sit on a loop."""

from __future__ import annotations

from typing import Callable

from flowcore.pipeline.model import Node, PipelineSpec
from flowcore.pipeline.problems import Problems
from flowcore.pipeline.safe_yaml import LineDict, line_of


def _check_loops(
    spec: PipelineSpec, data: LineDict, nodes: list[Node], producers: dict[str, tuple[Node, str]], problems: Problems
) -> None:
    """A loop of keys is allowed only through a feedback input, and a feedback input must close a loop; marks each
    operator that sits on a loop (:attr:`Node.in_loop`) and the outputs that come back to its feedback inputs
    (:attr:`Node.loop_outputs`)."""

    def line(node: Node, port: str) -> int | None:
        return line_of(data["operators"][spec.operators.index(node.spec)], ("inputs", port))

    if loop := _find_loop(nodes, lambda node: _downstream(nodes, node, False)):
        _no_feedback(loop, line, problems)
        return
    for node in nodes:
        _check_feedback(node, nodes, producers, line, problems)
    for node in nodes:
        node.in_loop = any(_reaches(nodes, consumer, node) for consumer, _, _ in _downstream(nodes, node, True))


def _no_feedback(
    loop: list[tuple[Node, str, str]], line: Callable[[Node, str], int | None], problems: Problems
) -> None:
    """Say that the operators of ``loop`` (each with the input that takes the one before) form a loop with no
    feedback input, at the input to mark."""
    names = [node.name for node, _, _ in loop]
    # the input to mark: one of an operator that has another input to be driven by, not its only one
    first, port, _ = next((step for step in reversed(loop) if len(step[0].input_keys) > 1), loop[-1])
    keys = ", ".join(f"{node.name}.{port} takes {node.spec.inputs[port].key}" for node, port, _ in loop)
    problems.add(
        line(first, port),
        f"operators form a loop with no feedback input: "
        f"{' -> '.join([names[-1]] + names)} ({keys}); mark the input that closes it, the "
        f"one that takes what the loop's outputs caused (a measured state): 'inputs: {{{port}: "
        f"{{key: {first.spec.inputs[port].key}, feedback: true}}}}'",
    )


def _check_feedback(
    node: Node,
    nodes: list[Node],
    producers: dict[str, tuple[Node, str]],
    line: Callable[[Node, str], int | None],
    problems: Problems,
) -> None:
    """Check ``node``'s feedback inputs (not all of its inputs, from one producer, each closing a loop) and mark
    the outputs that come back to them (:attr:`Node.loop_outputs`)."""
    feedback = node.feedback
    if feedback and feedback == set(node.input_keys):
        problems.add(
            line(node, sorted(feedback)[0]),
            f"operator '{node.name}': every input is "
            f"feedback; an operator ends when its other inputs end, so at least one must not "
            f"be feedback (the targets, the stream that drives the loop)",
        )
    sources = {producers[node.input_keys[port]][0].name for port in feedback if node.input_keys[port] in producers}
    if len(sources) > 1:
        problems.add(
            line(node, sorted(feedback)[0]),
            f"operator '{node.name}': its feedback "
            f"inputs come from {', '.join(sorted(sources))}; an operator's feedback inputs "
            f"come from one producer, which answers each of its outputs (one loop an "
            f"operator): close the other loop at another operator",
        )
    for port in sorted(feedback):
        key = node.input_keys[port]
        producer = producers[key][0] if key in producers else None
        if producer is None or not _reaches(nodes, node, producer):
            problems.add(
                line(node, port),
                f"operator '{node.name}' input '{port}' is feedback "
                f"but closes no loop: nothing it emits comes back on key "
                f"'{node.spec.inputs[port].key}'; drop "
                f"'feedback: true' or wire the loop",
            )
            continue
        node.loop_outputs |= {
            out_port
            for out_port, out_key in node.output_keys.items()
            if any(
                _reaches(nodes, consumer, producer)
                for consumer, _, taken in _downstream(nodes, node, True)
                if taken == out_key
            )
        }


def _downstream(nodes: list[Node], node: Node, through_feedback: bool) -> list[tuple[Node, str, str]]:
    """(consumer, its port, the key) for every input of ``nodes`` that takes an output of ``node``; its feedback
    inputs too where ``through_feedback``."""
    outputs = set(node.output_keys.values())
    return [
        (consumer, port, key)
        for consumer in nodes
        for port, key in consumer.input_keys.items()
        if key in outputs and (through_feedback or port not in consumer.feedback)
    ]


def _reaches(nodes: list[Node], start: Node, goal: Node) -> bool:
    """Whether what ``start`` emits comes to ``goal``, through any inputs (feedback ones too)."""
    seen, todo = set(), [start]
    while todo:
        node = todo.pop()
        if node is goal:
            return True
        if id(node) not in seen:  # by identity: two operators may share a name (refused, but not a loop)
            seen.add(id(node))
            todo += [consumer for consumer, _, _ in _downstream(nodes, node, True)]
    return False


def _find_loop(
    nodes: list[Node], downstream: Callable[[Node], list[tuple[Node, str, str]]]
) -> list[tuple[Node, str, str]] | None:
    """The inputs around a loop of keys, each as (consumer, its port, the key), or None where there is none.
    Operators are told apart by identity, not name: two of one name (a problem of its own) make no loop."""
    done: set[int] = set()

    def visit(node: Node, path: list[tuple[Node, str, str]], on_path: list[int]) -> list[tuple[Node, str, str]] | None:
        if id(node) in done:
            return None
        for step in downstream(node):
            consumer = step[0]
            if id(consumer) in on_path:
                return path[on_path.index(id(consumer)) :] + [step]
            if found := visit(consumer, path + [step], on_path + [id(consumer)]):
                return found
        done.add(id(node))
        return None

    return next((found for node in nodes if (found := visit(node, [], [id(node)]))), None)
