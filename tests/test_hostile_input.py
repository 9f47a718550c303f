"""Hostile and malformed input: one clear line naming the file, field or option, exit 2, and
nothing started (no session, campaign, benchmark or server), never a traceback."""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import typer.rich_utils
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError
from typer.testing import CliRunner

from executive.cli import _check_out_dir, _writable_folder, app, json_default
from executive.config import VLMConfig
from executive.faults.spec import FaultFileError, load_faults
from executive.safe_load import (
    MAX_DEPTH,
    ConfigFileError,
    load_data,
    load_json_text,
    load_yaml_text,
)
from executive.sim.object_sets import ObjectSetError, load_object_set
from perception.region_reply import MAX_AROUND, RegionReplyError, parse_region_reply
from trees.loader import TreeFileError, check_tree, check_tree_text, load_tree_text

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "objects"
# /proc takes no files on Linux, even for root (whom file modes do not stop)
PROC_WRITABLE = not Path("/proc").is_dir() or _writable_folder(Path("/proc"))


class Started(AssertionError):
    """A session, campaign, benchmark or server was started though the input was bad."""


@pytest.fixture(autouse=True)
def nothing_starts(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every runner the CLI can reach fails the test if it is called."""
    import executive.bench.ablation
    import executive.bench.perf
    import executive.faults.campaign
    import executive.runner
    import executive.service
    import executive.sim.session
    import executive.sim.snapshot

    def started(*args: Any, **kwargs: Any) -> None:
        raise Started("started before the input was checked")

    for module, name in ((executive.sim.session, "run_simulated"),
                         (executive.faults.campaign, "run_campaign"),
                         (executive.runner, "run_episodes"),
                         (executive.bench.ablation, "run_ablation"),
                         (executive.bench.perf, "run_perf"),
                         (executive.service, "serve"),
                         (executive.sim.snapshot, "observe_scene")):
        monkeypatch.setattr(module, name, started)
    # one wide error box: a message is one line, whatever its length
    monkeypatch.setattr(typer.rich_utils, "MAX_WIDTH", 1000)
    monkeypatch.delenv("HANDOVER_VLM_BASE_URL", raising=False)
    monkeypatch.delenv("HANDOVER_VLM_API_KEY", raising=False)


def cli(*args: str, env: dict[str, str] | None = None) -> tuple[int, str]:
    result = CliRunner().invoke(app, list(args), env=env)
    assert not isinstance(result.exception, Started), result.output
    return result.exit_code, result.output


def usage_error(*args: str, env: dict[str, str] | None = None) -> str:
    """Run the command, assert exit 2 with one message line in the error box and no
    traceback; the message line."""
    code, output = cli(*args, env=env)
    assert code == 2, output
    assert "Traceback" not in output
    box = output[output.index("╭"):output.rindex("╯")].splitlines()
    content = [line.strip("│ ") for line in box[1:-1]]
    assert len(content) == 1, output
    return content[0]


# ------------------------------------------------------------------- 1: results as JSON
def test_json_default_writes_paths_and_numpy_values() -> None:
    data = {"path": Path("/x/y"), "f": np.float32(1.5), "i": np.int64(3), "b": np.bool_(True),
            "a": np.arange(3)}
    assert json.loads(json.dumps(data, default=json_default)) == {
        "path": "/x/y", "f": 1.5, "i": 3, "b": True, "a": [0, 1, 2]}
    with pytest.raises(TypeError, match="object"):
        json.dumps(object(), default=json_default)


def test_run_json_holds_the_objects_folder_as_text(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """The request's ``sim.objects_dir`` (a Path) was the TypeError after a whole session."""
    import executive.cli
    from executive.platform import WorldFacts
    from executive.session_result import SessionResult, StepRecord

    def fake(cfg: Any, *args: Any, **kwargs: Any) -> SessionResult:
        return SessionResult("success", "handed over", {"Deliver": StepRecord("SUCCESS")},
                             1.0, 1.0, facts=WorldFacts(object_position=(0.5, 0.0, 0.1)))

    # the session itself is not the point: the JSON written after it is
    monkeypatch.setattr(executive.cli, "_run_simulated", fake)
    out = tmp_path / "x.json"
    code, output = cli("run", "--objects", str(EXAMPLES), "--object", "spatula",
                       "--json", str(out))
    assert code == 0, output
    data = json.loads(out.read_text())
    assert data["request"]["sim"]["objects_dir"] == str(EXAMPLES)
    assert data["facts"] == {"object_position": [0.5, 0.0, 0.1]}


# ------------------------------------------------------------ 2: output paths, up front
def _bad_outputs(tmp_path: Path, name: str) -> Iterator[tuple[str, str]]:
    """(value, what the message says) for each kind of unwritable output file."""
    (tmp_path / name).mkdir()
    yield str(tmp_path / name), "is a folder"
    yield str(tmp_path / "missing" / name), "does not exist"
    yield f"/dev/null/{name}", "/dev/null is not a folder"
    if not PROC_WRITABLE:
        yield f"/proc/{name}", "cannot write files in /proc"


COMMANDS = [
    ("run", "--object", "mug"),
    ("faults", "--kinds", "estop", "--seeds", "1"),
    ("bench", "ablation", "--trials", "1", "--instances", "1", "--physical", "0",
     "--categories", "mug"),
    ("bench", "perf", "--quick"),
]


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: " ".join(c[:2]))
def test_unwritable_json_is_refused_before_anything_runs(command: tuple[str, ...],
                                                         tmp_path: Path) -> None:
    for value, message in _bad_outputs(tmp_path, "x.json"):
        line = usage_error(*command, "--json", value)
        assert "--json" in line and message in line, line


