"""The handover tree as a BehaviorTree.CPP v4 file: the same tree as the code built before,
the checker's findings with their lines, and trees written back as XML."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from pathlib import Path
from typing import Any

import py_trees
import pytest

import behaviours
from behaviours.common import KEYS, AsyncLeaf, HandoverLeaf
from executive.config import SessionConfig, TreeConfig, VLMConfig
from trees.handover import TREE_FILE, create_tree, ground_regions
from trees.loader import (
    PLACEHOLDERS,
    Issue,
    TreeFileError,
    check_tree,
    check_tree_text,
    load_tree,
    load_tree_text,
    tree_to_xml,
)
from trees.registry import LEAVES, NODES

Shape = tuple[str, str, dict[str, Any], list[Any]]


def shape(node: py_trees.behaviour.Behaviour) -> Shape:
    """A node's type, name, settings (memory, retries, time bound, grounder, back-off) and
    children, the way the code-built tree was captured."""
    params: dict[str, Any] = {}
    if isinstance(node, py_trees.composites.Composite):
        params["memory"] = node.memory  # type: ignore[attr-defined]
    if isinstance(node, py_trees.decorators.Retry):
        params["num_failures"] = node.num_failures
    if isinstance(node, py_trees.decorators.Timeout):
        params["duration"] = node.duration
    for attr in ("grounder_name", "back_off"):
        if hasattr(node, attr):
            params[attr] = getattr(node, attr)
    return type(node).__name__, node.name, params, [shape(c) for c in node.children]


def _handover(name_regions: list[Any]) -> Shape:
    """The handover tree with ``name_regions`` as the grounders' selector's children: the
    tree first captured from the code-built create_tree(), with the pick since wrapped in a
    fresh look (go to observe, perceive retried, a second look at an object the view cut)
    that is retried after a failed pick."""
    pick: Shape = ("Retry", "Pick", {"num_failures": 2}, [
        ("Sequence", "Look and pick", {"memory": True}, [
            ("Retreat", "Go to observe", {"back_off": 0.08}, []),
            # and, when the observation pose does not show it after a drop, a look where it fell
            ("Selector", "Find object", {"memory": True}, [
                ("Retry", "Look", {"num_failures": 3}, [
                    ("Perceive", "Perceive", {}, []),
                ]),
                ("LookWhereDropped", "Look where it fell", {}, []),
            ]),
            ("FrameObject", "Frame object", {}, []),
            ("Sequence", "Ground regions", {"memory": True}, [
                ("MakePrompt", "Make prompt", {}, []),
                ("Selector", "Name regions", {"memory": True}, name_regions),
            ]),
            ("SelectGrasp", "Select grasp", {}, []),
            ("Retry", "Grasp and lift", {"num_failures": 3}, [
                ("Sequence", "Try grasp", {"memory": True}, [
                    ("PlanGrasp", "Plan grasp", {}, []),
                    ("ExecuteGrasp", "Execute grasp", {}, []),
                    ("VerifyHeld", "Verify held", {}, []),
                ]),
            ]),
        ]),
    ])
    # the pick and the carry since wrapped in a fetch, started again after a drop in the carry
    return ("Selector", "Handover", {"memory": True}, [
        ("Sequence", "Deliver handover", {"memory": True}, [
            ("Retry", "Fetch", {"num_failures": 2}, [
                ("Sequence", "Pick and carry", {"memory": True}, [
                    ("MayFetch", "May fetch", {}, []),
                    pick,
                    ("TrackHuman", "Track human", {}, []),
                    # another pose only after no carry reached the last
                    ("Retry", "Serve", {"num_failures": 3}, [
                        ("Sequence", "Pose and carry", {"memory": True}, [
                            ("MayServe", "May serve", {}, []),
                            ("ComputeHandoverPose", "Compute handover pose", {}, []),
                            ("Deliver", "Deliver", {}, []),
                        ]),
                    ]),
                ]),
            ]),
            ("ReleaseOnPull", "Release on pull", {}, []),
            ("Retreat", "Retreat", {"back_off": 0.08}, []),
        ]),
        ("Sequence", "Safe abort", {"memory": True}, [
            ("Retreat", "Retreat holding", {"back_off": 0.08}, []),
        ]),
    ])


DEFAULT = _handover([("GroundWith", "Geometric grounder", {"grounder_name": "geometric"}, [])])
ORACLE = _handover([("GroundWith", "Oracle grounder", {"grounder_name": "oracle"}, [])])
VLM = _handover([
    ("Retry", "Ask VLM", {"num_failures": 3}, [
        ("Timeout", "VLM timeout", {"duration": 20.0}, [
            ("QueryVLM", "Query VLM", {}, []),
        ]),
    ]),
    ("GroundWith", "Geometric grounder", {"grounder_name": "geometric"}, []),
])

VLM_CONFIG = SessionConfig(vlm=VLMConfig(base_url="http://127.0.0.1:9"))
CONFIGS = {
    "geometric": (SessionConfig(), DEFAULT),
    "oracle": (SessionConfig(grounder="oracle"), ORACLE),
    "vlm": (VLM_CONFIG, VLM),
}


def _find(tree: Shape, name: str) -> Shape:
    if tree[1] == name:
        return tree
    for child in tree[3]:
        try:
            return _find(child, name)
        except KeyError:
            pass
    raise KeyError(name)


# ------------------------------------------------------------------------- the same tree


@pytest.mark.parametrize("variant", CONFIGS)
def test_the_file_builds_the_tree_the_code_built(variant: str) -> None:
    config, expected = CONFIGS[variant]
    assert shape(create_tree(config)) == expected


@pytest.mark.parametrize("variant", CONFIGS)
def test_ground_regions_is_the_trees_grounding_subtree(variant: str) -> None:
    config, expected = CONFIGS[variant]
    assert shape(ground_regions(config)) == _find(expected, "Ground regions")


def test_the_default_configuration_is_the_geometric_tree() -> None:
    assert shape(create_tree()) == DEFAULT


def test_configuration_values_reach_the_tree() -> None:
    config = SessionConfig(tree=TreeConfig(grasp_attempts=5),
                           vlm=VLMConfig(base_url="http://x", attempts=2, timeout=1.1))
    tree = shape(create_tree(config))
    assert _find(tree, "Grasp and lift")[2] == {"num_failures": 5}
    assert _find(tree, "Ask VLM")[2] == {"num_failures": 2}
    assert _find(tree, "VLM timeout")[2] == {"duration": 1.1}


@pytest.mark.parametrize("grounder", ["oracle", "geometric"])
def test_an_offline_grounder_asked_for_wins_over_a_configured_vlm(grounder: str) -> None:
    config = SessionConfig(grounder=grounder, vlm=VLMConfig(base_url="http://x"))
    expected = ORACLE if grounder == "oracle" else DEFAULT
    assert shape(create_tree(config)) == expected


def test_the_tree_file_is_packaged_next_to_the_module() -> None:
    assert TREE_FILE.name == "handover.xml" and TREE_FILE.is_file()
    assert Path(inspect.getfile(create_tree)).parent == TREE_FILE.parent


# ------------------------------------------------------------------------------ checking


def test_the_handover_file_checks_clean() -> None:
    assert check_tree(TREE_FILE) == []


TEXT = TREE_FILE.read_text()


def _line_of(text: str, mark: str) -> int:
    assert text.count(mark) == 1, f"{mark!r} is not unique"
    return text[: text.index(mark)].count("\n") + 1


# (old text, new text, the text on the reported line, what the message says)
BAD: dict[str, tuple[str, str, str, str]] = {
    "unknown node type": (
        '<TrackHuman name="Track human"', '<TrackHumen name="Track human"',
        "<TrackHumen", "unknown node type 'TrackHumen' (did you mean TrackHuman?)"),
    "missing port": (
        '<TrackHuman name="Track human" person="{person}"/>', '<TrackHuman name="Track human"/>',
        "<TrackHuman", "TrackHuman \"Track human\" is missing port 'person' (output "
        "HumanKeypoints: bind it to {person})"),
    "missing attribute": (
        '<GroundWith name="Oracle grounder" grounder="oracle"',
        '<GroundWith name="Oracle grounder"', '<GroundWith name="Oracle grounder"',
        "GroundWith \"Oracle grounder\" is missing attribute 'grounder' (one of oracle, "
        "geometric)"),
    "missing decorator attribute": (
        '<RetryUntilSuccessful name="Ask VLM" num_attempts="$(vlm.attempts)">',
        '<RetryUntilSuccessful name="Ask VLM">', '<RetryUntilSuccessful name="Ask VLM">',
        "RetryUntilSuccessful \"Ask VLM\" is missing attribute 'num_attempts' (an integer "
        ">= 1)"),
    "mistyped attribute": (
        'num_attempts="$(tree.grasp_attempts)"', 'num_attempts="three"', 'num_attempts="three"',
        "RetryUntilSuccessful \"Grasp and lift\": attribute 'num_attempts' is 'three': needs "
        "an integer >= 1"),
    "out of range attribute": (
        'msec="$(vlm.timeout_msec)"', 'msec="-5"', 'msec="-5"',
        "Timeout \"VLM timeout\": attribute 'msec' is '-5': needs a number > 0"),
    "bad enumeration value": (
        '<GroundWith name="Oracle grounder" grounder="oracle"',
        '<GroundWith name="Oracle grounder" grounder="vlm"', 'grounder="vlm"',
        "GroundWith \"Oracle grounder\": attribute 'grounder' is 'vlm': needs one of oracle, "
        "geometric"),
    "mistyped placeholder": (
        'num_attempts="$(tree.grasp_attempts)"', 'num_attempts="$(grounder)"',
        'num_attempts="$(grounder)"',
        "RetryUntilSuccessful \"Grasp and lift\": attribute 'num_attempts' is $(grounder), "
        "one of oracle, vlm, geometric: it needs an integer >= 1"),
    "unknown placeholder": (
        'num_attempts="$(vlm.attempts)"', 'num_attempts="$(vlm.attempt)"', "$(vlm.attempt)",
        "RetryUntilSuccessful \"Ask VLM\": attribute 'num_attempts': unknown configuration "
        "placeholder $(vlm.attempt) (did you mean vlm.attempts?)"),
    "unknown blackboard key": (
        'grasp_source="{grasp_source}"', 'grasp_source="{grasp_sorce}"', "{grasp_sorce}",
        "SelectGrasp \"Select grasp\": port 'grasp_source' is bound to unknown blackboard "
        "key 'grasp_sorce' (did you mean grasp_source?)"),
    "remapped blackboard key": (
        '<TrackHuman name="Track human" person="{person}"/>',
        '<TrackHuman name="Track human" person="{target}"/>', "<TrackHuman",
        "TrackHuman \"Track human\": port 'person' is bound to {target}, but TrackHuman uses "
        "the key 'person' (remapping is not supported)"),
    "literal port value": (
        'release="{release}"', 'release="released"', 'release="released"',
        "ReleaseOnPull \"Release on pull\": port 'release' must be bound to a blackboard key, "
        "{release}, not 'released'"),
    "unknown attribute": (
        '<Retreat name="Retreat" retreat="{retreat}"/>',
        '<Retreat name="Retreat" retreat="{retreat}" back_of="0.1"/>', 'back_of="0.1"',
        "Retreat \"Retreat\" has no port or attribute 'back_of' (did you mean back_off?) "
        "(it has: back_off, retreat)"),
    "scripting attribute": (
        '<Retreat name="Retreat" retreat="{retreat}"/>',
        '<Retreat name="Retreat" retreat="{retreat}" _skipIf="held"/>', '_skipIf="held"',
        "Retreat \"Retreat\": '_skipIf' (BT.CPP scripting) is not supported"),
    "malformed XML": (
        "</Timeout>", "</Timeot>", "</Timeot>",
        "malformed XML: mismatched tag (column 11)"),
    "double hyphen in a comment": (
        "<!-- keep whatever is held", "<!-- keep -- whatever is held", "<!-- keep --",
        "malformed XML: not well-formed (invalid token) (column 19)"),
    "unknown subtree": (
        '<SubTree ID="NameRegionsOracle"', '<SubTree ID="NameRegionsOrakel"',
        "NameRegionsOrakel",
        "SubTree: no BehaviorTree with ID 'NameRegionsOrakel' (did you mean NameRegionsOracle?)"),
    "subtree without autoremap": (
        '<SubTree ID="GroundRegions" _autoremap="true"/>', '<SubTree ID="GroundRegions"/>',
        '<SubTree ID="GroundRegions"/>',
        "SubTree 'GroundRegions' needs _autoremap=\"true\": the tree and its subtrees share "
        "one blackboard (/handover)"),
    "switch case never chosen": (
        'case_2="oracle"', 'case_2="orakel"', 'case_2="orakel"',
        "Switch2 \"Choose grounder\": case_2 'orakel' is never chosen: $(grounder) is one of "
        "oracle, vlm, geometric"),
    "decorator with two children": (
        "        </Timeout>\n",
        "        </Timeout>\n        <TrackHuman name=\"Extra\" person=\"{person}\"/>\n",
        '<TrackHuman name="Extra"',
        "RetryUntilSuccessful \"Ask VLM\" takes one child, it has 2"),
    "model out of date": (
        '<output_port name="person" type="HumanKeypoints">the latest tracked person</output_port>',
        '<output_port name="person" type="Person">the latest tracked person</output_port>',
        'type="Person"',
        "<TreeNodesModel> TrackHuman: port 'person' has type 'HumanKeypoints', not 'Person'"),
    "old format": (
        'BTCPP_format="4"', 'BTCPP_format="3"', 'BTCPP_format="3"',
        'BTCPP_format is "3": only version 4 files are read'),
}


@pytest.mark.parametrize("case", BAD)
def test_the_checker_names_each_problem_with_its_line(case: str) -> None:
    old, new, mark, message = BAD[case]
    assert TEXT.count(old) == 1
    text = TEXT.replace(old, new)
    assert check_tree_text(text) == [Issue(_line_of(text, mark), message)]


def test_an_attribute_on_a_continuation_line_is_reported_there() -> None:
    text = TEXT.replace('grasp_source="{grasp_source}"', 'grasp_source="{grasp_sorce}"')
    (issue,) = check_tree_text(text)
    assert issue.line == _line_of(text, "{grasp_sorce}") == _line_of(text, "<SelectGrasp") + 4


def test_every_problem_is_reported_in_line_order(tmp_path: Path) -> None:
    text = TEXT
    for case in ("unknown node type", "mistyped attribute", "unknown blackboard key",
                 "missing attribute"):
        old, new, _, _ = BAD[case]
        text = text.replace(old, new)
    path = tmp_path / "bad.xml"
    path.write_text(text)
    issues = check_tree(path)
    assert [i.line for i in issues] == sorted(
        _line_of(text, BAD[c][2]) for c in ("unknown node type", "mistyped attribute",
                                            "unknown blackboard key", "missing attribute"))
    with pytest.raises(TreeFileError) as info:
        load_tree(path, SessionConfig())
    assert isinstance(info.value, ValueError)
    assert info.value.issues == issues
    for issue in issues:
        assert f"{path}:{issue.line}: {issue.message}" in str(info.value)


@pytest.mark.parametrize("content", [b"", b"\x00\xff garbage", b"<root>", b"<root/>",
                                     b"<BehaviorTree ID='x'/>",
                                     b'<root BTCPP_format="4"><BehaviorTree ID="A"/></root>'])
def test_the_checker_never_raises_on_bad_content(content: bytes, tmp_path: Path) -> None:
    path = tmp_path / "bad.xml"
    path.write_bytes(content)
    issues = check_tree(path)
    assert issues and all(isinstance(i, Issue) and i.line >= 1 for i in issues)
    with pytest.raises(TreeFileError):
        load_tree(path)


def test_a_file_that_cannot_be_read_is_one_issue(tmp_path: Path) -> None:
    (issue,) = check_tree(tmp_path / "missing.xml")
    assert issue.line == 0 and "cannot read" in issue.message


def test_subtrees_that_include_themselves_are_reported() -> None:
    text = TEXT.replace('<SubTree ID="NameRegionsOracle" _autoremap="true"/>',
                        '<SubTree ID="GroundRegions" _autoremap="true"/>')
    issues = check_tree_text(text)
    assert [(i.line, i.message) for i in issues] == [(
        _line_of(text, '<SubTree ID="GroundRegions" _autoremap="true"/>\n        <SubTree'),
        "SubTree 'GroundRegions' includes itself (GroundRegions -> GroundRegions)")]


def test_the_explicit_node_form_and_the_reactive_composites_load() -> None:
    text = """<root BTCPP_format="4">
      <BehaviorTree ID="T">
        <ReactiveSequence name="Watch">
          <Action ID="TrackHuman" name="Track human" person="{person}"/>
          <ReactiveFallback name="Either">
            <Retreat name="Back" back_off="0.1" retreat="{retreat}"/>
          </ReactiveFallback>
        </ReactiveSequence>
      </BehaviorTree>
      <TreeNodesModel>
        <Action ID="TrackHuman"><output_port name="person" type="HumanKeypoints"/></Action>
        <Action ID="Retreat">
          <output_port name="retreat" type="RetreatOutcome"/>
          <input_port name="back_off" type="double" default="0.08"/>
        </Action>
      </TreeNodesModel>
    </root>"""
    assert shape(load_tree_text(text)) == ("Sequence", "Watch", {"memory": False}, [
        ("TrackHuman", "Track human", {}, []),
        ("Selector", "Either", {"memory": False}, [("Retreat", "Back", {"back_off": 0.1}, [])]),
    ])


# ------------------------------------------------------------------------ writing back


@pytest.mark.parametrize("variant", CONFIGS)
def test_a_written_tree_loads_back_the_same(variant: str, tmp_path: Path) -> None:
    config, expected = CONFIGS[variant]
    xml = tree_to_xml(create_tree(config))
    path = tmp_path / "tree.xml"
    path.write_text(xml)
    assert check_tree(path) == []
    # every value is literal in a written tree: the configuration no longer matters
    assert shape(load_tree(path, SessionConfig())) == expected
    assert tree_to_xml(load_tree(path)) == xml


def test_a_written_tree_keeps_configured_values(tmp_path: Path) -> None:
    config = SessionConfig(tree=TreeConfig(grasp_attempts=7),
                           vlm=VLMConfig(base_url="http://x", attempts=4, timeout=0.0015))
    root = create_tree(config)
    xml = tree_to_xml(root)
    assert 'num_attempts="7"' in xml and 'msec="1.5"' in xml
    assert shape(load_tree_text(xml)) == shape(root)


def test_only_registry_nodes_can_be_written() -> None:
    root = py_trees.composites.Sequence("S", memory=True,
                                        children=[py_trees.behaviours.Success("ok")])
    with pytest.raises(ValueError, match="'ok' is a Success"):
        tree_to_xml(root)


# ------------------------------------------------------------------------------ registry


def _leaf_classes() -> set[type]:
    for info in pkgutil.iter_modules(behaviours.__path__):
        importlib.import_module(f"behaviours.{info.name}")
    found: set[type] = set()
    todo = [HandoverLeaf]
    while todo:
        cls = todo.pop()
        for sub in cls.__subclasses__():
            todo.append(sub)
            if sub.__module__.startswith("behaviours.") and sub is not AsyncLeaf:
                found.add(sub)
    return found


def test_every_leaf_is_registered_with_its_blackboard_keys() -> None:
    assert {spec.cls for spec in LEAVES.values()} == _leaf_classes()
    for spec in LEAVES.values():
        cls = spec.cls
        assert cls is not None and issubclass(cls, HandoverLeaf)
        ports = {p.name: p.direction for p in spec.ports}
        assert set(ports) == set(cls.reads) | set(cls.writes)
        for key in cls.reads:
            assert ports[key] == ("inout" if key in cls.writes else "input")
        for key in cls.writes:
            assert ports[key] == ("inout" if key in cls.reads else "output")
        assert all(p.key == p.name and p.key in KEYS for p in spec.ports)


def test_every_parameter_is_the_constructors_and_readable_back() -> None:
    for spec in LEAVES.values():
        assert spec.cls is not None
        signature = list(inspect.signature(spec.cls.__init__).parameters)[2:]
        assert [p.name for p in spec.params] == signature
        values = {p.name: p.type.parse("geometric" if p.type.kind == "enum" else "1")
                  for p in spec.params}
        node = spec.cls(spec.id, **values)
        for p in spec.params:
            assert getattr(node, p.attr) == values[p.name]
    grounder, back_off = NODES["GroundWith"].param("grounder"), NODES["Retreat"].param("back_off")
    assert grounder is not None and grounder.type.choices == ("oracle", "geometric")
    assert back_off is not None and back_off.default == 0.08


def test_placeholders_resolve_for_the_default_configuration() -> None:
    config = SessionConfig()
    for placeholder in PLACEHOLDERS.values():
        placeholder.type.parse(placeholder.value(config))
