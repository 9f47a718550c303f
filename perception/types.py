"""Typed values passed between the handover steps (and kept on the blackboard).

Frames: ``world`` is the robot base frame (z up, x towards the table); ``camera`` is the optical
frame of the wrist camera (x right, y down, z along the view). Every pose is a 4x4 homogeneous
matrix named ``T_a_b``: the pose of frame b expressed in frame a.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]  # indices into another array
BoolArray = NDArray[np.bool_]  # masks

# Values of RGBDFrame.part_labels (simulation ground truth only).
LABEL_BACKGROUND = 0
LABEL_HUMAN = 1
LABEL_ROBOT = 2


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels for an image of ``width`` x ``height``."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @property
    def K(self) -> FloatArray:  # noqa: N802 - the conventional name
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass
class RGBDFrame:
    """One registered RGB-D frame.

    Attributes
    ----------
    rgb : (H, W, 3) uint8
    depth : (H, W) float32, metres along the optical axis; 0 or NaN where invalid.
    intrinsics : CameraIntrinsics
    T_world_camera : (4, 4) pose of the camera optical frame in the world frame.
    stamp : float, seconds on the platform clock.
    segmentation : (H, W) int32 instance ids, or None (only a simulated detector has it).
    instance_names : instance id -> class name for ``segmentation``, or None.
    part_labels : (H, W) uint8 of LABEL_* values, or None (simulation ground truth only).
    """

    rgb: NDArray[np.uint8]
    depth: NDArray[np.float32]
    intrinsics: CameraIntrinsics
    T_world_camera: FloatArray
    stamp: float
    segmentation: NDArray[np.int32] | None = None
    instance_names: dict[int, str] | None = None
    part_labels: NDArray[np.uint8] | None = None


@dataclass
class ObjectObservation:
    """The detected object: its mask, box and point cloud.

    ``cloud_world`` is (N, 3) in the world frame; ``pixels`` is (N, 2) integer (row, col) of each
    point in the frame, so region masks can select points. ``completion_world`` (M, 3), world
    frame, holds what a second view showed of the object where this frame's border cut it: it
    completes the model of the object's extent (the collision scene, the held object), and
    nothing chosen on this frame (regions, grasps) looks at it.
    """

    name: str
    mask: NDArray[np.bool_]
    bbox: tuple[int, int, int, int]  # (col0, row0, col1, row1), exclusive max, pixels
    cloud_world: FloatArray
    pixels: NDArray[np.int64]
    support_height: float  # z of the supporting surface under the object, world frame, m
    frame: RGBDFrame
    completion_world: FloatArray | None = None

    @property
    def model_cloud_world(self) -> FloatArray:
        """Every point seen of the object, world frame (m): this frame's and the completion's."""
        if self.completion_world is None or len(self.completion_world) == 0:
            return self.cloud_world
        return np.vstack([self.cloud_world, self.completion_world])


@dataclass(frozen=True)
class RegionCells:
    """Grid cells (1-based, row-major from the top-left) named for the person and the robot."""

    human: tuple[int, ...]
    robot: tuple[int, ...]
    grounder: str


@dataclass
class Regions:
    """Region masks in the image and region point clouds in the world frame."""

    cells: RegionCells
    mask_human: NDArray[np.bool_]
    mask_robot: NDArray[np.bool_]
    pc_human: FloatArray  # (N, 3) world frame, m
    pc_robot: FloatArray  # (M, 3) world frame, m


@dataclass(frozen=True)
class Grasp:
    """A parallel-jaw grasp.

    ``T_world_grasp``: origin at the point between the finger tips, z the approach direction
    (gripper towards object), x the closing axis. ``width`` is the object's extent between the
    fingers, m.
    """

    T_world_grasp: FloatArray
    width: float
    quality: float = 0.0


GRAVITY = 9.81  # m/s^2


@dataclass(frozen=True)
class LoadEstimate:
    """An object's estimated mass and centre of mass (`perception.grasp_load`).

    Attributes
    ----------
    mass : kg
    com_world : centre of mass, world frame, m, shape (3,)
    volume : the bounding columns' volume, m^3
    source : "cloud" (from the point cloud before the pick) or "wrench" (measured after it)
    """

    mass: float
    com_world: FloatArray
    volume: float
    source: str = "cloud"

    @property
    def weight(self) -> float:
        """m g, N."""
        return self.mass * GRAVITY


@dataclass
class GraspRanking:
    """Grasps ranked for the handover, best first (the paper's score on G_robot by default).

    ``mode`` is the selection rule (``perception.grasp_selection``: "A3"/"B2" the paper's score
    on G_robot, "A2" on every grasp outside G_human, "A1" the best pair, "B1" random).
    ``ranked_indices`` index ``grasps`` into the candidate list in every mode; ``robot_indices``
    equals it in A3/B2/B1 and lists G_robot in increasing order in A1/A2. ``pair`` is A1's best
    pair (the chosen grasp first), None in the other modes.
    """

    grasps: list[Grasp]
    scores: FloatArray
    n_candidates: int
    n_human: int
    n_robot: int
    fallback: str | None = None  # why the paper's rule could not be applied as written
    human_indices: tuple[int, ...] = ()  # indices (into the candidate list) of G_human
    robot_indices: tuple[int, ...] = ()  # indices of the ranked G_robot, best first
    mode: str = "A3"
    ranked_indices: tuple[int, ...] = ()  # indices of ``grasps`` in the candidate list
    pair: tuple[int, int] | None = None
    # the pad force each grasp is closed with, N (`perception.grasp_load`); None: the default
    grip_forces: FloatArray | None = None
    load: LoadEstimate | None = None  # the object's estimated mass and centre of mass

    def grip_force(self, i: int) -> float | None:
        """The pad force to close grasp ``i`` with, N; None for the gripper's default."""
        return None if self.grip_forces is None else float(self.grip_forces[i])

    def _taken(self, order: NDArray[np.intp]) -> GraspRanking:
        """A copy holding the grasps at ``order`` (positions in this ranking), in that order;
        scores, candidate indices and grip forces follow their grasps."""
        ranked = self.ranked_indices
        follow = len(ranked) == len(self.grasps)  # else there are no indices to follow
        kept = {ranked[i] for i in order} if follow else set()
        return replace(
            self,
            grasps=[self.grasps[i] for i in order],
            scores=np.asarray(self.scores)[order],
            grip_forces=None if self.grip_forces is None
            else np.asarray(self.grip_forces)[order],
            ranked_indices=tuple(ranked[i] for i in order) if follow else ranked,
            robot_indices=tuple(i for i in self.robot_indices if i in kept or i not in ranked)
            if follow else self.robot_indices,
        )

    def kept(self, keep: NDArray[np.bool_]) -> GraspRanking:
        """A copy with only the grasps flagged in ``keep`` (one flag per grasp), in order;
        scores, indices and grip forces follow their grasps."""
        return self._taken(np.flatnonzero(keep))

    def moved_behind(self, behind: NDArray[np.bool_]) -> GraspRanking:
        """A copy with the grasps flagged in ``behind`` (one flag per grasp) after the others,
        each group in its present order; scores and indices follow their grasps."""
        return self._taken(np.concatenate([np.flatnonzero(~behind), np.flatnonzero(behind)]))


@dataclass(frozen=True)
class HumanKeypoints:
    """Right-arm keypoints of the receiving person, world frame, m; the left shoulder and the
    head when the estimator gives them (they place the torso in the collision model)."""

    shoulder: FloatArray
    elbow: FloatArray
    wrist: FloatArray
    stamp: float
    left_shoulder: FloatArray | None = None
    head: FloatArray | None = None

    @property
    def upper_arm_length(self) -> float:
        return float(np.linalg.norm(self.elbow - self.shoulder))

    @property
    def forearm_length(self) -> float:
        return float(np.linalg.norm(self.wrist - self.elbow))


@dataclass(frozen=True)
class HandoverTarget:
    """Where to offer the object (a new target replaces it when the goal moves).

    ``hand_point`` is the ergonomic hand position (world, m); ``T_world_tool`` the tool pose that
    puts the centre of the person's region there; ``posture`` the arm angles (rad).
    """

    hand_point: FloatArray
    T_world_tool: FloatArray
    q_robot: FloatArray
    posture: tuple[float, float]
    cost: float
    details: dict[str, float | str] = field(default_factory=dict)