@pytest.mark.parametrize("command", [COMMANDS[1], COMMANDS[2]], ids=["faults", "ablation"])
def test_unwritable_report_is_refused_before_anything_runs(command: tuple[str, ...],
                                                           tmp_path: Path) -> None:
    for value, message in _bad_outputs(tmp_path, "r.md"):
        line = usage_error(*command, "--report", value)
        assert "--report" in line and message in line, line


@pytest.mark.parametrize(("option", "folder", "message"), [
    ("--record", "/dev/null/x", "/dev/null is not a folder: cannot make /dev/null/x"),
    ("--record", "/dev/null", "/dev/null is not a folder"),
    ("--record", "/proc/x/y", "cannot write files in /proc"),
])
def test_an_unusable_record_folder_is_refused_up_front(option: str, folder: str,
                                                       message: str) -> None:
    if folder.startswith("/proc") and PROC_WRITABLE:
        pytest.skip("/proc takes files here")
    line = usage_error("run", "--object", "mug", option, folder)
    assert option in line and message in line, line


def test_a_record_folder_that_would_be_made_is_accepted_and_not_made(tmp_path: Path) -> None:
    folder = tmp_path / "a" / "b"
    _check_out_dir(folder, "--record")
    _check_out_dir(tmp_path, "--record")
    assert not folder.exists() and list(tmp_path.iterdir()) == []  # the probe is gone too


def test_other_outputs_are_checked_too(tmp_path: Path) -> None:
    line = usage_error("serve", "--sessions", "/dev/null/x")
    assert "--sessions" in line and "/dev/null is not a folder" in line
    line = usage_error("prompt", "--object", "mug", "--out", "/dev/null/p.png")
    assert "--out" in line and "/dev/null is not a folder" in line
    line = usage_error("tree", "--format", "dot", "--out", str(tmp_path))
    assert "--out" in line and "is a folder" in line


# ------------------------------------------------------------- 3: bounded config files
DEEP_JSON = "[" * 20_000 + "]" * 20_000
DEEP_YAML_FLOW = "[" * 20_000 + "]" * 20_000
DEEP_YAML_BLOCK = "".join(" " * i + "a:\n" for i in range(1_000))
BIG_INT = "9" * 5_000


