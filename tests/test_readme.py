"""The README and the docs pages it links, held to their word: every block of code on them is run or checked here (or
in the test named beside it), their links lead somewhere, and the README stays the user's door."""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from pathlib import Path

import yaml
from test_rerun import read_rrd

from conftest import load_text, run, unavailable
from flowcore import pipeline, recording, registry
from flowcore.recorder.run import recording_group_of
from flowcore.viewer.run_views import view_config

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = ROOT / "docs"


def page(name: str) -> str:
    """The text of README.md or of a page of docs/ (``"pipelines.md"``)."""
    return (README if name == "README.md" else DOCS / name).read_text()


def fenced(name: str) -> list[tuple[str, str]]:
    """Every fenced block of a page, in order: its language (``""`` where it names none) and its text."""
    return re.findall(r"^```(\w*)\n(.*?)^```$", page(name), re.S | re.M)


def blocks(name: str, language: str) -> list[str]:
    """The fenced blocks of one language on a page, in order."""
    return [text for marked, text in fenced(name) if marked == language]


def said(name: str, words: str) -> bool:
    """Whether a page says ``words``, however its lines are wrapped."""
    return " ".join(words.split()) in " ".join(page(name).split())


# Every fenced block of the README and of the pages its blocks moved to, in order, with what runs or checks it.
BLOCKS = {
    "README.md": [
        ("bash", "the install and the flagship's run: tests/test_rerun.py runs the flagship, .ci/run the install"),
        ("bash", "the install and the test command: .ci/run's own (test_the_test_command_is_what_ci_runs)"),
        ("yaml", "test_the_pipeline_tour_runs"),
        ("", "test_the_validation_example_is_what_flow_validate_prints"),
        ("python", "tests/test_sweep.py: test_the_readmes_python_example_runs"),
        ("bash", "tests/test_sweep.py: test_the_readmes_sweep_commands_print_its_table"),
        ("", "tests/test_sweep.py: the sweep's table, compared with what the command prints"),
        ("bash", "tests/test_sweep.py: the sweep on an existing Ray cluster"),
        ("python", "test_the_readme_operator_example_runs_in_a_pipeline"),
        ("toml", "test_the_readme_entry_point_names_the_operator_as_the_authors_page_does"),
    ],
    "pipelines.md": [
        ("", "test_the_validation_example_is_what_flow_validate_prints"),
        ("yaml", "test_the_loop_example_is_the_closed_loop_pipelines_own"),
    ],
    "distributed.md": [("python", "test_a_plain_zenoh_program_meets_a_running_pipeline_as_the_page_says")],
    "recordings.md": [
        ("yaml", "test_the_record_and_replay_example_records_what_it_replays"),
        ("yaml", "test_the_remap_example_plays_the_segments_as_one_stream"),
        ("yaml", "test_the_rerun_example_draws_the_robot_and_the_trail"),
    ],
    "cli.md": [],
    "methods.md": [],
    "papers.md": [],
}


def test_every_block_of_the_readme_and_its_pages_is_one_the_tests_run():
    for name, expected in BLOCKS.items():
        languages = [language for language, _ in fenced(name)]
        assert languages == [language for language, _ in expected], (name, languages)


def test_the_readme_is_a_door():
    """At most about 250 lines, and every page of docs/ one click away."""
    text = page("README.md")
    assert len(text.splitlines()) <= 260, len(text.splitlines())
    linked = set(re.findall(r"\]\(docs/([\w.]+\.md)", text))
    assert linked == {path.name for path in DOCS.glob("*.md")}, {path.name for path in DOCS.glob("*.md")} ^ linked


def test_the_pipelines_table_says_what_each_pipeline_records_and_shows(monkeypatch):
    """README, Pipelines: a row for each file of pipelines/, naming the recording a run of it leaves ("records") and
    the .rrd its views are saved to ("shows"), each where the pipeline has one and only there."""
    monkeypatch.chdir(ROOT)  # the pipelines' paths, as the README runs them
    rows = re.findall(r"^\| `(pipelines/\w+\.yaml)` \| (.*) \|$", page("README.md"), re.M)
    assert sorted(name for name, _ in rows) == sorted(
        f"pipelines/{path.name}" for path in ROOT.glob("pipelines/*.yaml")
    )
    for name, row in rows:
        loaded = pipeline.load(name)
        views = view_config(loaded, [recording_group_of(loaded)], None, None)
        said = [re.findall(rf"{verb} `([^`]+)`", row) for verb in ("records", "shows")]
        leaves = [[loaded.spec.record.path] if loaded.spec.record else [], [views.path] if views else []]
        assert said == leaves, name


