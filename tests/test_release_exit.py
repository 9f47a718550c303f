"""Release exit: a pull along the closing axis or into the palm is blocked."""

import numpy as np
import pytest

from perception.release_exit import exit_blocked, releasable_first
from perception.types import Grasp, GraspRanking


def _pose(x_axis: np.ndarray, z_axis: np.ndarray) -> np.ndarray:
    x = x_axis / np.linalg.norm(x_axis)
    z = z_axis / np.linalg.norm(z_axis)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    return T


# the person's part lies along +x of the robot's part
PC_ROBOT = np.zeros((5, 3))
PC_HUMAN = np.tile([0.1, 0.0, 0.0], (5, 1))


@pytest.mark.parametrize(("x_axis", "z_axis", "blocked"), [
    ([1, 0, 0], [0, 0, -1], True),    # closing along the pull: a finger in the way
    ([0, 1, 0], [0, 0, -1], False),   # closing across it: the object slides between the pads
    ([0, 1, 0], [1, 0, 0], False),    # approach along the pull: out past the fingertips
    ([0, 1, 0], [-1, 0, 0], True),    # approach against the pull: into the palm
    ([0.5, 1, 0], [0, 0, -1], False),  # 63 degrees from the closing axis
])
def test_exit_directions(x_axis: list[float], z_axis: list[float], blocked: bool) -> None:
    T = _pose(np.array(x_axis, float), np.array(z_axis, float))
    assert bool(exit_blocked(T[None], PC_HUMAN, PC_ROBOT)[0]) == blocked


def test_empty_regions_block_nothing() -> None:
    T = _pose(np.array([1.0, 0, 0]), np.array([0, 0, -1.0]))
    assert not exit_blocked(T[None], np.zeros((0, 3)), PC_ROBOT).any()


def test_releasable_first_is_a_stable_partition() -> None:
    blocked = _pose(np.array([1.0, 0, 0]), np.array([0, 0, -1.0]))
    free = _pose(np.array([0, 1.0, 0]), np.array([0, 0, -1.0]))
    poses = [blocked, free, blocked, free]
    grasps = [Grasp(T_world_grasp=T, width=0.03, quality=1.0) for T in poses]
    ranking = GraspRanking(grasps=grasps, scores=np.array([4.0, 3.0, 2.0, 1.0]),
                           n_candidates=4, n_human=0, n_robot=4, ranked_indices=(7, 5, 3, 1))
    out, moved = releasable_first(ranking, PC_HUMAN, PC_ROBOT)
    assert moved == 2
    assert out.ranked_indices == (5, 1, 7, 3)
    assert list(out.scores) == [3.0, 1.0, 4.0, 2.0]
