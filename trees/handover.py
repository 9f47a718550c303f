"""The handover tree, as ``trees/handover.xml`` (BehaviorTree.CPP v4: Groot2 opens it) describes
it; ``trees/loader.py`` reads the file, ``trees/registry.py`` lists the node types it may use.

::

    Handover (Selector, memory)
    |- Deliver handover (Sequence, memory)
    |   |- Fetch (Retry)            again only after the object slipped out in the carry
    |   |   `- Pick and carry (Sequence)
    |   |       |- May fetch        the first fetch; a later one after a drop, fingers empty
    |   |       |- Pick (Retry)     Go to observe -> Find object (Look (Perceive), else
    |   |       |                   Look where it fell after a drop) -> Frame object ->
    |   |       |                   Ground regions -> Select grasp -> Grasp and lift (Retry:
    |   |       |                   Plan grasp -> Execute grasp -> Verify held)
    |   |       |- Track human
    |   |       `- Serve (Retry)    another pose only after no carry reached the last
    |   |           `- Pose and carry (Sequence)
    |   |               |- May serve
    |   |               |- Compute handover pose   keeps clear of refused poses
    |   |               `- Deliver
    |   |- Release on pull
    |   `- Retreat
    `- Safe abort (Sequence)        keep whatever is held, retreat to the observation pose

The configuration picks the grounding variant (the VLM, retried and time-bounded, with the
geometric grounder as its fallback, when a VLM is configured; else one offline grounder) and
the retry counts and time bound, through the file's ``$(...)`` placeholders.
"""

from __future__ import annotations

from pathlib import Path

import py_trees

from executive.config import SessionConfig
from trees.loader import load_tree, tree_to_xml

__all__ = ["STEPS", "TREE_FILE", "create_tree", "ground_regions", "tree_to_xml"]

# The tree file (package data, installed next to this module).
TREE_FILE = Path(__file__).with_name("handover.xml")

# The eight steps of the handover, by the name of their node in the tree.
STEPS = (
    "Perceive",
    "Ground regions",
    "Select grasp",
    "Plan grasp",
    "Track human",
    "Compute handover pose",
    "Deliver",
    "Release on pull",
)


def ground_regions(config: SessionConfig) -> py_trees.behaviour.Behaviour:
    """The grounding subtree: the prompt, then the VLM (retried, each try time-bounded) with
    the geometric grounder as its fallback, or one offline grounder alone (the file's
    ``GroundRegions`` tree)."""
    return load_tree(TREE_FILE, config, tree_id="GroundRegions")


def create_tree(config: SessionConfig | None = None) -> py_trees.behaviour.Behaviour:
    """Build the handover tree for ``config`` (no platform needed: leaves get it in
    ``setup``)."""
    return load_tree(TREE_FILE, config)
