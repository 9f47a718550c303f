"""Ground regions: the numbered grid prompt, a grounder's cells, and the region clouds."""

from __future__ import annotations

from py_trees.common import Status

from behaviours.common import HandoverLeaf
from perception.grounding import Grounder, OracleGrounder, region_masks
from perception.visual_prompt import draw_visual_prompt


def make_grounder(name: str) -> Grounder:
    if name == "oracle":
        return OracleGrounder()
    raise ValueError(f"unknown grounder {name!r} (known: oracle)")


class GroundRegions(HandoverLeaf):
    reads = ("observation",)
    writes = ("prompt", "regions")

    def step(self) -> Status:
        obs = self.bb.observation
        prompt = draw_visual_prompt(obs.frame.rgb, obs.bbox, self.config.tree.grid)
        self.bb.prompt = prompt  # kept even if grounding fails, for inspection
        cells = make_grounder(self.config.grounder).ground(prompt, obs)
        regions = region_masks(prompt, obs, cells)
        self.bb.regions = regions
        self.feedback_message = (
            f"{cells.grounder}: human {list(cells.human)} ({len(regions.pc_human)} pts), "
            f"robot {list(cells.robot)} ({len(regions.pc_robot)} pts)"
        )
        return Status.SUCCESS
