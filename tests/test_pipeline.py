"""Validation before anything starts: every mistake names file, line and the fix."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from conftest import load_text
from flowcore import pipeline
from flowcore.pipeline import PipelineError, safe_yaml

GOOD = """\
name: good
operators:
  - name: gen
    type: generator
    params: {count: 3}
    outputs: {out: x}
  - name: sink
    type: print
    inputs: {in: x}
"""


def problems(tmp_path, text: str) -> list[str]:
    with pytest.raises(PipelineError) as caught:
        load_text(tmp_path, text)
    return [str(p) for p in caught.value.problems]


def only(tmp_path, text: str) -> str:
    found = problems(tmp_path, text)
    assert len(found) == 1, found
    return found[0]


def test_good_pipeline_loads(tmp_path):
    pipe = load_text(tmp_path, GOOD)
    assert [n.name for n in pipe.nodes] == ["gen", "sink"]
    assert pipe.nodes[0].output_keys == {"out": "x"}


def test_namespace_prefixes_keys(tmp_path):
    pipe = load_text(tmp_path, GOOD.replace("name: good", "name: good\nnamespace: lab/one"))
    assert pipe.nodes[1].input_keys == {"in": "lab/one/x"}


def test_yaml_syntax_error_names_the_line(tmp_path):
    message = only(tmp_path, GOOD.replace("params: {count: 3}", "params: {count: 3"))
    assert message.startswith(f"{tmp_path}/p.yaml:") and "YAML syntax error" in message


ONE_MISTAKE = {  # what a mistake in GOOD is (old text, new text) and what its one problem must say
    "unknown_field": (
        "outputs: {out: x}",
        "outptus: {out: x}",
        ":6:",
        "unknown field 'outptus'",
        "did you mean 'outputs'",
    ),
    "unknown_top_level_field": ("name: good", "name: good\nnamspace: x", ":2:", "did you mean 'namespace'"),
    "unknown_operator_type": (
        "type: generator",
        "type: generatr",
        ":4:",
        "unknown operator type 'generatr'",
        "did you mean 'generator'",
    ),
    "bad_parameter": (
        "count: 3}",
        "count: 3, rate_hz: -5}",
        ":5:",
        "operator 'gen' (generator): parameter 'rate_hz'",
        "greater than 0",
    ),
    "unknown_parameter": (
        "{count: 3}",
        "{cont: 3}",
        "operator 'gen' (generator): unknown parameter 'cont'; did you mean 'count'",
    ),
    "key_nobody_publishes": ("inputs: {in: x}", "inputs: {in: y}", ":9:", "nothing publishes key 'y'", "external"),
}


@pytest.mark.parametrize("mistake", ONE_MISTAKE.values(), ids=ONE_MISTAKE)
def test_one_mistake_is_one_problem_naming_its_line_and_the_fix(tmp_path, mistake):
    old, new, *fragments = mistake
    message = only(tmp_path, GOOD.replace(old, new))
    assert all(fragment in message for fragment in fragments), message


def test_the_hint_for_a_key_nobody_publishes_is_relative_to_the_namespace(tmp_path):
    text = GOOD.replace("name: good", "name: good\nnamespace: lab").replace("inputs: {in: x}", "inputs: {in: y}")
    message = only(tmp_path, text)
    assert "nothing publishes key 'lab/y'" in message and "'external: {y: <type>}'" in message
    pipe = load_text(tmp_path, text + "external: {y: Vector}\n")  # the hint, followed
    assert pipe.nodes[1].input_keys == {"in": "lab/y"}


def test_external_key_is_accepted(tmp_path):
    pipe = load_text(tmp_path, GOOD.replace("inputs: {in: x}", "inputs: {in: y}") + "external: {y: Scalar}\n")
    assert pipe.nodes[1].input_keys == {"in": "y"}


def test_type_mismatch_between_producer_and_consumer(tmp_path):
    text = GOOD.replace(
        "type: print\n    inputs: {in: x}", "type: map\n    params: {message: Scalar}\n    inputs: {in: x}"
    )
    message = only(tmp_path, text)
    assert "input 'in' takes Scalar but key 'x' carries Vector" in message


def test_two_outputs_on_one_key(tmp_path):
    text = GOOD + "  - {name: gen2, type: generator, outputs: {out: x}}\n"
    message = only(tmp_path, text)
    assert ":10:" in message and "published by both 'gen.out' and 'gen2.out'" in message


def test_an_external_key_that_an_operator_publishes_too(tmp_path):
    message = only(tmp_path, GOOD.replace("operators:\n", "external: {x: Vector}\noperators:\n"))
    assert ":2:" in message and "external key 'x' is published by 'gen.out' too" in message


def test_duplicate_operator_names(tmp_path):
    text = GOOD + "  - {name: gen, type: print, inputs: {in: x}}\n"
    assert any("duplicate operator name 'gen'" in m and ":10:" in m for m in problems(tmp_path, text))


def test_duplicate_operator_names_make_no_loop(tmp_path):
    """A source and a consumer of its key that share a name are one problem, the duplicate name, not a loop."""
    text = GOOD.replace("name: sink", "name: gen")
    found = problems(tmp_path, text)
    assert len(found) == 1 and "duplicate operator name 'gen'" in found[0], found


def test_duplicate_yaml_key(tmp_path):
    message = only(
        tmp_path, GOOD.replace("    params: {count: 3}\n", "    params: {count: 3}\n    params: {count: 4}\n")
    )
    assert "duplicate key 'params'" in message and ":6:" in message


def test_unconnected_input(tmp_path):
    message = only(tmp_path, GOOD.replace("    inputs: {in: x}\n", ""))
    assert "input port 'in' is not connected" in message


def test_on_error_on_a_source_is_refused(tmp_path):
    message = only(tmp_path, GOOD.replace("    outputs: {out: x}\n", "    outputs: {out: x}\n    on_error: restart\n"))
    assert "operator 'gen' (generator) has no inputs: on_error is for handling samples" in message and ":7:" in message


def test_a_groups_max_restarts_without_restart_is_refused(tmp_path):
    message = only(tmp_path, GOOD + "groups: {main: {on_failure: continue, max_restarts: 5}}\n")
    assert "group 'main': max_restarts is for on_failure: restart (this one has on_failure: continue)" in message
    assert ":10:" in message


def test_the_group_that_records_cannot_be_restarted(tmp_path):
    text = GOOD.replace("  - name: sink\n", "  - name: sink\n    group: learner\n") + (
        "record: {path: out.mcap}\ngroups:\n  main:\n    on_failure: restart\n  learner: {on_failure: restart}\n"
    )
    message = only(tmp_path, text)
    assert "group main records the run" in message and "give it on_failure: stop or continue" in message
    assert ":14:" in message
    load_text(tmp_path, text.replace("record: {path: out.mcap}\n", ""))  # without a recording, it may restart


def test_max_restarts_without_restart_is_refused(tmp_path):
    message = only(tmp_path, GOOD.replace("    inputs: {in: x}\n", "    inputs: {in: x}\n    max_restarts: 5\n"))
    assert "max_restarts is for on_error: restart (this one has on_error: stop)" in message and ":10:" in message


@pytest.mark.parametrize(
    "top, line, message",
    [
        (
            "namespace: 'lab/'",
            2,
            "'lab/' is not a valid Zenoh key (Invalid Key Expr `lab/`: empty chunks are forbidden, "
            "as well as leading and trailing slashes); use a/b/c",
        ),
        ("namespace: 'lab/*'", 2, "'lab/*' has a wildcard; the namespace is the exact first part of every key"),
        ("external: {'cmd/**': Scalar}", 2, "'cmd/**' has a wildcard; external keys are exact"),
    ],
)
def test_namespace_and_external_keys_must_be_exact_keys(tmp_path, top, line, message):
    text = GOOD.replace("operators:", f"{top}\nrecord: {{path: out.mcap}}\noperators:", 1)
    found = only(tmp_path, text)  # checked before the record section, which would otherwise fail on them
    assert f":{line}: {message}" in found


def test_a_file_that_is_not_text_is_refused_and_a_recording_is_pointed_to_replay(tmp_path):
    (tmp_path / "run.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)))
    with pytest.raises(
        PipelineError,
        match=r"run.mcap: not a pipeline: not UTF-8 text \(byte 0 is 0x89\); .*"
        r"`flow replay FILE`",
    ):
        pipeline.load(tmp_path / "run.mcap")


def test_a_yaml_key_that_is_a_list_is_refused_with_its_line(tmp_path):
    message = only(
        tmp_path, GOOD.replace("    params: {count: 3}\n", "    params: {count: 3}\n    ? [a, b]\n    : 1\n")
    )
    assert ":6: YAML syntax error: a key must be a name, not a list or a mapping" in message


def test_aliases_share_parameters_and_cannot_hold_themselves_or_explode(tmp_path):
    shared = GOOD.replace("    params: {count: 3}\n", "    params: &three {count: 3}\n") + (
        "  - {name: again, type: generator, params: *three, outputs: {out: y}}\n"
    )
    assert load_text(tmp_path, shared).nodes[2].params.count == 3
    message = only(tmp_path, GOOD.replace("name: good\n", "name: good\nzenoh: &z {x: *z}\n"))
    assert ":2: YAML syntax error: an alias refers to a mapping or list that holds it" in message
    bomb = ["a0: &a0 [x, x]"] + [f"a{i}: &a{i} [*a{i - 1}, *a{i - 1}]" for i in range(1, 20)]  # 400 bytes, 4 M values
    message = only(tmp_path, GOOD.replace("name: good\n", "name: good\nzenoh: {" + ", ".join(bomb) + "}\n"))
    assert "its aliases expand to 4194329 values, more than 100000" in message


def test_a_merged_mapping_is_overridden_by_the_keys_written_next_to_it(tmp_path):
    text = GOOD.replace("  - name: gen\n", "  - &gen\n    name: gen\n") + (
        "  - {<<: *gen, name: gen2, params: {count: 5}, outputs: {out: y}}\n"
    )
    second = load_text(tmp_path, text).nodes[2]
    assert (second.name, second.spec.type, second.params.count) == ("gen2", "generator", 5)
    assert second.output_keys == {"out": "y"}
    twice = text.replace("name: gen2, params", "name: gen2, name: gen3, params")
    assert ":11: duplicate key 'name' (first at line 11); keep one" in only(tmp_path, twice)


def test_the_alias_limit_counts_what_aliases_add_not_what_a_file_writes(monkeypatch):
    monkeypatch.setattr(safe_yaml, "MAX_VALUES", 10)  # where the reader looks it up
    written = "values: [" + ", ".join(str(i) for i in range(20)) + "]\n"
    assert pipeline.parse_yaml(written, "big.yaml")[1] == []  # 21 values, all written out: not the aliases' doing
    aliased = "a: &a [1, 2, 3]\nb: [*a, *a, *a, *a]\n"
    data, problems = pipeline.parse_yaml(aliased, "aliased.yaml")
    assert data is None and [str(p) for p in problems] == [
        "aliased.yaml:1: its aliases expand to 24 values, more than 10; a pipeline is not that big"
    ]


def test_unknown_port(tmp_path):
    message = only(tmp_path, GOOD.replace("outputs: {out: x}", "outputs: {out: x, extra: z}"))
    assert "has no output port 'extra'; its outputs: out" in message


def test_a_loop_without_a_feedback_input_is_refused_with_its_line_and_the_fix(tmp_path):
    text = """\
