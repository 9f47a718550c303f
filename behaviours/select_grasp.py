"""Select grasp: sample candidates on the object cloud and rank them by the paper's score."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from py_trees.common import Status

from behaviours.common import AsyncLeaf
from perception.exceptions import NoGraspError
from perception.grasp_sampling import SamplerOptions, sample_grasps
from perception.grasp_selection import rank_grasps
from perception.types import GraspRanking


class SelectGrasp(AsyncLeaf):
    reads = ("observation", "regions")
    writes = ("ranking", "grasp_cursor", "grasp_attempts")

    def job(self) -> Callable[[], Any]:
        obs = self.bb.observation
        regions = self.bb.regions
        viewpoint = obs.frame.T_world_camera[:3, 3].copy()
        options = SamplerOptions(seed=self.config.seed)
        floor = self.config.tree.min_grasp_quality

        def work() -> GraspRanking:
            grasps = sample_grasps(obs.cloud_world, viewpoint, obs.support_height, options)
            # the paper's score ignores grasp quality: keep it to grasps worth trying
            good = [g for g in grasps if g.quality >= floor]
            note = None
            try:
                ranking = rank_grasps(good, regions.pc_human, regions.pc_robot)
            except NoGraspError as exc:
                if len(good) == len(grasps):
                    raise
                note = f"no robot-region grasp of quality >= {floor:.2f} ({exc}): all ranked"
                ranking = rank_grasps(grasps, regions.pc_human, regions.pc_robot)
            if note:
                ranking.fallback = f"{ranking.fallback}; {note}" if ranking.fallback else note
            return ranking

        return work

    def done(self, result: Any) -> Status:
        ranking: GraspRanking = result
        self.bb.ranking = ranking
        self.bb.grasp_cursor = 0
        self.bb.grasp_attempts = []
        note = f"; {ranking.fallback}" if ranking.fallback else ""
        self.feedback_message = (
            f"{ranking.n_candidates} candidates, {ranking.n_human} human, "
            f"{ranking.n_robot} robot{note}"
        )
        return Status.SUCCESS
