"""The handover tree.

::

    Handover (Selector, memory)
    |- Deliver handover (Sequence, memory)
    |   |- Perceive                 object mask and world-frame cloud
    |   |- Ground regions           numbered grid prompt -> grounder -> region clouds
    |   |- Select grasp             candidates -> the paper's ranking
    |   |- Grasp and lift (Retry)   Plan grasp (next in ranking) -> Execute grasp -> Verify held
    |   |- Track human
    |   |- Compute handover pose
    |   |- Deliver
    |   |- Release on pull
    |   `- Retreat
    `- Safe abort (Sequence)        keep whatever is held, retreat to the observation pose
"""

from __future__ import annotations

import py_trees

from behaviours.compute_handover_pose import ComputeHandoverPose
from behaviours.deliver import Deliver
from behaviours.execute_grasp import ExecuteGrasp, VerifyHeld
from behaviours.ground_regions import GroundWith, MakePrompt, QueryVLM
from behaviours.perceive import Perceive
from behaviours.plan_grasp import PlanGrasp
from behaviours.release_on_pull import ReleaseOnPull
from behaviours.retreat import Retreat
from behaviours.select_grasp import SelectGrasp
from behaviours.track_human import TrackHuman
from executive.config import SessionConfig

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
    the geometric grounder as its fallback, or one offline grounder alone."""
    first = config.resolved_grounder
    if first == "vlm":
        ask = py_trees.decorators.Retry(
            "Ask VLM",
            py_trees.decorators.Timeout("VLM timeout", QueryVLM("Query VLM"),
                                        duration=config.vlm.timeout),
            config.vlm.attempts,
        )
        grounders: list[py_trees.behaviour.Behaviour] = [
            ask, GroundWith("Geometric grounder", "geometric")]
    else:
        grounders = [GroundWith(f"{first.capitalize()} grounder", first)]
    return py_trees.composites.Sequence(
        "Ground regions",
        memory=True,
        children=[
            MakePrompt("Make prompt"),
            py_trees.composites.Selector("Name regions", memory=True, children=grounders),
        ],
    )


def create_tree(config: SessionConfig | None = None) -> py_trees.behaviour.Behaviour:
    """Build the handover tree for ``config`` (no platform needed: leaves get it in
    ``setup``)."""
    config = config or SessionConfig()
    grasp_attempts = config.tree.grasp_attempts
    grasp_and_lift = py_trees.decorators.Retry(
        "Grasp and lift",
        py_trees.composites.Sequence(
            "Try grasp",
            memory=True,
            children=[PlanGrasp("Plan grasp"), ExecuteGrasp("Execute grasp"),
                      VerifyHeld("Verify held")],
        ),
        grasp_attempts,
    )
    handover = py_trees.composites.Sequence(
        "Deliver handover",
        memory=True,
        children=[
            Perceive("Perceive"),
            ground_regions(config),
            SelectGrasp("Select grasp"),
            grasp_and_lift,
            TrackHuman("Track human"),
            ComputeHandoverPose("Compute handover pose"),
            Deliver("Deliver"),
            ReleaseOnPull("Release on pull"),
            Retreat("Retreat"),
        ],
    )
    abort = py_trees.composites.Sequence(
        "Safe abort", memory=True, children=[Retreat("Retreat holding")]
    )
    return py_trees.composites.Selector("Handover", memory=True, children=[handover, abort])
