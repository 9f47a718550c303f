import json
from typing import Any

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from perception.exceptions import GroundingError
from perception.region_reply import RegionReplyError, parse_region_reply

FRAGMENTS = [
    "human", "robot", "Human", "ROBOT", "humans", "'human'", '"robot"', ":", "=", " : ",
    "[", "]", "(", ")", "{", "}", ",", ", ", " ", "\n", "\t", "'", '"', "-", ".", "e", "+",
    "0", "1", "2", "3", "7", "9", "25", "26", "100", "2.5", "1e3", "two", "one", "```",
    "```json\n", "\n```", "Sure! ", "I think ", "and", ";", "human:[", "robot:[", "], ",
    '{"human": [', '"7"', "null", "\u0663", "\u00b2",
]


def _check(result: Any, n_cells: int) -> None:
    human, robot = result
    for side in (human, robot):
        assert isinstance(side, tuple) and side
        assert all(type(c) is int and 1 <= c <= n_cells for c in side)
        assert len(set(side)) == len(side)
    assert not set(human) & set(robot)


def _parse_or_error(text: Any, n_cells: Any) -> None:
    try:
        result = parse_region_reply(text, n_cells)
    except RegionReplyError as exc:
        assert str(exc)  # every rejection says why
        return
    _check(result, n_cells)


@settings(max_examples=400, deadline=None)
@given(st.text(), st.integers(1, 100))
@example("human:[1], robot:[2]", 2)
def test_any_text_parses_or_raises_the_typed_error(text: str, n_cells: int) -> None:
    _parse_or_error(text, n_cells)


@settings(max_examples=1500, deadline=None)
@given(st.lists(st.sampled_from(FRAGMENTS) | st.integers(-5, 40).map(str), max_size=30)
       .map("".join), st.integers(1, 30))
def test_near_miss_text_parses_or_raises_the_typed_error(text: str, n_cells: int) -> None:
    _parse_or_error(text, n_cells)


@settings(max_examples=50, deadline=None)
@given(st.text(max_size=40), st.one_of(st.integers(-3, 0), st.none(), st.floats(), st.booleans()))
def test_bad_cell_counts_raise_the_typed_error(text: str, n_cells: Any) -> None:
    with pytest.raises(RegionReplyError, match="n_cells"):
        parse_region_reply(text, n_cells)


def _dedup(cells: list[int]) -> tuple[int, ...]:
    return tuple(dict.fromkeys(cells))


@st.composite
def _replies(draw: st.DrawFn) -> tuple[str, int, list[int], list[int]]:
    """A well-formed reply in one of the accepted layouts, with the lists it names."""
    n_cells = draw(st.integers(1, 100))
    cells = st.lists(st.integers(1, n_cells), min_size=1, max_size=8)
    human, robot = draw(cells), draw(cells)
    if draw(st.booleans()):
        as_str = draw(st.booleans())
        obj = {"human": [str(c) if as_str else c for c in human],
               "robot": [str(c) if as_str else c for c in robot]}
        if draw(st.booleans()):
            obj = dict(reversed(list(obj.items())))
        body = json.dumps(obj, indent=draw(st.sampled_from([None, 2])))
    else:
        ws = st.sampled_from(["", " ", "  ", "\n", "\t"])
        parts = []
        for key, side in (("human", human), ("robot", robot)):
            key = draw(st.sampled_from([key, key.upper(), key.capitalize()]))
            quote = draw(st.sampled_from(["", "'", '"']))
            sep = draw(st.sampled_from([":", "="]))
            opening, closing = draw(st.sampled_from([("[", "]"), ("(", ")")]))
            comma = draw(st.sampled_from([",", ", ", " ,", " "]))
            parts.append(f"{quote}{key}{quote}{draw(ws)}{sep}{draw(ws)}{opening}{draw(ws)}"
                         f"{comma.join(map(str, side))}{draw(ws)}{closing}")
        if draw(st.booleans()):
            parts.reverse()
        body = draw(st.sampled_from([", ", ",", "\n", "; ", " "])).join(parts)
    fence = draw(st.sampled_from(["", "```", "```json"]))
    if fence:
        body = f"{fence}\n{body}\n```"
    lead = draw(st.sampled_from(["", "Sure! ", "Here is my answer:\n", "OK. "]))
    tail = draw(st.sampled_from(["", ".", "\nThe handle is where people hold it."]))
    return lead + body + tail, n_cells, human, robot


@settings(max_examples=500, deadline=None)
@given(_replies())
def test_well_formed_replies_round_trip(case: tuple[str, int, list[int], list[int]]) -> None:
    text, n_cells, human, robot = case
    want_h = _dedup(human)
    want_r = tuple(c for c in _dedup(robot) if c not in want_h)
    if not want_r:
        with pytest.raises(RegionReplyError, match="robot cells .* named for the human side"):
            parse_region_reply(text, n_cells)
        return
    assert parse_region_reply(text, n_cells) == (want_h, want_r)