name: loop
operators:
  - {name: a, type: map, inputs: {in: y}, outputs: {out: x}}
  - {name: b, type: map, inputs: {in: x}, outputs: {out: y}}
"""
    assert only(tmp_path, text) == (
        f"{tmp_path / 'p.yaml'}:3: operators form a loop with no feedback input: a -> b -> a (b.in takes x, a.in "
        f"takes y); mark the input that closes it, the one that takes what the loop's outputs caused (a measured "
        f"state): 'inputs: {{in: {{key: y, feedback: true}}}}'"
    )


def test_all_problems_are_reported_at_once(tmp_path):
    text = GOOD.replace("type: generator", "type: generatr").replace("inputs: {in: x}", "inputs: {in: x, other: q}")
    text += "  - {name: sink, type: print, inputs: {in: nowhere}}\n"
    found = [problem.removeprefix(str(tmp_path / "p.yaml") + ":") for problem in problems(tmp_path, text)]
    assert [problem.split(";")[0] for problem in found] == [
        "4: operator 'gen': unknown operator type 'generatr'",
        "9: operator 'sink' (print) has no input port 'other'",
        "10: duplicate operator name 'sink' (first at line 7)",
        "10: operator 'sink' input 'in': nothing publishes key 'nowhere'",
    ], found


def test_missing_file(tmp_path):
    with pytest.raises(PipelineError, match="cannot read the pipeline"):
        from flowcore.pipeline import load

        load(tmp_path / "absent.yaml")


def test_yaml_is_loaded_safely(tmp_path):
    message = only(tmp_path, "name: !!python/object/apply:os.system ['echo hi']\noperators: []\n")
    assert "YAML" in message


def test_cross_field_parameter_error_names_the_fix(tmp_path):
    text = """\