@pytest.mark.parametrize(("text", "message"), [
    (DEEP_JSON, f"line 1: nested deeper than {MAX_DEPTH}"),
    ('[{"kind": "estop", "seed": ' + BIG_INT + "}]", "[0].seed is out of range: an integer "
                                                    "of 5000 characters"),
    ('{"a": [1, 2, 99999999999999999999]}', "a[2] is out of range"),
    ('{"a": NaN}', "a must be finite, got nan"),
    ('{"a": {"b": [0.0, 1e999]}}', "a.b must be finite, got inf at a.b[1]"),
    ('{"a": -Infinity}', "a must be finite"),
    ('{"a": ', "is not valid JSON"),
    ('"' + '\\"' * 50_000, "is not valid JSON"),  # an escaped quote run: the scan stays linear
])
def test_json_outside_the_bounds_is_a_config_file_error(text: str, message: str) -> None:
    with pytest.raises(ConfigFileError) as info:
        load_json_text(text, "f.json")
    assert str(info.value).startswith("f.json: ") and message in str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(("text", "message"), [
    (DEEP_YAML_FLOW, f"nested deeper than {MAX_DEPTH}"),
    (DEEP_YAML_BLOCK, f"line {MAX_DEPTH}: nested deeper than {MAX_DEPTH}"),
    ("- kind: estop\n  seed: " + BIG_INT + "\n", "[0].seed is out of range"),
    ("a: 0x" + "f" * 100 + "\n", "a is out of range"),
    ("a: .inf\n", "a must be finite, got inf"),
    ("a: &x [1, 2]\nb: *x\n", "line 2: YAML aliases (*x) are not supported"),
    ("a: !!python/object/apply:os.system [ls]\n", "is not valid YAML"),
    ("a: 2001-13-45\n", "a value YAML cannot convert"),
    ("a: [1, 2\n", "is not valid YAML"),
    ("!!int \n", "a value YAML cannot convert (IndexError"),  # PyYAML's own IndexError
    ("a: !!float\n", "a value YAML cannot convert"),
])
def test_yaml_outside_the_bounds_is_a_config_file_error(text: str, message: str) -> None:
    with pytest.raises(ConfigFileError) as info:
        load_yaml_text(text, "f.yaml")
    assert str(info.value).startswith("f.yaml: ") and message in str(info.value)
    assert "\n" not in str(info.value)


def test_files_that_are_not_regular_files_are_refused(tmp_path: Path) -> None:
    big = tmp_path / "big.json"
    big.write_text("[" + "1, " * 400_000 + "1]")
    cases = [(tmp_path, "is a folder, not a file"), (tmp_path / "nope.json", "does not exist"),
             (big, "is larger than")]
    if Path("/dev/zero").exists():
        cases.append((Path("/dev/zero"), "is not a regular file"))
    for path, message in cases:
        with pytest.raises(ConfigFileError, match=re.escape(message)):
            load_data(path)
    binary = tmp_path / "b.yaml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ConfigFileError, match="is not UTF-8 text"):
        load_data(binary)


def test_well_formed_data_within_the_bounds_loads() -> None:
    nested: Any = 1
    for _ in range(MAX_DEPTH - 1):
        nested = [nested]
    assert load_json_text(json.dumps(nested), "ok.json") == nested
    assert load_yaml_text(json.dumps(nested), "ok.yaml") == nested
    assert load_json_text('{"s": "[[[[\\"{{"}', "s.json") == {"s": '[[[["{{'}
    assert load_yaml_text("a: 9223372036854775807\nb: -1.5e+3\n", "y") == {
        "a": 2**63 - 1, "b": -1500.0}


_JUNK = st.text(alphabet=st.sampled_from(list('[]{}()"\'\\:,-#&*!|>%@` \n\t0123456789aeE.')),
                max_size=200)


