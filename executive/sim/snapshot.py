"""One observation of a simulated scene without running a session: the frame perceive would
capture from the observation pose, and the object it would extract."""

from __future__ import annotations

from executive.config import SimConfig
from executive.sim.platform import PyBulletPlatform
from motion.robot import RobotModel
from perception.pointcloud import observe_object
from perception.types import ObjectObservation, RGBDFrame

_SETTLE_TIMEOUT = 5.0  # simulated s for the arm to come to rest at the observation pose


def observe_scene(category: str, instance: int = 0, seed: int = 0,
                  sim: SimConfig | None = None) -> ObjectObservation:
    """Build the scene for ``category``/``instance``/``seed``, let the arm settle at the
    observation pose, capture one frame and extract the object with the simulated detector.

    Raises
    ------
    UnknownObjectError, ObjectNotFoundError, RuntimeError (the arm never settled)
    """
    from perception.sim_detection import detect_by_segmentation

    robot = RobotModel()
    with PyBulletPlatform(sim or SimConfig(), category, instance, seed,
                          q_start=robot.observe) as platform:
        frame = capture_settled(platform)
    return observe_object(frame, detect_by_segmentation(frame, category), category)


def capture_settled(platform: PyBulletPlatform) -> RGBDFrame:
    """Step ``platform`` until the arm is at rest (as perceive waits), then capture a frame.

    Raises
    ------
    RuntimeError
        When the arm is not still within 5 simulated seconds.
    """
    t0 = platform.now()
    while not platform.arm_still(0.02):
        if platform.now() - t0 > _SETTLE_TIMEOUT:
            raise RuntimeError("the arm did not settle at the observation pose")
        platform.step(1.0 / 30.0)
    return platform.capture()
