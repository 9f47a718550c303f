"""Select grasp: candidates from the configured back end, ranked by the paper's score."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from py_trees.common import Status

from behaviours.common import AsyncLeaf
from perception.exceptions import NoGraspError
from perception.grasp_proposals import GraspProposal
from perception.grasp_selection import rank_grasps
from perception.release_exit import releasable_first
from perception.types import Grasp, GraspRanking


class SelectGrasp(AsyncLeaf):
    reads = ("observation", "regions")
    writes = ("ranking", "grasp_cursor", "grasp_attempts", "grasp_source", "grasp_candidates")

    def job(self) -> Callable[[], Any]:
        obs = self.bb.observation
        regions = self.bb.regions
        backend, seed, mode = self.config.grasps, self.config.seed, self.config.selection
        floor = self.config.tree.min_grasp_quality
        prefer_exit = self.config.tree.releasable_first
        propose_grasps = self.backends.propose

        def work() -> tuple[GraspProposal, GraspRanking, list[Grasp]]:
            proposal = propose_grasps(obs, backend, seed)
            grasps = proposal.grasps
            # the paper's score ignores grasp quality: keep it to grasps worth trying
            good = [g for g in grasps if g.quality >= floor]
            note = None
            ranked_from = good
            try:
                ranking = rank_grasps(good, regions.pc_human, regions.pc_robot, mode=mode,
                                      rng=seed)
            except NoGraspError as exc:
                if len(good) == len(grasps):
                    raise
                note = f"no robot-region grasp of quality >= {floor:.2f} ({exc}): all ranked"
                ranking = rank_grasps(grasps, regions.pc_human, regions.pc_robot, mode=mode,
                                      rng=seed)
                ranked_from = grasps
            if prefer_exit:
                ranking, moved = releasable_first(ranking, regions.pc_human, regions.pc_robot)
                if moved:
                    note = (f"{note}; " if note else "") + (
                        f"{moved} grasps a pull would jam against a finger or the palm ranked "
                        "last")
            for extra in (proposal.note, note):
                if extra:
                    ranking.fallback = f"{ranking.fallback}; {extra}" if ranking.fallback \
                        else extra
            return proposal, ranking, ranked_from

        return work

    def done(self, result: Any) -> Status:
        proposal: GraspProposal
        ranking: GraspRanking
        proposal, ranking, ranked_from = result
        self.bb.grasp_source = {"backend": proposal.backend, "asked": self.config.grasps,
                                "wall_s": proposal.wall_s, "note": proposal.note}
        self.bb.grasp_candidates = list(ranked_from)  # what the ranking's indices refer to
        self.bb.ranking = ranking
        self.bb.grasp_cursor = 0
        self.bb.grasp_attempts = []
        note = f"; {ranking.fallback}" if ranking.fallback else ""
        self.feedback_message = (
            f"{ranking.n_candidates} {proposal.backend} candidates, {ranking.n_human} human, "
            f"{ranking.n_robot} robot{note}"
        )
        return Status.SUCCESS
