"""Sessions on the real robot: a Gen3 over kortex_api, a wrist RealSense and a pose estimator,
running the same tree file as the simulation.

What differs from a simulated session is only what the tree is handed: the platform
(`Gen3Platform`), the object detector (`perception.real_detection.detect_object_real`: an
open-vocabulary detector from a local checkpoint when one is given, else the depth-only
tabletop segmentation of a lone object) and the clock (wall time, no lock-step: jobs run while
the tree keeps ticking).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator

from executive.backends import Backends
from executive.config import SessionConfig
from executive.gen3.config import Gen3Config
from perception.types import RGBDFrame


class HardwareError(ValueError):
    """The hardware configuration is unusable (a file missing, a model of the wrong kind)."""


class HardwareConfig(BaseModel):
    """The real cell: the arm, the wrist camera and the models perception loads from disk.

    Attributes
    ----------
    robot : how to reach and drive the arm
    camera_calibration : YAML/JSON T_endeffector_camera (`perception.realsense`), required:
        a wrong camera pose puts every grasp in the wrong place
    camera_serial : the RealSense to open (None: the first one found)
    pose_model : MediaPipe PoseLandmarker ``.task`` file or a MoveNet-style ``.onnx`` model
    detector_model : local OWL-ViT/OWLv2 folder; None: a lone object on the table is the one
    segmenter_model : local SAM folder (with ``detector_model``); None: tabletop segmentation
    table_top : world (robot base) z of the table surface, m (0 with the arm on the table)
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    robot: Gen3Config = Gen3Config()
    camera_calibration: Path
    camera_serial: str | None = Field(None, min_length=1)
    pose_model: Path
    detector_model: Path | None = None
    segmenter_model: Path | None = None
    table_top: float = Field(0.0, ge=-1.0, le=1.0, description="m")

    @field_validator("camera_calibration", "pose_model")
    @classmethod
    def _file(cls, value: Path) -> Path:
        if not value.is_file():
            raise ValueError(f"{value} is not a file")
        return value

    @field_validator("camera_calibration")
    @classmethod
    def _calibration(cls, value: Path) -> Path:
        # read it now: a malformed or inverted file is a usage error before anything opens
        # (CalibrationError is a ValueError, reported as a validation error)
        from perception.realsense import load_camera_calibration

        load_camera_calibration(value)
        return value

    @field_validator("pose_model")
    @classmethod
    def _pose_kind(cls, value: Path) -> Path:
        if value.suffix.lower() not in (".task", ".onnx"):
            raise ValueError(f"{value}: a pose model is a MediaPipe .task file or an .onnx "
                             "model")
        return value

    @field_validator("detector_model", "segmenter_model")
    @classmethod
    def _folder(cls, value: Path | None) -> Path | None:
        if value is not None and not value.is_dir():
            raise ValueError(f"{value} is not a folder (a local checkpoint)")
        return value


def pose_detector(path: Path) -> Any:
    """The person-pose detector for a model file: MediaPipe for ``.task``, ONNX for
    ``.onnx``."""
    from perception.pose_detectors import MediaPipePoseDetector, OnnxPoseDetector

    if path.suffix.lower() == ".task":
        return MediaPipePoseDetector(path)
    return OnnxPoseDetector(path)


def real_detector(hw: HardwareConfig) -> Callable[[RGBDFrame, str], NDArray[np.bool_]]:
    """The object detector the Perceive leaf calls on real frames."""
    from perception.real_detection import detect_object_real
    from perception.tabletop import TabletopOptions

    detector = segmenter = None
    if hw.detector_model is not None:
        from perception.open_vocab import OpenVocabDetector, OpenVocabOptions

        detector = OpenVocabDetector.from_pretrained(
            OpenVocabOptions(model=str(hw.detector_model)))
    if hw.segmenter_model is not None:
        from perception.open_vocab import BoxPromptedSegmenter, SegmenterOptions

        segmenter = BoxPromptedSegmenter.from_pretrained(
            SegmenterOptions(model=str(hw.segmenter_model)))
    tabletop = TabletopOptions()

    def detect(frame: RGBDFrame, name: str) -> NDArray[np.bool_]:
        return detect_object_real(frame, name, detector, segmenter, tabletop)

    return detect


def gen3_session(config: SessionConfig, hw: HardwareConfig, *, kortex: Any | None = None,
                 camera: Any | None = None, people: Any | None = None,
                 detect: Callable[[RGBDFrame, str], NDArray[np.bool_]] | None = None,
                 recorder: Any | None = None) -> Any:
    """A session on the real cell (the caller closes ``session.platform`` and stops the
    devices in ``session.owned``).

    ``kortex``, ``camera``, ``people`` and ``detect`` replace the real kortex_api modules, the
    RealSense, the pose estimator and the detector (tests pass stand-ins); by default each is
    opened from ``hw``. Everything is opened before the arm is connected, so a missing package
    or model fails before the robot is touched.

    Raises
    ------
    KortexUnavailableError, RealSenseUnavailableError, DetectorUnavailableError
        When a package is missing (each message says how to install it).
    PlatformError
        When the arm cannot be reached.
    """
    from executive.gen3.kortex import load_kortex
    from executive.gen3.platform import Gen3Platform
    from executive.session import Session
    from motion.robot import RobotModel

    k = load_kortex() if kortex is None else kortex
    detect = detect or real_detector(hw)
    if people is None:
        from perception.person_pose import PersonPoseEstimator
        from perception.person_tracking import PersonTracker

        people = PersonPoseEstimator(pose_detector(hw.pose_model), PersonTracker())
    opened = None
    if camera is None:
        from perception.realsense import RealSenseCamera, RealSenseOptions

        camera = opened = RealSenseCamera(RealSenseOptions(serial=hw.camera_serial,
                                                           calibration=hw.camera_calibration))
        camera.start()
    robot = RobotModel()
    try:
        platform = Gen3Platform(hw.robot, robot, camera=camera, people=people, kortex=k)
    except BaseException:
        if opened is not None:
            opened.stop()
        raise
    try:
        session = Session(config, platform, robot, hw.table_top, lockstep=False,
                          recorder=recorder, backends=Backends(detect=detect))
        if opened is not None:
            session.owned.append(opened)
        return session
    except BaseException:
        platform.close()
        if opened is not None:
            opened.stop()
        raise


def run_gen3(config: SessionConfig, hw: HardwareConfig, record: Path | None = None,
             on_tick: Callable[[Any], None] | None = None, **standins: Any) -> Any:
    """Run one session on the real cell, then close the arm's connection and stop the camera;
    with ``record``, keep its files in that folder (`executive.session.run_recorded`)."""
    from executive.session import run_recorded

    return run_recorded(
        config, lambda recorder: gen3_session(config, hw, recorder=recorder, **standins),
        record, on_tick)
