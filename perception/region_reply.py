"""Parse a vision-language model's answer naming the cells a person and the robot would grasp.

The model is asked to answer ``human:[id1, id2, id3], robot:[id1, id2, id3]`` with 1-based cell
indices of the visual prompt. Models wrap that answer in many harmless ways, so the parser looks
for one ``<side> <sep> <list>`` pair per side anywhere in the reply:

- ``<side>`` is ``human`` or ``robot`` in any case, bare or quoted (``'human'``, ``"human"``);
- ``<sep>`` is ``:`` or ``=``, with any whitespace around it;
- ``<list>`` is bracketed, ``[...]`` or ``(...)``, and holds integers separated by commas and/or
  whitespace; an integer may be quoted (``"7"``), as in a JSON object with string values.

So a JSON object ``{"human": [1, 2, 3], "robot": [4, 5, 6]}``, a markdown code fence around the
answer, and a short lead-in or explanation around it (``Sure! human: [1,2,3], robot: [7,8,9]``)
all parse; text outside the pairs is ignored. Any ``<side> <sep> <list>`` in the reply counts
as a pair, explanation included (``robot: (the blade)`` is rejected as a non-integer index).

"Short" is bounded: at most ``MAX_AROUND`` (200) characters before the first pair, after the
last and between two pairs, each counted without the whitespace at its ends, and at most
``MAX_REPLY`` (4000) characters in all. A valid answer buried in a long text is rejected: it is
more likely quoted or made up than meant.

Rules
-----
- Any number of indices from 1 to ``n_cells`` per side is accepted (the prompt asks for 3, but
  the count carries no meaning downstream). Order within a side is preserved.
- A repeated index within one side is dropped, keeping the first-seen order.
- A cell named for both sides goes to the human side and is removed from the robot side: the
  robot must keep off where the person will hold. If that leaves the robot side empty, the reply
  is rejected.
- A side given twice with the same cells is accepted; with different cells it is rejected.

Everything else raises :class:`RegionReplyError`, whose message says what was wrong: non-str
text, ``n_cells < 1``, an index outside ``1..n_cells``, a token that is not a plain integer
(``2.5``, ``two``, ``1e3``), a missing side, a side without a bracketed list, an empty list, a
reply without any indices, or too much text around the answer (or in all).
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

from perception.exceptions import GroundingError

if TYPE_CHECKING:
    from perception.vlm_client import VLMReply

SIDES = ("human", "robot")
MAX_AROUND = 200  # characters of lead-in, trailing text and text between the pairs
MAX_REPLY = 4000  # characters in all; the prompt's answer is some 40

# A side key not glued to a longer word ("superhuman", "robots"), optionally quoted.
_KEY = r"(?<![A-Za-z0-9_])([\"']?)(human|robot)\1(?![A-Za-z0-9_])\s*[:=]\s*"
# The list directly after the key: brackets of one kind, nothing nested.
_PAIR = re.compile(_KEY + r"(?:\[([^\[\]]*)\]|\(([^()]*)\))", re.IGNORECASE)
_KEY_ONLY = re.compile(_KEY, re.IGNORECASE)
_INT = re.compile(r"[+-]?[0-9]+")
_QUOTED = re.compile(r"\"([^\"]*)\"|'([^']*)'")
_SPLIT = re.compile(r"[\s,]+")


class RegionReplyError(GroundingError):
    """The model's reply does not name usable human and robot cells.

    Attributes
    ----------
    reply : VLMReply or None
        The reply that failed to parse, when it came from a model call (the raw text and the
        HTTP attempts), so the caller can record it. Set by the caller; None otherwise.
    """

    reply: VLMReply | None = None


def snippet(text: str, limit: int = 80) -> str:
    """``text`` quoted (Python repr) and cut to ``limit`` characters with an ellipsis."""
    cut = text if len(text) <= limit else text[:limit] + "…"
    return repr(cut)


def _parse_list(side: str, body: str, n_cells: int) -> tuple[int, ...]:
    """Integers of one bracketed list, repeats dropped in first-seen order."""
    cells: list[int] = []
    for raw in _SPLIT.split(body.strip()):
        if not raw:
            continue
        quoted = _QUOTED.fullmatch(raw)
        token = raw if quoted is None else (quoted.group(1) or quoted.group(2) or "")
        if not _INT.fullmatch(token):
            raise RegionReplyError(f"{side} index {snippet(raw, 20)} is not an integer")
        index = int(token)
        if not 1 <= index <= n_cells:
            raise RegionReplyError(f"{side} index {index} outside 1..{n_cells}")
        if index not in cells:
            cells.append(index)
    if not cells:
        raise RegionReplyError(f"{side} list is empty")
    return tuple(cells)


def _check_around(gap: str, where: str) -> None:
    """Refuse more than ``MAX_AROUND`` characters of text (ends stripped) around the pairs."""
    gap = gap.strip()
    if len(gap) > MAX_AROUND:
        raise RegionReplyError(f"{len(gap)} characters of text {where} (at most {MAX_AROUND}): "
                               f"{snippet(gap)}")


def parse_region_reply(text: str, n_cells: int) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Read the human and robot cells from a model reply (rules in the module docstring).

    Parameters
    ----------
    text : str
        The model's reply.
    n_cells : int
        Number of cells in the visual prompt (N^2); valid indices are 1..n_cells.

    Returns
    -------
    (human_cells, robot_cells) : tuple of tuple of int
        Non-empty, disjoint, 1-based cell indices in the order the model named them.

    Raises
    ------
    RegionReplyError
        When the reply or the arguments are unusable; the message says why.
    """
    if not isinstance(text, str):
        raise RegionReplyError(f"reply must be str, got {type(text).__name__}")
    if isinstance(n_cells, bool) or not isinstance(n_cells, int) or n_cells < 1:
        raise RegionReplyError(f"n_cells must be an integer >= 1, got {n_cells!r}")
    if len(text) > MAX_REPLY:
        raise RegionReplyError(f"reply of {len(text)} characters is longer than {MAX_REPLY}: "
                               f"not a short answer: {snippet(text)}")
    found: dict[str, tuple[int, ...]] = {}
    end = 0  # where the previous pair ended
    for match in _PAIR.finditer(text):
        _check_around(text[end:match.start()], "before the first pair" if not found
                      else "between two pairs")
        end = match.end()
        side = match.group(2).lower()
        body = match.group(3) if match.group(3) is not None else match.group(4)
        cells = _parse_list(side, body, n_cells)
        if side in found and found[side] != cells:
            raise RegionReplyError(
                f"{side} side given twice with different lists: "
                f"{list(found[side])} and {list(cells)}"
            )
        found[side] = cells
    if found:
        _check_around(text[end:], "after the last pair")
    if not found:
        if not re.search(r"[0-9]", text):
            raise RegionReplyError(f"no indices in reply: {snippet(text)}")
        if not _KEY_ONLY.search(text):
            raise RegionReplyError(f"no human/robot lists in reply: {snippet(text)}")
    for side in SIDES:
        if side not in found:
            keyed = any(m.group(2).lower() == side for m in _KEY_ONLY.finditer(text))
            if keyed:
                raise RegionReplyError(f"{side} side has no bracketed list of indices")
            raise RegionReplyError(f"{side} side missing")
    human = found["human"]
    robot = tuple(c for c in found["robot"] if c not in human)
    if not robot:
        raise RegionReplyError(
            f"robot cells {list(found['robot'])} are all named for the human side too"
        )
    return human, robot