def anchors(text: str) -> set[str]:
    """The anchors of a page's headings, as GitHub makes them (a repeated heading gets -1, -2, ...)."""
    seen: dict[str, int] = {}
    for heading in re.findall(r"^#+ (.*)$", re.sub(r"```.*?```", "", text, flags=re.S), re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")
        seen[slug] = seen.get(slug, -1) + 1
        yield slug if seen[slug] == 0 else f"{slug}-{seen[slug]}"


def test_every_link_of_the_readme_and_the_docs_leads_to_a_file_and_heading_that_exist():
    for source in [README, *sorted(DOCS.glob("*.md"))]:
        for target in re.findall(r"\]\(([^)\s]+)\)", source.read_text()):
            if target.startswith(("http://", "https://")):
                continue
            path, _, anchor = target.partition("#")
            where = (source.parent / path).resolve() if path else source
            assert where.exists(), (source.name, target)
            if anchor:
                assert anchor in set(anchors(where.read_text())), (source.name, target)


# Paths the pages name as history, not as where something is now.
FORMER = {"flowcore/runtime.py": "performance.md: the module the runtime package was split from"}


def test_every_path_and_module_the_readme_and_the_docs_name_exists():
    """A file or folder of the repository (`operators/swivel/human_arm.py`) or a module (`operators.robots.load`)
    named in a code span is there: a move that leaves a page pointing at the old place fails here."""
    top = "flowcore|operators|pipelines|recordings|tests|benchmarks|docs"
    for source in [README, *sorted(DOCS.glob("*.md"))]:
        for span in re.findall(r"`([^`\n]+)`", source.read_text()):
            for path in re.findall(rf"(?<![\w/.@*])((?:{top})/[\w/.\-]*\w)(?![\w*])", span):
                assert (ROOT / path).exists() or path in FORMER, (source.name, path)
            for name in re.findall(r"(?<![\w/.@])((?:flowcore|operators|benchmarks|recordings)(?:\.\w+)+)", span):
                parts = name.split(".")
                modules = [i for i in range(1, len(parts) + 1) if module_file(parts[:i]).exists()]
                assert modules and modules[-1] >= len(parts) - 1, (source.name, name)  # at most an attribute beyond


def module_file(parts: list[str]) -> Path:
    """The file of the module named by ``parts``: a module's .py, or a package's __init__.py."""
    base = ROOT.joinpath(*parts)
    return base.with_suffix(".py") if base.with_suffix(".py").exists() else base / "__init__.py"


def test_the_test_command_is_what_ci_runs():
    """The README's install and test command are the steps .ci/run takes on a clean clone."""
    command = blocks("README.md", "bash")[1].strip()
    assert command == 'python3 -m venv .venv && . .venv/bin/activate && pip install -e ".[test]" && python -m pytest -q'
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    for step in command.split(" && "):
        assert step in ci, step
    assert blocks("README.md", "bash")[0].startswith(
        "python3 -m venv .venv && . .venv/bin/activate && pip install -e ."
    )


def test_the_readme_operator_example_runs_in_a_pipeline(tmp_path, namespace):
    block = next(b for b in blocks("README.md", "python") if "class ThresholdOperator" in b)
    scope: dict = {}
    exec(compile(block, "README.md", "exec"), scope)
    registry.register("threshold", scope["ThresholdOperator"])
    pipe = load_text(
        tmp_path,
        f"""
name: readme
namespace: {namespace}
operators:
  - {{name: wave, type: generator, params: {{message: Scalar, frequency_hz: 2, rate_hz: 100, count: 100}}, outputs: {{out: x}}}}
  - {{name: detect, type: threshold, params: {{level: 0.9}}, inputs: {{in: x}}, outputs: {{crossed: events}}}}
  - {{name: sink, type: test_collect, inputs: {{a: events}}}}
""",
    )
    code, ops, _ = run(pipe)
    assert code == 0
    assert ops["detect"].counters["crossings"] == 2
    assert [data["kind"] for _, _, data in ops["sink"].seen] == ["threshold", "threshold"]


def test_the_readme_entry_point_names_the_operator_as_the_authors_page_does():
    """The README's registration is the entry point that docs/operators.md's package declares (and tests/test_docs.py
    installs), for the same class."""
    import tomllib

    readme = tomllib.loads(blocks("README.md", "toml")[0])["project"]["entry-points"]["flowcore.operators"]
    authors = tomllib.loads(blocks("operators.md", "toml")[0])["project"]["entry-points"]["flowcore.operators"]
    assert readme == {"threshold": authors["threshold"]}


def test_the_pipeline_tour_runs(tmp_path, namespace):
    """The README's first pipeline is one: it validates and runs, its sink getting the generator's 40 samples."""
    block = blocks("README.md", "yaml")[0]
    assert "namespace: hello " in block
    assert yaml.safe_load(block) == yaml.safe_load((ROOT / "pipelines" / "hello.yaml").read_text())  # as it says
    code, ops, runtime = run(load_text(tmp_path, block.replace("namespace: hello ", f"namespace: {namespace} ")))
    assert code == 0
    sink = next(runner for runner in runtime.runners if runner.name == "sink")
    assert sink.stats.received == 40


BAD = """\
name: bad
operators:
  - name: src
    type: generatr
    outputs: {out: signal}
  - name: sink
    type: print
    inputs:
      in: x
"""


def test_the_validation_example_is_what_flow_validate_prints(tmp_path):
    """The README's (and docs/pipelines.md's) two problems, at the lines it names, are what `flow validate` says."""
    shown = blocks("README.md", "")[0].splitlines()
    assert blocks("pipelines.md", "")[0].splitlines() == shown
    (tmp_path / "pipelines").mkdir()
    (tmp_path / "pipelines" / "bad.yaml").write_text(BAD)
    flow = subprocess.run(
        [sys.executable, "-m", "flowcore.cli", "validate", "pipelines/bad.yaml"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert flow.returncode == 2
    printed = (flow.stdout + flow.stderr).splitlines()
    for line in shown:
        assert any(got.startswith(line.removesuffix("...")) for got in printed), (line, printed)


def test_the_loop_example_is_the_closed_loop_pipelines_own():
    block = next(b for b in blocks("pipelines.md", "yaml") if "feedback: true" in b)
    shipped = yaml.safe_load((ROOT / "pipelines" / "closed_loop.yaml").read_text())["operators"]
    assert yaml.safe_load(block) == [operator for operator in shipped if operator["name"] in ("controller", "arm")]


def in_the_repository_root(tmp_path, monkeypatch) -> Path:
    """A working directory where the pages' relative paths hold (recordings/), with an out/ of the test's own."""
    (tmp_path / "recordings").symlink_to(ROOT / "recordings")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_the_record_and_replay_example_records_what_it_replays(tmp_path, monkeypatch, namespace):
    """docs/recordings.md: the replay's outputs are every recorded channel of its keys, on its recorded key, and
    `record:` takes every key of the pipeline: the train trajectory's channels, sample for sample."""
    in_the_repository_root(tmp_path, monkeypatch)
    block = blocks("recordings.md", "yaml")[0]
    code, _, _ = run(load_text(tmp_path, f"name: replayed\nnamespace: {namespace}\n{block}"))
    assert code == 0
    source = {c.key: c.count for c in recording.channels(ROOT / "recordings" / "swivel.mcap")}
    recorded = {c.key: c.count for c in recording.channels(tmp_path / "out" / "run.mcap")}
    train = {key: count for key, count in source.items() if key.startswith("swivel/train/")}
    assert len(train) == 6 and recorded == {f"{namespace}/{key}": count for key, count in train.items()}


def test_the_remap_example_plays_the_segments_as_one_stream(tmp_path, monkeypatch, namespace):
    """docs/recordings.md: 'train and then test1-4 come out as one `hand_pose` (Vector) and one `swivel_angle`
    (Scalar)', in log-time order."""
    in_the_repository_root(tmp_path, monkeypatch)
    params = yaml.safe_load(textwrap.dedent(blocks("recordings.md", "yaml")[1]))["params"]
    operators = [
        {"name": "demonstration", "type": "replay", "params": params},
        {
            "name": "sink",
            "type": "test_collect",
            "params": {"ports": 2},
            "inputs": {"a": "hand_pose", "b": "swivel_angle"},
        },
    ]
    code, ops, _ = run(
        load_text(tmp_path, yaml.safe_dump({"name": "merged", "namespace": namespace, "operators": operators}))
    )
    assert code == 0
    source = {c.key: c.count for c in recording.channels(ROOT / "recordings" / "swivel.mcap")}
    seen = ops["sink"].seen
    for port, field in (("a", "hand_pose"), ("b", "swivel_angle")):
        times = [time_ns for got, time_ns, _ in seen if got == port]
        assert len(times) == sum(n for key, n in source.items() if key.endswith(f"/{field}")) == 8000
        assert times == sorted(times)


def test_the_rerun_example_draws_the_robot_and_the_trail(tmp_path, namespace):
    """docs/recordings.md's `rerun:` section on pipelines/robot_demo.yaml's keys: the arm drawn as the robot, the
    end effector's path as a trail."""
    section = yaml.safe_load(blocks("recordings.md", "yaml")[2])["rerun"]
    demo = yaml.safe_load((ROOT / "pipelines" / "robot_demo.yaml").read_text())
    demo.update(namespace=namespace, rerun={**section, "path": str(tmp_path / "demo.rrd")})
    demo.pop("record")
    demo["operators"][0]["params"]["duration_s"] = 1
    code, _, _ = run(load_text(tmp_path, yaml.safe_dump(demo)))
    assert code == 0
    temporal, _ = read_rrd(tmp_path / "demo.rrd")
    assert any(entity.startswith(f"/{namespace}/robot/state/robot/") for entity in temporal), sorted(temporal)
    assert f"/{namespace}/robot/ee_pose\\#path" in temporal, sorted(temporal)


def in_a_network_namespace(command: str, cwd: Path, timeout: float) -> subprocess.CompletedProcess:
    """``command`` run by sh in a network namespace of its own with its loopback up, where no other run on this
    machine holds 7447; skipped (failed under CI) where the machine allows no namespace."""
    try:
        result = subprocess.run(
            ["unshare", "--net", "sh", "-c", f"ip link set lo up && {command}"],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except FileNotFoundError as error:
        unavailable(f"needs unshare: {error}")
    if result.returncode != 0 and "unshare" in result.stderr:
        unavailable(f"this machine allows no network namespace here: {result.stderr.strip()}")
    return result


CLIENT = """\
import socket, subprocess, sys, time
import zenoh
flow = subprocess.Popen([sys.executable, "-m", "flowcore.cli", "run", sys.argv[1], "--quiet"], stderr=subprocess.DEVNULL)
for _ in range(3000):  # until the pipeline listens on 7447
    try:
        socket.create_connection(("127.0.0.1", 7447), 0.1).close()
        break
    except OSError:
        time.sleep(0.01)
{snippet}
heard = []
subscriber = session.declare_subscriber("plain/**", lambda sample: heard.append(str(sample.key_expr)))
for _ in range(3000):
    if heard:
        break
    time.sleep(0.01)
flow.kill()
flow.wait()
session.close()
print(heard[0] if heard else "nothing heard")
"""


def test_a_plain_zenoh_program_meets_a_running_pipeline_as_the_page_says(tmp_path):
    """docs/distributed.md: 'A plain zenoh-python program meets a running pipeline with' its snippet. In a network
    namespace of its own, where the pipeline is the first flowcore process and holds 7447."""
    (tmp_path / "plain.yaml").write_text(
        "name: plain\nnamespace: plain\noperators:\n"
        "  - {name: source, type: generator, params: {message: Scalar, rate_hz: 100, count: 100000, realtime: true},"
        " outputs: {out: signal}}\n"
    )
    (tmp_path / "client.py").write_text(CLIENT.format(snippet=blocks("distributed.md", "python")[0]))
    result = in_a_network_namespace(f"{sys.executable} client.py plain.yaml", tmp_path, 120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "plain/signal", result.stdout
