"""Region grounding: which grid cells a person holds and which the robot should hold.

A grounder answers with cells of the visual prompt; ``region_masks`` turns cells into the masks
M_human, M_robot and the world-frame clouds PC_human, PC_robot.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from perception.exceptions import EmptyRegionError, GroundingError
from perception.types import LABEL_HUMAN, LABEL_ROBOT, ObjectObservation, RegionCells, Regions
from perception.visual_prompt import VisualPrompt


class Grounder(Protocol):
    name: str

    def ground(self, prompt: VisualPrompt, observation: ObjectObservation) -> RegionCells:
        """Name the human and robot cells, or raise GroundingError."""
        ...


class OracleGrounder:
    """Answers from the simulation's part labels (ground truth), in the same grid cells a VLM
    would name: the ``k`` cells holding most of the part a person holds, and the ``k`` cells
    holding most of the rest while touching as little of the person's part as possible."""

    name = "oracle"

    def __init__(self, k: int = 3) -> None:
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        self.k = k

    def ground(self, prompt: VisualPrompt, observation: ObjectObservation) -> RegionCells:
        labels = observation.frame.part_labels
        if labels is None:
            raise GroundingError("the oracle grounder needs simulation part labels")
        mask = observation.mask
        human = np.zeros(prompt.n_cells)
        robot = np.zeros(prompt.n_cells)
        for i, (c0, r0, c1, r1) in enumerate(prompt.cell_boxes):
            lab = labels[r0:r1, c0:c1][mask[r0:r1, c0:c1]]
            human[i] = np.count_nonzero(lab == LABEL_HUMAN)
            robot[i] = np.count_nonzero(lab == LABEL_ROBOT)
        if human.max() == 0:
            raise GroundingError("the part a person holds is not visible")
        if robot.max() == 0:
            raise GroundingError("no part but the one a person holds is visible")
        h_cells = [int(i) + 1 for i in np.argsort(-human, kind="stable")[: self.k] if human[i] > 0]
        # cells pure of the person's part first, then the most robot pixels
        purity = robot / np.maximum(robot + human, 1.0)
        order = np.lexsort((-robot, ~(purity > 0.9)))
        r_cells = [
            int(i) + 1 for i in order if robot[i] > 0 and int(i) + 1 not in h_cells
        ][: self.k]
        if not r_cells:
            raise GroundingError("every cell with the robot's part is taken by the person's part")
        return RegionCells(human=tuple(h_cells), robot=tuple(r_cells), grounder=self.name)


def region_masks(
    prompt: VisualPrompt, observation: ObjectObservation, cells: RegionCells, min_points: int = 10
) -> Regions:
    """Intersect the named cells with the object mask and select the matching cloud points.

    Raises
    ------
    EmptyRegionError
        When a side's cells hold fewer than ``min_points`` object points with valid depth.
    """
    mask_h = prompt.cells_mask(cells.human) & observation.mask
    mask_r = prompt.cells_mask(cells.robot) & observation.mask
    # a pixel named for both sides belongs to the person: the robot must keep off it
    mask_r &= ~mask_h
    rows, cols = observation.pixels[:, 0], observation.pixels[:, 1]
    pc_h = observation.cloud_world[mask_h[rows, cols]]
    pc_r = observation.cloud_world[mask_r[rows, cols]]
    for side, pc, named in (("human", pc_h, cells.human), ("robot", pc_r, cells.robot)):
        if len(pc) < min_points:
            raise EmptyRegionError(
                f"{side} cells {list(named)} cover only {len(pc)} object points "
                f"(need {min_points})"
            )
    return Regions(cells=cells, mask_human=mask_h, mask_robot=mask_r, pc_human=pc_h, pc_robot=pc_r)