@st.composite
def _nested(draw: st.DrawFn) -> str:
    """Random brackets nested to a random depth (up to far past the bound), with junk."""
    depth = draw(st.integers(0, 3_000))
    opening = draw(st.lists(st.sampled_from(["[", "{", '{"k": ', "- ", "a:\n  "]),
                            min_size=1, max_size=4))
    closing = {"[": "]", "{": "}", '{"k": ': "}", "- ": "", "a:\n  ": ""}
    inner = draw(_JUNK)
    heads = [opening[i % len(opening)] for i in range(depth)]
    return draw(_JUNK) + "".join(heads) + inner + "".join(closing[h] for h in reversed(heads))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_nested(), st.sampled_from(["json", "yaml"]))
def test_any_nesting_loads_or_raises_the_typed_error(text: str, fmt: str) -> None:
    loader = load_json_text if fmt == "json" else load_yaml_text
    try:
        loader(text, "f")
    except ConfigFileError as exc:
        assert str(exc).startswith("f: ") and "\n" not in str(exc)


# pieces of YAML syntax, tags and number forms that PyYAML's constructors trip over
_YAML_BITS = st.lists(st.sampled_from([
    "!!int ", "!!float ", "!!binary ", "!!timestamp ", "!!bool ", "!!set ", "!!omap ",
    "!!pairs ", "!x ", ".inf", ".nan", "0x", "0o", "0b", "1:2", "<<: ", "&a ", "*a", "? ",
    "---\n", "...\n", "%YAML 1.1\n", "2001-12-14t21:59:43.10-05:00", "[", "]", "{", "}",
    ":", ",", "-", " ", "\n", "  ", "1", "9" * 30, "e", "+", ".", "'", '"']), max_size=40
).map("".join)


@settings(max_examples=400, deadline=None)
@given(st.text(max_size=300) | _JUNK | _YAML_BITS, st.sampled_from(["json", "yaml"]))
def test_any_text_loads_or_raises_the_typed_error(text: str, fmt: str) -> None:
    loader = load_json_text if fmt == "json" else load_yaml_text
    try:
        loader(text, "f")
    except ConfigFileError as exc:
        assert str(exc).startswith("f: ") and "\n" not in str(exc)


@pytest.mark.parametrize(("name", "text", "message"), [
    ("deep.json", DEEP_JSON, "nested deeper than"),
    ("deep.yaml", DEEP_YAML_FLOW, "nested deeper than"),
    ("block.yaml", DEEP_YAML_BLOCK, "nested deeper than"),
    ("big.json", '[{"kind": "estop", "seed": ' + BIG_INT + "}]", "[0].seed is out of range"),
    ("big.yaml", "- kind: estop\n  seed: " + BIG_INT + "\n", "[0].seed is out of range"),
    ("seed.yaml", "- kind: estop\n  seed: 99999999999\n", "seed: Input should be less than"),
    ("late.yaml", "- kind: estop\n  when: {at: 1.0e+30}\n", "when.at: Input should be less"),
])
def test_hostile_fault_files(tmp_path: Path, name: str, text: str, message: str) -> None:
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(FaultFileError) as info:
        load_faults(path)
    assert str(path) in str(info.value) and message in str(info.value)
    line = usage_error("run", "--object", "mug", "--faults", str(path))
    assert "--faults" in line and message in line


def test_a_fault_file_that_is_a_folder(tmp_path: Path) -> None:
    line = usage_error("run", "--object", "mug", "--faults", str(tmp_path))
    assert "--faults" in line and "cannot read the fault file: it is a folder" in line


def _deep_xml(depth: int) -> str:
    return ('<root BTCPP_format="4"><BehaviorTree ID="M">' + "<Sequence>" * depth
            + "<AlwaysSuccess/>" + "</Sequence>" * depth + "</BehaviorTree></root>")