@pytest.mark.parametrize("text", [
    "human:[1, 2, 3], robot:[7, 8, 9]",
    "human:[1,2,3],robot:[7,8,9]",
    "  human : [ 1 , 2 , 3 ] ,\n robot : [ 7 , 8 , 9 ]  ",
    "Human:[1, 2, 3], ROBOT:[7, 8, 9]",
    "'human': [1, 2, 3], \"robot\": [7, 8, 9]",
    "human=[1, 2, 3], robot=[7, 8, 9]",
    "human:(1, 2, 3), robot:(7, 8, 9)",
    "human:[1 2 3] robot:[7 8 9]",
    "robot:[7, 8, 9], human:[1, 2, 3]",
    "```\nhuman:[1, 2, 3], robot:[7, 8, 9]\n```",
    '```json\n{"human": [1, 2, 3], "robot": [7, 8, 9]}\n```',
    '{"human": [1, 2, 3], "robot": [7, 8, 9]}',
    '{"human": ["1", "2", "3"], "robot": ["7", "8", "9"]}',
    "Sure! human: [1,2,3], robot: [7,8,9]",
    "Looking at the mug, people hold the handle.\nhuman:[1, 2, 3]\nrobot:[7, 8, 9]\n"
    "I would hold the rim.",
    "human:[1, 2, 3], robot:[7, 8, 9]. To restate: human:[1, 2, 3].",
])
def test_accepted_variants(text: str) -> None:
    assert parse_region_reply(text, 25) == ((1, 2, 3), (7, 8, 9))


def test_any_count_per_side_and_order_kept() -> None:
    assert parse_region_reply("human:[5], robot:[25, 3, 14, 1]", 25) == ((5,), (25, 3, 14, 1))
    assert parse_region_reply("human:[1], robot:[2]", 2) == ((1,), (2,))


def test_repeats_within_a_side_are_dropped_keeping_order() -> None:
    assert parse_region_reply("human:[3, 1, 3, 2, 1], robot:[9, 9]", 25) == ((3, 1, 2), (9,))


def test_a_cell_named_for_both_sides_goes_to_the_person() -> None:
    assert parse_region_reply("human:[1, 2, 3], robot:[3, 4, 2]", 25) == ((1, 2, 3), (4,))


@pytest.mark.parametrize(("text", "n_cells", "message"), [
    ("human:[1, 2, 31], robot:[7]", 25, "index 31 outside 1..25"),
    ("human:[0], robot:[7]", 25, "index 0 outside 1..25"),
    ("human:[1], robot:[-4]", 25, "robot index -4 outside 1..25"),
    ("human:[2.5], robot:[7]", 25, "index '2.5' is not an integer"),
    ("human:[two], robot:[7]", 25, "index 'two' is not an integer"),
    ("human:[1e3], robot:[7]", 25, "index '1e3' is not an integer"),
    ('{"human": [1.0], "robot": [7]}', 25, "index '1.0' is not an integer"),
    ("human:[1, 2, 3]", 25, "robot side missing"),
    ("robot:[7, 8, 9]", 25, "human side missing"),
    ("human: 1, 2, 3, robot: [7]", 25, "human side has no bracketed list"),
    ("human:[], robot:[7]", 25, "human list is empty"),
    ("human:[1], robot:[ ]", 25, "robot list is empty"),
    ("human:[1], robot:[7], robot:[8]", 25, "robot side given twice with different lists"),
    ("human:[1, 2], robot:[2, 1]", 25, "robot cells [2, 1] are all named for the human side"),
    ("I cannot help with identifying regions in this image.", 25, "no indices in reply"),
    ("Cells 1, 2 and 3 hold the handle; 7, 8 and 9 the blade.", 25, "no human/robot lists"),
    ("human:[[1, 2]], robot:[7]", 25, "human side has no bracketed list"),
    ("human:[1, 2, 3), robot:[7]", 25, "human side has no bracketed list"),
    ("superhuman:[1], robots:[7]", 25, "no human/robot lists"),
    ("human:[1], robot:[2]", 0, "n_cells must be an integer >= 1"),
])
def test_rejections_name_the_problem(text: str, n_cells: int, message: str) -> None:
    with pytest.raises(RegionReplyError) as info:
        parse_region_reply(text, n_cells)
    assert message in str(info.value)
    assert isinstance(info.value, GroundingError)
    assert info.value.reply is None


@pytest.mark.parametrize("text", [None, b"human:[1], robot:[2]", 42, ["human:[1]"]])
def test_non_str_replies_are_rejected(text: Any) -> None:
    with pytest.raises(RegionReplyError, match="reply must be str"):
        parse_region_reply(text, 25)


def test_long_replies_are_quoted_short() -> None:
    text = "I cannot help with that. " * 20
    with pytest.raises(RegionReplyError) as info:
        parse_region_reply(text, 25)
    assert "no indices in reply: 'I cannot help" in str(info.value)
    assert str(info.value).endswith("…'")
    assert len(str(info.value)) < 120
