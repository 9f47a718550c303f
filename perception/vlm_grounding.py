"""The paper's region question to a vision-language model, asked once.

The model sees the visual prompt (the object under a numbered N x N grid) and names the cells a
person would grasp and the cells the robot should grasp, as ``human:[...], robot:[...]``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from perception.region_reply import RegionReplyError, parse_region_reply
from perception.types import RegionCells
from perception.vlm_client import VLMClient, VLMReply, encode_image_data_url

SYSTEM_PROMPT = (
    "You are an intelligent service robot that hands objects to people. You look at an image "
    "of an object overlaid with a numbered grid of cells, and you decide which part of the "
    "object a person would naturally hold and which part you should hold so that the person "
    "can take it comfortably and safely. Answer only in the form requested."
)


def _object_words(object_name: str) -> str:
    if not isinstance(object_name, str) or not object_name.strip():
        raise ValueError(f"object_name must be a non-empty string, got {object_name!r}")
    return " ".join(object_name.replace("_", " ").split())


def region_question(object_name: str, n: int) -> str:
    """The user question for an ``n`` x ``n`` grid over ``object_name`` (underscores as spaces).

    The requested answer form is exactly ``human:[id1, id2, id3], robot:[id1, id2, id3]``.
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"grid size must be an integer >= 1, got {n!r}")
    name = _object_words(object_name)
    return (
        f"When you need to hand over this {name} to a person, which region would the person "
        f"grasp, and which region would you grasp? The image shows the {name} under a grid of "
        f"{n} x {n} numbered cells (1 to {n * n}, row by row from the top-left). Name 3 cell "
        "indices for each, in the form human:[id1, id2, id3], robot:[id1, id2, id3]."
    )


def region_messages(
    image_rgb: NDArray[np.uint8], object_name: str, n: int
) -> list[dict[str, Any]]:
    """The chat messages: the system prompt, then the question with the prompt image.

    Parameters
    ----------
    image_rgb : (H, W, 3) uint8
        The visual prompt image (the grid already drawn), RGB.
    object_name : str
    n : int
        Grid size; the cells are numbered 1..n^2.
    """
    question = region_question(object_name, n)
    return [
        {"role": "system", "content": SYSTEM_PROMPT},
        {
            "role": "user",
            "content": [
                {"type": "text", "text": question},
                {"type": "image_url", "image_url": {"url": encode_image_data_url(image_rgb)}},
            ],
        },
    ]


async def ask_regions(
    client: VLMClient,
    image_rgb: NDArray[np.uint8],
    object_name: str,
    n: int,
    *,
    deadline: float | None = None,
) -> tuple[RegionCells, VLMReply]:
    """Ask the model once for the human and robot cells.

    Parameters
    ----------
    client : VLMClient
    image_rgb : (H, W, 3) uint8
        The visual prompt image, RGB.
    object_name : str
    n : int
        Grid size.
    deadline : float, optional
        ``time.monotonic()`` instant bounding the call (see ``VLMClient.complete``).

    Returns
    -------
    (RegionCells, VLMReply)
        The cells (``grounder="vlm"``) and the raw reply with its HTTP attempts.

    Raises
    ------
    VLMError
        The request failed (see ``VLMClient.complete``).
    RegionReplyError
        The reply names no usable cells; its ``reply`` attribute holds the reply.
    """
    messages = region_messages(image_rgb, object_name, n)
    reply = await client.complete(messages, deadline=deadline)
    try:
        human, robot = parse_region_reply(reply.text, n * n)
    except RegionReplyError as exc:
        exc.reply = reply
        raise
    return RegionCells(human=human, robot=robot, grounder="vlm"), reply