def test_a_deep_tree_file_is_one_issue_and_a_usage_error(tmp_path: Path) -> None:
    text = _deep_xml(1_000)
    (issue,) = check_tree_text(text)
    assert issue.line == 1 and "nested deeper than 64" in issue.message
    with pytest.raises(TreeFileError):
        load_tree_text(text)
    path = tmp_path / "deep.xml"
    path.write_text(text)
    assert check_tree(path) == [issue]
    line = usage_error("tree", "--check", str(path))
    assert "--check" in line and f"{path}:1: elements nested deeper than 64" in line
    for bad, message in ((tmp_path, "is a folder"), (tmp_path / "no.xml", "does not exist")):
        line = usage_error("tree", "--check", str(bad))
        assert "--check" in line and message in line


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2_000), st.sampled_from(["Sequence", "Fallback", "Inverter", "x"]))
def test_any_tree_nesting_gives_issues_not_exceptions(depth: int, tag: str) -> None:
    text = _deep_xml(depth).replace("Sequence", tag)
    too_deep = [i for i in check_tree_text(text) if "nested deeper than" in i.message]
    # root, BehaviorTree and the leaf are three of the 64 levels
    assert bool(too_deep) == (depth > MAX_DEPTH - 3)


def _object_set(tmp_path: Path, description: str | None) -> Path:
    """The example set with mallet.json replaced by ``description`` (None: a folder)."""
    import shutil

    folder = tmp_path / "set"
    shutil.copytree(EXAMPLES, folder)
    target = folder / "mallet.json"
    target.unlink()
    if description is None:
        target.mkdir()
    else:
        target.write_text(description)
    return folder


@pytest.mark.parametrize(("description", "message"), [
    (DEEP_JSON, "mallet.json: line 1: nested deeper than"),
    ('{"category": "hammer", "human": {"links": ["grip"]}, "resting_rpy": [0, 0, '
     + BIG_INT + "]}", "mallet.json: resting_rpy[2] is out of range"),
    ('{"category": "hammer", "human": {"links": ["grip"]}, "resting_rpy": [0, NaN, 0]}',
     "mallet.json: resting_rpy must be finite"),
    (None, "mallet.json"),
])
def test_hostile_object_descriptions(tmp_path: Path, description: str | None,
                                     message: str) -> None:
    folder = _object_set(tmp_path, description)
    with pytest.raises(ObjectSetError) as info:
        load_object_set(folder)
    assert message in str(info.value)
    line = usage_error("run", "--objects", str(folder), "--object", "spatula")
    assert "--objects" in line and message in line


def test_replay_reads_its_session_files_bounded(tmp_path: Path) -> None:
    (tmp_path / "tree.json").write_text(DEEP_JSON)
    (tmp_path / "transitions.jsonl").write_text("")
    line = usage_error("replay", str(tmp_path))
    assert "SESSION" in line and "nested deeper than" in line
    (tmp_path / "tree.json").write_text("[]")
    (tmp_path / "transitions.jsonl").write_text(DEEP_JSON + "\n")
    line = usage_error("replay", str(tmp_path))
    assert "SESSION" in line and "nested deeper than" in line


# ------------------------------------------------------------- 4: the VLM's URL and key
@pytest.mark.parametrize("url", ["ftp://x", "http://", "https:///v1", "x", "HTTP://X/v1",
                                 "http://x:99999/v1", "http://a b/v1", "http://x/v1\n",
                                 "file:///etc/passwd", "http://[::1/v1"])
def test_a_bad_base_url_is_refused_in_the_config_and_the_cli(url: str) -> None:
    with pytest.raises(ValidationError, match="base_url"):
        VLMConfig(base_url=url)
    line = usage_error("run", "--object", "mug", "--vlm-base-url", url)
    assert "--vlm-base-url" in line and "base_url" in line
    line = usage_error("bench", "ablation", "--grounder", "vlm", "--vlm-base-url", url)
    assert "--vlm-base-url" in line


def test_credentials_in_a_refused_url_are_not_shown() -> None:
    with pytest.raises(ValidationError) as info:
        VLMConfig(base_url="ftp://me:sk-secret@host/v1")
    assert "sk-secret" not in str(info.value)
    line = usage_error("run", "--object", "mug", "--vlm-base-url", "ftp://me:sk-secret@h/v1")
    assert "sk-secret" not in line


