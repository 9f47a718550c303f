"""Select grasp: candidates from the configured back end, ranked by the paper's score."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from py_trees.common import Status

from behaviours.common import AsyncLeaf
from behaviours.records import GraspSource
from perception.grasp_choice import handover_ranking
from perception.grasp_load import estimate_load
from perception.grasp_proposals import GraspProposal, lean_point
from perception.types import Grasp, GraspRanking


class SelectGrasp(AsyncLeaf):
    """Proposes grasp candidates and ranks those of the robot region by the handover rule."""

    reads = ("observation", "regions", "missed_grasps")
    writes = ("ranking", "grasp_cursor", "grasp_attempts", "grasp_source", "grasp_candidates")

    def job(self) -> Callable[[], Any]:
        obs = self.bb.observation
        regions = self.bb.regions
        backend, seed = self.config.grasps, self.config.seed
        options = self.config.choice_options()
        propose_grasps = self.backends.propose
        # grasps that closed on nothing or were blocked, placed on the object as it is seen now
        missed = [m.placed(obs.cloud_world) for m in self.recorded("missed_grasps")]

        tree = self.config.tree
        lean = lean_point(regions.pc_human) if tree.lean_grasps else None
        thin, cover = tree.thin_part_grasps, tree.cover_parts

        def work() -> tuple[GraspProposal, GraspRanking, list[Grasp]]:
            proposal = propose_grasps(obs, backend, seed, lean, thin, cover)
            load = None if options.load is None else estimate_load(obs, options.load)
            ranking, ranked_from = handover_ranking(proposal.grasps, regions, seed, options,
                                                    source_note=proposal.note, load=load,
                                                    missed=missed)
            return proposal, ranking, ranked_from

        return work

    def done(self, result: Any) -> Status:
        proposal: GraspProposal
        ranking: GraspRanking
        proposal, ranking, ranked_from = result
        self.bb.grasp_source = GraspSource(proposal.backend, self.config.grasps, proposal.wall_s,
                                           proposal.note)
        self.bb.grasp_candidates = list(ranked_from)  # what the ranking's indices refer to
        self.bb.ranking = ranking
        self.bb.grasp_cursor = 0
        self.bb.grasp_attempts = ()
        note = f"; {ranking.fallback}" if ranking.fallback else ""
        if ranking.load is not None:
            note += f"; about {ranking.load.mass:.2f} kg"
        self.feedback_message = (
            f"{ranking.n_candidates} {proposal.backend} candidates, {ranking.n_human} human, "
            f"{ranking.n_robot} robot{note}"
        )
        return Status.SUCCESS