name: retarget
external: {human: JointState}
operators:
  - name: map
    type: joint_map
    params: {targets: [a1, a2], sources: [shoulder]}
    inputs: {in: human}
"""
    message = only(tmp_path, text)
    assert ":6:" in message and "operator 'map' (joint_map)" in message
    assert "sources has 1 values for 2 targets; give one per target" in message


def test_a_queue_takes_its_size_from_its_policy_and_refuses_a_max_bytes_below_one(tmp_path):
    queue = "inputs: {in: x}\n    queue: "
    assert load_text(tmp_path, GOOD).nodes[1].spec.queue.size == 4096
    dropping = load_text(tmp_path, GOOD.replace("inputs: {in: x}", queue + "{policy: drop_oldest}"))
    assert dropping.nodes[1].spec.queue.size == 1024
    message = only(tmp_path, GOOD.replace("inputs: {in: x}", queue + "{max_bytes: 0}"))
    assert (
        ":10:" in message
        and "operator 'sink': 'queue.max_bytes'" in message
        and "greater than or equal to 1" in message
    )


def test_max_bytes_on_a_drop_oldest_queue_is_refused(tmp_path):
    message = only(
        tmp_path,
        GOOD.replace(
            "inputs: {in: x}", "inputs: {in: x}\n    queue: {policy: drop_oldest,\n            max_bytes: 1000}"
        ),
    )
    assert ":11:" in message and "max_bytes is for block queues" in message and "set a smaller size" in message


def test_a_cpu_the_process_may_not_run_on_is_refused_with_those_it_may(tmp_path):
    count = len(os.sched_getaffinity(0))
    message = only(tmp_path, GOOD.replace("    type: print\n", f"    type: print\n    cpu: {count}\n"))
    assert message == (
        f"{tmp_path / 'p.yaml'}:9: operator 'sink': cpu {count}, but this process may run on {count} "
        f"CPU{'s' * (count > 1)}; give 0 to {count - 1} (the n-th of them), or leave it out"
    )


@pytest.mark.parametrize(
    "text, line, message",
    [  # each one found by tests/test_fuzz.py
        ("[" * 2000 + "]" * 2000, 1, "nested deeper than 100 levels; a pipeline is not that deep"),
        (
            "name: good\n\x1f",
            2,
            "YAML syntax error: character 0x1f is not allowed in YAML (of the control characters, "
            "only tab and line breaks are)",
        ),
        ("!", 1, "a pipeline is a mapping with 'name:' and 'operators:'"),
        ("null", 1, "a pipeline is a mapping with 'name:' and 'operators:'"),
        (
            GOOD.replace("count: 3", "count: 1" + "0" * 5000),
            5,
            "'1" + "0" * 19 + "... (5001 characters)' cannot be read "
            "(Exceeds the limit (4300 digits) for integer string "
            "conversion); quote it to make it text",
        ),
        (
            GOOD.replace("name: good", "name: 2001-13-45"),
            1,
            "'2001-13-45' cannot be read (month must be in 1..12); quote it to make it text",
        ),
        (
            GOOD.replace("{out: x}", '{out: "\\udc80"}'),
            6,
            "'\\udc80' holds '\\udc80', half of a surrogate pair, which is no character; write the character itself",
        ),
        (
            GOOD.replace("operators:", 'record: {path: "out/\\0x.mcap"}\noperators:'),
            2,
            "'record.path': a path cannot hold a NUL character",
        ),
    ],
)
def test_yaml_that_python_cannot_hold_is_a_problem_at_its_line(tmp_path, text, line, message):
    assert f"p.yaml:{line}: {message}" in only(tmp_path, text)


@pytest.mark.parametrize(
    "params, message",
    [
        (
            "{duration_s: 1.0e+308}",
            "parameter 'duration_s': 1e+308 s is past what an event time holds (int64 ns: "
            "9.22e+09 s, 292 years); give at most 9.22e+09",
        ),
        (
            "{rate_hz: 1.0e-300, count: 2}",
            "parameter 'rate_hz': 1e-300 Hz is a period past what an event time holds "
            "(int64 ns, 292 years); give at least 1.08e-10",
        ),
        (
            "{count: 100000000000000000000}",
            "parameter 'count': 100000000000000000000 is past what an int64 holds; give at most 9223372036854775807",
        ),
        (
            "{count: 9000000000000000000, rate_hz: 1}",
            "count 9000000000000000000 at rate_hz 1 ends 9e+18 s in, past what "
            "an event time holds (int64 ns, 292 years); give a smaller count",
        ),
    ],
)
def test_a_value_that_overflows_an_event_time_later_is_refused_at_its_line(tmp_path, params, message):
    """Before, ``duration_s: 1e308`` validated and the run died of an OverflowError in the source."""
    found = only(tmp_path, GOOD.replace("params: {count: 3}", f"params: {params}"))
    assert found.startswith(f"{tmp_path / 'p.yaml'}:5: operator 'gen' (generator): ") and message in found, found


def test_a_refused_value_that_is_not_a_path_is_not_told_what_it_is_relative_to(tmp_path):
    """Every string a problem named was told to be relative to the working directory: a waveform's 'square' too."""
    found = only(tmp_path, GOOD.replace("params: {count: 3}", "params: {count: 3, waveform: square}"))
    assert "'square'" in found and "relative to the working directory" not in found, found


def test_a_relative_path_that_is_not_there_says_what_it_is_relative_to(tmp_path, monkeypatch):
    """Paths in a pipeline are relative to the working directory, as the README's commands (run from the
    repository's root) use them; from another folder a replayed recording is not found, and the problem says why
    and where it is."""
    root = Path(__file__).resolve().parent.parent
    pipe = root / "pipelines" / "swivel_demo.yaml"
    assert pipeline.load(pipe).nodes  # from the repository's root, as the README runs it
    monkeypatch.chdir(tmp_path)
    with pytest.raises(PipelineError) as caught:
        pipeline.load(pipe)
    assert [str(problem) for problem in caught.value.problems] == [
        f"{pipe}:11: operator 'demonstration' (replay): recordings/swivel.mcap: no such recording "
        f"('recordings/swivel.mcap' is relative to the working directory {tmp_path}, not to the pipeline's folder; "
        f"it is in {root}: run flow from there, or give {root / 'recordings' / 'swivel.mcap'})"
    ]