@pytest.mark.parametrize("url", ["http://127.0.0.1:8000/v1", "https://api.openai.com/v1",
                                 "http://[::1]:8000/v1", "https://me:key@vlm.example.com/v1"])
def test_good_base_urls_are_accepted(url: str) -> None:
    assert VLMConfig(base_url=url).client_options().base_url == url


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=40) | st.builds("{}://{}".format, st.sampled_from(
    ["http", "https", "ftp", "HTTP", ""]), st.text(max_size=20)))
def test_a_url_the_config_takes_the_client_takes(url: str) -> None:
    try:
        cfg = VLMConfig(base_url=url)
    except ValidationError:
        return
    if cfg.configured:
        cfg.client_options()  # never the ValueError mid-session


@pytest.mark.parametrize("key", ["ab\ncd", "a b", "ké", "a\tb", "a\x7fb"])
def test_a_key_that_cannot_be_a_header_is_refused_up_front(key: str) -> None:
    env = {"HANDOVER_VLM_API_KEY": key}
    line = usage_error("run", "--object", "mug", "--vlm-base-url", "http://127.0.0.1:9/v1",
                       env=env)
    assert "--vlm-key-env" in line and "$HANDOVER_VLM_API_KEY" in line
    assert key not in line  # a secret is never quoted
    line = usage_error("bench", "ablation", "--grounder", "vlm", "--vlm-base-url",
                       "http://127.0.0.1:9/v1", env=env)
    assert "$HANDOVER_VLM_API_KEY" in line


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"),
               max_size=30))
def test_a_key_the_config_takes_the_client_takes(monkeypatch: pytest.MonkeyPatch,
                                                 key: str) -> None:
    from perception.vlm_client import VLMClient

    monkeypatch.setenv("HANDOVER_VLM_API_KEY", key)
    cfg = VLMConfig(base_url="http://127.0.0.1:9/v1")
    try:
        cfg.check_api_key()
    except ValueError:
        return
    VLMClient(cfg.client_options())


# --------------------------------------------------- 5: the text around a region answer
ANSWER = "human:[1, 2, 3], robot:[7, 8, 9]"


@pytest.mark.parametrize(("text", "message"), [
    ("x" * (MAX_AROUND + 1) + " " + ANSWER, "characters of text before the first pair"),
    (ANSWER + " " + "junk " * 100, "characters of text after the last pair"),
    ("human:[1, 2, 3] " + "y" * 300 + " robot:[7, 8, 9]", "between two pairs"),
    (ANSWER + "z" * 5000, "longer than 4000"),
])
def test_an_answer_in_a_long_text_is_rejected(text: str, message: str) -> None:
    with pytest.raises(RegionReplyError, match=message) as info:
        parse_region_reply(text, 25)
    assert len(str(info.value)) < 200


def test_a_short_lead_in_and_trailing_text_are_accepted() -> None:
    lead, tail = "a" * MAX_AROUND, "b" * MAX_AROUND
    assert parse_region_reply(f"\n {lead} {ANSWER} {tail} \n", 25) == ((1, 2, 3), (7, 8, 9))


# words, digits and punctuation without ':', '=' or brackets: never a pair of their own
_PROSE = st.text(alphabet=st.sampled_from(list("abcdehnrtu HUMAN ROBOT0123456789.,!?'\n")),
                 max_size=2 * MAX_AROUND + 50)


@settings(max_examples=400, deadline=None)
@given(_PROSE, _PROSE)
def test_the_answer_parses_exactly_when_the_text_around_it_is_short(lead: str,
                                                                    tail: str) -> None:
    text = f"{lead} {ANSWER} {tail}"
    short = len(lead.strip()) <= MAX_AROUND and len(tail.strip()) <= MAX_AROUND
    if short:
        assert parse_region_reply(text, 25) == ((1, 2, 3), (7, 8, 9))
    else:
        with pytest.raises(RegionReplyError, match="characters of text"):
            parse_region_reply(text, 25)
