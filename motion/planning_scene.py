"""The collision scene from one observation: the table, the object to grasp, everything else
the camera sees above the table, and the person if one is tracked."""

from __future__ import annotations

import numpy as np

from motion.collision import CollisionScene
from perception.pointcloud import obstacle_cloud, solid_columns
from perception.types import FloatArray, HumanKeypoints, ObjectObservation

TARGET = "object"
"""Name of the object to grasp in the collision scene, before it is picked."""
OTHERS = "other objects"
"""Name of everything else seen above the table."""


def populate_scene(
    scene: CollisionScene,
    observation: ObjectObservation,
    q: FloatArray,
    person: HumanKeypoints | None = None,
    table_centre_xy: tuple[float, float] | None = None,
) -> int:
    """Replace the scene's contents with what ``observation`` shows.

    Parameters
    ----------
    scene
        Cleared, then filled.
    observation
        The object's observation; its frame gives the rest of the view (world frame).
    q
        The arm's joints when the frame was taken [rad]: the gripper in view is filtered out.
    person
        Tracked keypoints, if any.
    table_centre_xy
        Where to centre the table slab (m); defaults to under the camera.

    Returns
    -------
    int
        Number of points seen above the table that are not the object (before filling).
    """
    frame = observation.frame
    scene.clear()
    if table_centre_xy is None:
        table_centre_xy = (float(frame.T_world_camera[0, 3]), float(frame.T_world_camera[1, 3]))
    scene.set_table(observation.support_height, table_centre_xy)
    # the object's whole seen extent, a second view's completion included: the fingers and the
    # held object are checked against it
    scene.set_cloud(TARGET, solid_columns(observation.model_cloud_world,
                                          observation.support_height))
    seen = scene.outside_robot(
        obstacle_cloud(frame, observation.mask, observation.support_height), np.asarray(q))
    if len(seen):
        scene.set_cloud(OTHERS, solid_columns(seen, observation.support_height))
    if person is not None:
        scene.set_person(person)
    return len(seen)
