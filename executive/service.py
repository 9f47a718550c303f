"""The operator service: a small HTTP API and a web page to start a simulated handover, watch
its tree and camera, and stop it (abort, or an emergency stop that latches until reset).

One session runs at a time, on its own thread. That thread is the only one that touches the
session's behaviour tree, blackboard and platform state while the session runs (py_trees is
not thread-safe): after every tick it publishes a *snapshot* (statuses, messages, the current
step, sim time, the latest camera frame as JPEG) into the `SessionManager` under a lock, and
the HTTP handlers read only those snapshots. Abort and e-stop requests set the session's own
flags (`Session.request_abort` / `request_estop`, safe from any thread), honoured at the next
tick.

Every endpoint but the page (``GET /``) and its static files needs the token, as an
``Authorization: Bearer <token>`` header. Only the page's own URL carries it as ``?token=``:
the page reads it from there and sends the header, and the API takes no token from a URL
(a URL leaks into histories and logs, and a cross-origin form can post to it). A request that
changes something (any method but GET, HEAD and OPTIONS) is refused with 403 when its
``Origin`` is not the service's own; request bodies are capped at `MAX_BODY_BYTES` (413) and
checked (422, with a short message that never quotes the input)::

    GET  /objects                 the object categories
    POST /sessions                {"object": "mug", "seed": 0, "instance": 0} -> 201
    GET  /sessions                the current session id, the e-stop latch, every session
    GET  /sessions/{id}           status, step, message, outcome, reason, sim time
    POST /sessions/{id}/abort     -> 202 (takes effect at the next tick)
    POST /estop                   e-stop the running session; latch until /estop/reset
    POST /estop/reset             clear the latch (and the platform's e-stop)
    GET  /tree                    structure, statuses and messages (live snapshot)
    GET  /tree.svg                that tree drawn by Graphviz (503 without `dot`)
    GET  /tree.txt                that tree as text
    GET  /frame.jpg               the wrist camera, live (simulation: rendered at a bounded
                                  rate), with the regions and the chosen grasp drawn in
    GET  /scene.jpg               the cell from a fixed third-person viewpoint (simulation)
    GET  /live                    the images' and the tree's versions, for polling
    GET  /sessions/{id}/files/{name}  a finished session's session.json, recording.rrd, ...

``/frame.jpg`` and ``/scene.jpg`` take ``?after=N``: 204 (no body) while the image's version
is still N, so a page polls them cheaply; the version is in the ``X-Image-Version`` header.
A page's <img> cannot send the token, so the page fetches the images with the header and
shows them through blob URLs.

Run it with ``handover serve`` (`serve`): it binds 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import contextlib
import inspect
import json
import logging
import secrets
import shutil
import tempfile
import threading
import time
import traceback
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, get_args

import numpy as np
from fastapi import Depends, FastAPI, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from py_trees.common import Status
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from starlette.datastructures import Headers
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from executive.config import PersonBehaviour, SessionConfig
from executive.live_view import LiveView, jpeg
from executive.run_summary import LeafClock, leaf_rows
from executive.session import Session, new_session_id
from executive.session_result import SessionResult, write_session_folder
from executive.sim.objects import CATEGORIES, instances_of
from executive.sim.session import simulated_session
from executive.tree_shape import TreeShape, node_path, tree_shape
from executive.tree_view import (
    ActivityCounter,
    GraphvizMissingError,
    node_kind,
    render_dot,
    render_structure,
)
from perception.redaction import redact_url
from trees.handover import STEPS, create_tree

log = logging.getLogger(__name__)

WEB_DIR = Path(__file__).resolve().parent / "web"
#: Region colours in the camera image (RGB), as in the Rerun recording.
HUMAN_COLOR = (255, 140, 0)
ROBOT_COLOR = (30, 144, 255)
MASK_ALPHA = 0.45
JPEG_QUALITY = 85
MAX_KEPT = 100  # finished sessions kept in memory (the oldest are dropped)
SVG_CACHE = 8
MIN_TOKEN_LENGTH = 16  # characters; token_urlsafe(24) makes 32
MAX_BODY_BYTES = 64 * 1024  # a request body is a few dozen bytes of JSON
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
CAMERA_FPS = 6.0  # live wrist-camera renders per wall second, at most
SCENE_FPS = 3.0  # third-person renders per wall second, at most
TABLE_PERIOD = 0.25  # s of wall time between updates of the leaf table and safety figures
MAX_PACE = 20.0  # simulated seconds per wall second a request may ask for
#: What a session folder holds that the page may download.
SESSION_FILES = {"session.json": "application/json", "recording.rrd": "application/octet-stream",
                 "transitions.jsonl": "application/x-ndjson", "tree.json": "application/json",
                 "prompt.png": "image/png"}


class ServiceError(Exception):
    """A request the service refuses: ``status`` is the HTTP status, the message the detail."""

    def __init__(self, status: int, detail: str) -> None:
        super().__init__(detail)
        self.status = status
        self.detail = detail


class HandoverRequest(BaseModel):
    """Body of ``POST /sessions``."""

    # strict: a JSON integer, not 1.0, "1" or true
    model_config = ConfigDict(extra="forbid", strict=True)

    object: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_ -]+$",
                        description="object category, see GET /objects")
    seed: int = Field(0, ge=0, le=2**31 - 1, description="scene seed")
    instance: int = Field(0, ge=0, le=2**31 - 1, description="which instance of the category")
    person: PersonBehaviour | None = Field(
        None, description="the simulated person's behaviour (default: the service's)")
    pace: float | None = Field(None, ge=0.0, le=MAX_PACE, allow_inf_nan=False,
                               description="simulated s per wall s (0: as fast as possible; "
                                           "default: the service's)")


@dataclass
class TreeSnapshot:
    """What the HTTP side may read of a tree: copied by the session thread after a tick."""

    session: str | None
    structure: TreeShape
    statuses: dict[str, str]
    messages: dict[str, str]
    version: int = 0
    # path -> how often it ran and its simulated time RUNNING (`NodeActivity.as_json`)
    activity: dict[str, dict[str, Any]] = field(default_factory=dict)
    # the node that was running when an e-stop or abort ended the session, and which it was
    stopped_at: str | None = None
    stop: str | None = None

    def as_json(self) -> dict[str, Any]:
        # the kind of each node (sequence, selector, ..., leaf) for the page's symbols
        kinds = {n.path: node_kind(n.type, len(n.children)) for n in self.structure}
        return {"session": self.session, "structure": self.structure.to_json(),
                "statuses": self.statuses, "messages": self.messages, "kinds": kinds,
                "activity": self.activity, "stopped_at": self.stopped_at, "stop": self.stop,
                "version": self.version}

    def render_statuses(self) -> dict[str, tuple[str, str]]:
        return {p: (s, self.messages.get(p, "")) for p, s in self.statuses.items()}


@dataclass
class SessionRun:
    """One session as the service knows it; fields change only under the manager's lock."""

    id: str
    config: SessionConfig
    session: Session | None  # dropped once the session thread has finished
    thread: threading.Thread | None = None
    status: str = "running"  # "running" | "ended"
    step: str = ""
    message: str = ""
    running: str = ""  # the deepest RUNNING node's name
    pace: float = 1.0
    leaves: list[dict[str, Any]] = field(default_factory=list)  # the leaf table, live
    safety: dict[str, Any] | None = None  # speed and separation figures, live
    sim_time: float = 0.0
    started: float = field(default_factory=time.time)  # wall clock, s since the epoch
    result: SessionResult | None = None
    outcome: str | None = None
    reason: str | None = None
    error: str | None = None  # why the session thread failed, when it did
    folder: Path | None = None
    files: list[str] = field(default_factory=list)  # in the folder, for the page to download
    platform_open: bool = True
    wake: threading.Event = field(default_factory=threading.Event)  # cuts a pacing sleep

    def as_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "id": self.id, "status": self.status, "object": self.config.object,
            "seed": self.config.seed, "instance": self.config.instance,
            "person": self.config.sim.person.behaviour, "pace": self.pace,
            "step": self.step, "message": self.message, "running": self.running,
            "sim_time": self.sim_time, "leaves": self.leaves, "safety": self.safety,
            "files": self.files,
            "started": self.started, "outcome": self.outcome, "reason": self.reason,
            "error": self.error, "wall_time": None, "steps": None,
            "folder": None if self.folder is None else str(self.folder),
        }
        if self.result is not None:
            out["wall_time"] = self.result.wall_time
            out["digest"] = self.result.digest
            out["steps"] = {name: {"status": r.status, "message": r.message,
                                   "duration_s": r.duration, "wall_s": r.wall}
                            for name, r in self.result.steps.items()}
            out["protective_stops"] = len(self.result.protective_stops)
        return out


def _overlay(rgb: np.ndarray, regions: Any) -> np.ndarray:
    """The frame with the person's region and the robot's region tinted."""
    img = np.asarray(rgb, dtype=np.uint8)[..., :3].astype(np.float32)
    if regions is not None:
        for mask, colour in ((getattr(regions, "mask_human", None), HUMAN_COLOR),
                             (getattr(regions, "mask_robot", None), ROBOT_COLOR)):
            if mask is None:
                continue
            m = np.asarray(mask, dtype=bool)
            if m.shape != img.shape[:2]:
                continue
            img[m] = (1.0 - MASK_ALPHA) * img[m] + MASK_ALPHA * np.asarray(colour, np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


def encode_frame(rgb: np.ndarray, regions: Any = None) -> bytes:
    """JPEG bytes of an RGB frame with the region masks blended in."""
    import cv2

    bgr = cv2.cvtColor(_overlay(rgb, regions), cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".jpg", bgr, [int(cv2.IMWRITE_JPEG_QUALITY), JPEG_QUALITY])
    if not ok:
        raise RuntimeError("could not encode the camera frame as JPEG")
    return bytes(buf.tobytes())


def _close_session(session: Session) -> None:
    """Stop the session's threads, drop its blackboard keys, close its platform."""
    with contextlib.suppress(Exception):
        session.close()
    with contextlib.suppress(Exception):  # a platform that fails to close is still done with
        session.platform.close()


class SessionManager:
    """Holds the current session, its thread and snapshots, the finished sessions' results
    and the service's e-stop latch. Every public method is safe from any thread."""

    def __init__(self, sessions_dir: Path | None = None, pace: float = 1.0,
                 config_base: SessionConfig | None = None,
                 session_factory: Callable[..., Session] = simulated_session,
                 camera_fps: float = CAMERA_FPS, scene_fps: float = SCENE_FPS,
                 rerun_grpc: tuple[str, int] | None = None) -> None:
        if pace < 0:
            raise ValueError(f"pace must be >= 0 (0: as fast as possible), got {pace}")
        self.sessions_dir = sessions_dir
        self.pace = pace
        self.config_base = config_base or SessionConfig()
        self._factory = session_factory
        # a factory that takes a recorder gets one (the session's recording.rrd)
        self._factory_records = "recorder" in inspect.signature(session_factory).parameters
        self.camera_fps, self.scene_fps = camera_fps, scene_fps
        #: (bind address, port) of the live recording's gRPC server for Rerun's web viewer
        self.rerun_grpc = rerun_grpc
        self._lock = threading.Lock()
        self._start_lock = threading.Lock()  # held while a session is being built
        self._runs: dict[str, SessionRun] = {}
        self._current: SessionRun | None = None
        self._estop = False
        self._frame: bytes | None = None
        self._frame_version = 0
        self._scene: bytes | None = None
        self._scene_version = 0
        self._svg: dict[int, str] = {}
        # before any session: the tree the base configuration builds, every node INVALID
        root = create_tree(self.config_base)
        structure = tree_shape(root)
        self._snapshot = TreeSnapshot(None, structure,
                                      dict.fromkeys(structure.paths, Status.INVALID.value),
                                      dict.fromkeys(structure.paths, ""))

    # --- requests ------------------------------------------------------------------------------
    def config_for(self, request: HandoverRequest) -> SessionConfig:
        """The base configuration with the request's object, seed and instance (ServiceError
        422 for an unknown object or instance)."""
        if request.object not in CATEGORIES:
            raise ServiceError(422, f"unknown object {request.object!r}; known: "
                                    f"{', '.join(CATEGORIES)}")
        n = instances_of(request.object)
        if request.instance >= n:
            raise ServiceError(422, f"{request.object} has {n} instances "
                                    f"(instance 0..{n - 1}), not {request.instance}")
        data = self.config_base.model_dump()
        data.update(object=request.object, seed=request.seed, instance=request.instance)
        if request.person is not None:
            data["sim"]["person"]["behaviour"] = request.person
        try:
            return SessionConfig.model_validate(data)
        except ValidationError as exc:
            raise ServiceError(422, short_errors(exc.errors())) from None

    def _refuse_if_busy(self) -> None:
        """ServiceError 409 while the e-stop is latched or a session runs (lock held)."""
        if self._estop:
            raise ServiceError(409, "the emergency stop is engaged: reset it "
                                    "(POST /estop/reset) before a new session")
        if self._current is not None:
            raise ServiceError(409, f"a session is running: {self._current.id}")

    def start(self, request: HandoverRequest) -> SessionRun:
        """Build a session for ``request`` and start its thread (ServiceError 409 while one
        runs or the e-stop is engaged, 422 for a bad request)."""
        config = self.config_for(request)
        if not self._start_lock.acquire(blocking=False):
            raise ServiceError(409, "a session is starting")
        try:
            with self._lock:
                self._refuse_if_busy()
            # built here, before its thread starts: nothing else touches a tree meanwhile
            session_id = new_session_id()
            recorder = None
            try:
                recorder = self._recorder(session_id)
                session = (self._factory(config, recorder=recorder) if self._factory_records
                           else self._factory(config))
            except Exception as exc:
                if recorder is not None:
                    with contextlib.suppress(Exception):
                        recorder.close()
                log.error("could not build a session:\n%s", traceback.format_exc())
                raise ServiceError(500, f"could not start the session: "
                                        f"{type(exc).__name__}: {exc}") from None
            if self._factory_records:
                session.session_id = session_id  # its folder is named before it is built
            clock = LeafClock()
            clock.attach(session)
            with self._lock:
                try:
                    self._refuse_if_busy()  # an e-stop may have come while it was built
                except ServiceError:
                    _close_session(session)
                    if recorder is not None:
                        with contextlib.suppress(Exception):
                            recorder.close()
                    raise
                pace = self.pace if request.pace is None else float(request.pace)
                run = SessionRun(id=session.session_id, config=config, session=session,
                                 pace=pace)
                self._runs[run.id] = run
                self._current = run
                self._snapshot = TreeSnapshot(
                    run.id, session.structure,
                    dict.fromkeys(session.structure.paths, Status.INVALID.value),
                    dict.fromkeys(session.structure.paths, ""),
                    self._snapshot.version + 1)
                self._frame = self._scene = None
                self._frame_version += 1
                self._scene_version += 1
                self._forget_old()
                run.thread = threading.Thread(target=self._work,
                                              args=(run, session, recorder, clock),
                                              name=f"handover-session-{run.id}", daemon=True)
                run.thread.start()
            return run
        finally:
            self._start_lock.release()

    def abort(self, session_id: str) -> SessionRun:
        """Ask the session to stop at its next tick (ServiceError 404 unknown, 409 ended)."""
        with self._lock:
            run = self._runs.get(session_id)
            if run is None:
                raise ServiceError(404, f"no session {session_id!r}")
            if run.status != "running" or run.session is None:
                raise ServiceError(409, f"session {session_id} has ended ({run.outcome})")
            run.session.request_abort()
            run.wake.set()
            return run

    def estop(self) -> dict[str, Any]:
        """Emergency-stop the running session (its platform stops at once, the session ends
        at its next tick) and latch: no new session until `reset_estop`."""
        with self._lock:
            self._estop = True
            run = self._current
            if run is not None and run.session is not None and run.platform_open:
                run.session.request_estop()  # sets the flag and calls platform.estop()
                run.wake.set()
            return {"estop": True, "session": None if run is None else run.id}

    def reset_estop(self) -> dict[str, Any]:
        """Clear the latch and, while its platform is still open, the platform's e-stop."""
        with self._lock:
            self._estop = False
            run = self._current
            if run is not None and run.session is not None and run.platform_open:
                run.session.platform.reset_estop()
            return {"estop": False}

    # --- reads -----------------------------------------------------------------------------------
    def get(self, session_id: str) -> dict[str, Any]:
        with self._lock:
            run = self._runs.get(session_id)
            if run is None:
                raise ServiceError(404, f"no session {session_id!r}")
            return run.as_json()

    def overview(self) -> dict[str, Any]:
        with self._lock:
            return {"current": None if self._current is None else self._current.id,
                    "estop": self._estop, "frame_version": self._frame_version,
                    "scene_version": self._scene_version,
                    "tree_version": self._snapshot.version,
                    "sessions": [r.as_json() for r in self._runs.values()]}

    def live(self) -> dict[str, Any]:
        """The versions a page polls often, without the sessions."""
        with self._lock:
            run = self._current
            return {"current": None if run is None else run.id, "estop": self._estop,
                    "frame_version": self._frame_version,
                    "scene_version": self._scene_version,
                    "tree_version": self._snapshot.version,
                    "sim_time": None if run is None else run.sim_time}

    def image(self, which: str) -> tuple[bytes | None, int]:
        """The latest ``frame`` (wrist camera) or ``scene`` JPEG and its version."""
        with self._lock:
            if which == "scene":
                return self._scene, self._scene_version
            return self._frame, self._frame_version

    def session_file(self, session_id: str, name: str) -> Path:
        """A file of a finished session's folder (ServiceError 404 when there is none)."""
        if name not in SESSION_FILES:
            raise ServiceError(404, f"no file {name!r}; a session folder holds "
                                    f"{', '.join(SESSION_FILES)}")
        with self._lock:
            run = self._runs.get(session_id)
            folder = None if run is None else run.folder
        if run is None:
            raise ServiceError(404, f"no session {session_id!r}")
        if folder is None or not (folder / name).is_file():
            raise ServiceError(404, f"session {session_id} has no {name}"
                                    + ("" if folder is not None else
                                       " (the service keeps no folders: serve --sessions DIR)"))
        return folder / name

    def _recorder(self, session_id: str) -> Any | None:
        """The Rerun recording of a session about to be built: ``recording.rrd`` in its folder
        (as ``handover run --record`` writes it), also served live for Rerun's web viewer."""
        if not self._factory_records or (self.sessions_dir is None and self.rerun_grpc is None):
            return None
        from executive.recording import SessionRecorder
        from motion.robot import RobotModel

        if self.sessions_dir is not None:
            path = self.sessions_dir / session_id / "recording.rrd"
        else:  # served only: a scratch file, removed when the session ends
            path = Path(tempfile.mkdtemp(prefix="handover-live-")) / "recording.rrd"
        return SessionRecorder(path, RobotModel(), serve=self.rerun_grpc)

    @property
    def estopped(self) -> bool:
        with self._lock:
            return self._estop

    def snapshot(self) -> TreeSnapshot:
        """The latest tree snapshot (its dicts are replaced, never changed, once published)."""
        with self._lock:
            return self._snapshot

    def frame(self) -> bytes | None:
        with self._lock:
            return self._frame

    def tree_svg(self) -> str:
        """The tree snapshot drawn by Graphviz (cached per snapshot version)."""
        snap = self.snapshot()
        with self._lock:
            cached = self._svg.get(snap.version)
        if cached is not None:
            return cached
        svg = str(render_dot(render_structure(snap.structure, snap.render_statuses(), "dot"),
                             "svg"))
        with self._lock:
            self._svg[snap.version] = svg
            while len(self._svg) > SVG_CACHE:
                self._svg.pop(min(self._svg))
        return svg

    def tree_text(self) -> str:
        snap = self.snapshot()
        return render_structure(snap.structure, snap.render_statuses(), "unicode")

    def wait(self, session_id: str, timeout: float | None = None) -> bool:
        """Block until the session's thread has finished; True when it has."""
        with self._lock:
            run = self._runs.get(session_id)
            thread = None if run is None else run.thread
        if thread is None:
            return run is not None
        thread.join(timeout)
        return not thread.is_alive()

    def shutdown(self, timeout: float = 30.0) -> None:
        """Abort the running session and wait for its thread (service shutdown)."""
        with self._lock:
            run = self._current
            if run is not None and run.session is not None:
                run.session.request_abort()
                run.wake.set()
        if run is not None and run.thread is not None:
            run.thread.join(timeout)

    # --- the session thread ------------------------------------------------------------------
    def _forget_old(self) -> None:
        ended = [k for k, r in self._runs.items() if r.status == "ended"]
        for key in ended[:max(0, len(self._runs) - MAX_KEPT)]:
            del self._runs[key]

    def _publish(self, run: SessionRun, session: Session, view: _View) -> None:
        """Copy what the HTTP side shows of ``session`` (session thread only): the tree after
        every tick; the images, the leaf table and the safety figures at bounded wall rates."""
        statuses = {path: node.status.value for node, path in view.nodes}
        messages = {path: str(node.feedback_message or "") for node, path in view.nodes}
        step, message = session.current_step()
        tip = session.root.tip()
        running = tip.name if tip is not None and tip.status == Status.RUNNING else ""
        if not step and running:  # between the steps (Execute grasp, Retreat): the leaf
            step, message = running, str(tip.feedback_message or "") if tip else ""
        sim_time = session.platform.now()
        new = session.transitions.transitions[view.seen:]
        view.seen += len(new)
        view.activity.extend(new)
        now = time.monotonic()
        frame_jpeg, scene_jpeg = self._images(session, view, now)
        table = None
        if now - view.last_table >= TABLE_PERIOD or session.root.status != Status.RUNNING:
            view.last_table = now
            table = self._table(session, view)
        activity = {p: a.as_json() for p, a in view.activity.at(sim_time).items()}
        with self._lock:
            snap = self._snapshot
            # the running nodes' time grows without transitions: refreshed with the table
            if snap.session != run.id or snap.statuses != statuses or \
                    snap.messages != messages or \
                    ((new or table is not None) and snap.activity != activity):
                self._snapshot = TreeSnapshot(run.id, session.structure, statuses, messages,
                                              snap.version + 1, activity)
            run.sim_time = sim_time
            if step:  # the last step stays shown once the tree has ended
                run.step, run.message = step, message
            run.running = running
            if table is not None:
                run.leaves, run.safety = table
            if frame_jpeg is not None:
                self._frame = frame_jpeg
                self._frame_version += 1
            if scene_jpeg is not None:
                self._scene = scene_jpeg
                self._scene_version += 1

    def _images(self, session: Session, view: _View,
                now: float) -> tuple[bytes | None, bytes | None]:
        """New camera and scene JPEGs when they are due (None otherwise). A simulated platform
        renders them (reading the world, changing nothing); another shows the last frame the
        tree captured, with the region masks."""
        frame_value, regions = session.value("frame"), session.value("regions")
        frame_jpeg = scene_jpeg = None
        platform = session.platform
        try:
            if LiveView.can_render(platform):
                plan = session.value("grasp_plan")
                held = view.live.carry_state(platform, regions, plan)  # every tick: the grip
                if self.camera_fps > 0 and now - view.last_frame >= 1.0 / self.camera_fps:
                    view.last_frame = now
                    frame_jpeg = jpeg(view.live.camera(platform, regions, plan, held))
                if self.scene_fps > 0 and now - view.last_scene >= 1.0 / self.scene_fps:
                    view.last_scene = now
                    scene_jpeg = jpeg(view.live.scene(platform))
            elif frame_value is not None:
                key = (id(frame_value), id(regions))
                if view.frame_key != key:
                    view.frame_key = key
                    frame_jpeg = encode_frame(frame_value.rgb, regions)
        except Exception as exc:  # a bad image must not stop the session
            log.warning("camera image not shown: %s", exc)
        return frame_jpeg, scene_jpeg

    @staticmethod
    def _table(session: Session, view: _View) -> tuple[list[dict[str, Any]],
                                                       dict[str, Any] | None]:
        rows = leaf_rows(session.structure, session.transitions.transitions, view.clock.walls,
                         STEPS)
        monitor = getattr(session.platform, "monitor", None)
        safety = None
        if monitor is not None:
            with contextlib.suppress(Exception):
                safety = monitor.summary().to_json()
                safety["protective_stops"] = len(session.guard.events)
        return [{"path": r.path, "name": r.name, "depth": r.depth, "runs": r.runs,
                 "status": r.status, "start_s": r.start, "sim_s": r.sim_s, "wall_s": r.wall_s,
                 "message": r.message} for r in rows], safety

    def _stopped_snapshot(self, run: SessionRun, outcome: str) -> None:
        """After an e-stop or abort: the tree as it was when the stop came (the last snapshot,
        published after the last tick), with the node then running marked."""
        with self._lock:
            snap = self._snapshot
            if snap.session != run.id:
                return
            running = [p for p, st in snap.statuses.items() if st == Status.RUNNING.value]
            deepest = max(running, key=lambda p: p.count("/"), default=None)
            messages = dict(snap.messages)
            if deepest is not None:
                what = "e-stop" if outcome == "estopped" else "abort"
                messages[deepest] = f"{what} here" + (f" — {messages[deepest]}"
                                                      if messages.get(deepest) else "")
            self._snapshot = TreeSnapshot(run.id, snap.structure, snap.statuses, messages,
                                          snap.version + 1, snap.activity, deepest, outcome)

    def _work(self, run: SessionRun, session: Session, recorder: Any | None = None,
              clock: LeafClock | None = None) -> None:
        if clock is None:
            clock = LeafClock()
            clock.attach(session)
        view = _View(nodes=[(node, node_path(node)) for node in session.root.iterate()],
                     clock=clock, live=LiveView(session.robot))
        pace = run.pace
        timing: dict[str, float] = {}

        def on_tick(s: Session) -> None:
            view.clock.after_tick(s)
            self._publish(run, s, view)
            if pace <= 0:
                return
            now, sim = time.perf_counter(), s.platform.now()
            if not timing:
                timing["wall0"], timing["sim0"] = now, sim
            delay = timing["wall0"] + (sim - timing["sim0"]) / pace - now
            if delay > 0:
                run.wake.wait(delay)  # an abort or e-stop cuts the wait short
            else:  # behind (a slow tick): go on from here, never run fast to catch up
                timing["wall0"] -= delay

        result: SessionResult | None = None
        error: str | None = None
        try:
            result = session.run(on_tick)
        except Exception as exc:
            error = f"{type(exc).__name__}: {exc}"
            log.error("session %s failed:\n%s", run.id, traceback.format_exc())
            with contextlib.suppress(Exception):
                session.root.stop(Status.INVALID)
            with contextlib.suppress(Exception):
                session.platform.stop()
        if result is not None and result.outcome in ("estopped", "aborted"):
            with contextlib.suppress(Exception):
                self._stopped_snapshot(run, result.outcome)
        else:
            with contextlib.suppress(Exception):
                self._publish(run, session, view)
        with contextlib.suppress(Exception):  # the figures as the session ended
            run_table = self._table(session, view)
            with self._lock:
                run.leaves, run.safety = run_table
        with self._lock:
            run.platform_open = False
        _close_session(session)
        if recorder is not None:
            with contextlib.suppress(Exception):
                recorder.close()
            if self.sessions_dir is None:  # a scratch recording for the live viewer
                shutil.rmtree(recorder.path.parent, ignore_errors=True)
        folder = None
        if result is not None and self.sessions_dir is not None:
            folder = self.sessions_dir / run.id
            try:
                write_session_folder(folder, _shown_config(run.config), result)
            except Exception as exc:
                log.error("session %s: could not write %s: %s", run.id, folder, exc)
                folder = None
        files = [] if folder is None else sorted(n for n in SESSION_FILES
                                                 if (folder / n).is_file())
        with self._lock:
            run.result = result
            run.folder = folder
            run.files = files
            run.error = error
            if result is not None:
                run.outcome, run.reason = result.outcome, result.reason
                run.sim_time = result.sim_time
            else:
                run.outcome, run.reason = "error", f"the session failed: {error}"
            run.status = "ended"
            run.session = None
            if self._current is run:
                self._current = None


@dataclass
class _View:
    """What the session thread keeps between publishes."""

    nodes: list[tuple[Any, str]]
    clock: LeafClock
    live: LiveView
    activity: ActivityCounter = field(default_factory=ActivityCounter)
    seen: int = 0  # transitions already counted
    frame_key: tuple[int, int] | None = None
    last_frame: float = -1e9
    last_scene: float = -1e9
    last_table: float = -1e9


def _shown_config(config: SessionConfig) -> SessionConfig:
    """``config`` as it may be written down: credentials in the VLM URL replaced by ``***``."""
    if not config.vlm.base_url:
        return config
    vlm = config.vlm.model_copy(update={"base_url": redact_url(config.vlm.base_url)})
    return config.model_copy(update={"vlm": vlm})


def short_errors(errors: Any) -> str:
    """Pydantic errors as one short line, ``"seed: Input should be ...; object: ..."``.

    Only where and what: the input is never quoted (it may be megabytes, or not JSON-able,
    like the ``inf`` that ``1e400`` parses to).
    """
    parts = []
    for error in list(errors)[:5]:
        loc = [str(p) for p in error.get("loc", ()) if p != "body"]
        if error.get("type") == "json_invalid":  # its loc is the character offset
            parts.append(f"body: not valid JSON (at character {'.'.join(loc) or '?'})")
            continue
        parts.append(f"{'.'.join(loc) or 'body'}: {str(error.get('msg', 'invalid'))[:120]}")
    return "; ".join(parts) or "invalid request"


def _error(status: int, detail: str) -> tuple[Message, Message]:
    body = json.dumps({"detail": detail}).encode()
    return ({"type": "http.response.start", "status": status,
             "headers": [(b"content-type", b"application/json"),
                         (b"content-length", str(len(body)).encode())]},
            {"type": "http.response.body", "body": body})


def _origin_key(origin: str) -> str:
    """``scheme://host:port`` lower-cased, the scheme's default port dropped."""
    scheme, _, rest = origin.strip().lower().partition("://")
    host = rest.rstrip("/")
    for default in ((":80",) if scheme == "http" else (":443",) if scheme == "https" else ()):
        host = host.removesuffix(default)
    return f"{scheme}://{host}"


class RequestGuard:
    """ASGI middleware in front of every route: the origin and body checks.

    * A request that changes something (not GET, HEAD or OPTIONS) whose ``Origin`` (or
      ``Sec-Fetch-Site``) says another site sent it gets 403, before the token is even looked
      at: a page elsewhere must not reach the e-stop reset, whatever it knows.
    * A body over ``max_body`` bytes gets 413: by its ``Content-Length`` before it is read, or
      once that many bytes have come when it has none. A body within it is read here and
      handed on whole.
    """

    def __init__(self, app: ASGIApp, max_body: int = MAX_BODY_BYTES) -> None:
        self.app = app
        self.max_body = max_body

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        refusal = self._refusal(scope, headers)
        if refusal is None:
            declared = headers.get("content-length")
            if declared is not None and (not declared.isdigit()
                                         or int(declared) > self.max_body):
                refusal = (413, f"the request body is limited to {self.max_body} bytes")
        if refusal is not None:
            for message in _error(*refusal):
                await send(message)
            return
        body = bytearray()
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return  # the client left before it had sent its body
            body += message.get("body", b"")
            if len(body) > self.max_body:
                for reply in _error(413, f"the request body is limited to {self.max_body} "
                                         "bytes"):
                    await send(reply)
                return
            if not message.get("more_body", False):
                break
        handed = False

        async def replay() -> Message:
            nonlocal handed
            if not handed:
                handed = True
                return {"type": "http.request", "body": bytes(body), "more_body": False}
            return await receive()  # later calls wait for the disconnect, as before

        await self.app(scope, replay, send)

    @staticmethod
    def _refusal(scope: Scope, headers: Headers) -> tuple[int, str] | None:
        if scope["method"] in SAFE_METHODS:
            return None
        origin = headers.get("origin")
        if origin is not None:
            own = f"{scope.get('scheme', 'http')}://{headers.get('host', '')}"
            if _origin_key(origin) != _origin_key(own):
                return 403, "cross-origin request refused: only the service's own page " \
                            "may change its state"
        if headers.get("sec-fetch-site", "same-origin") not in ("same-origin", "none"):
            return 403, "cross-site request refused: only the service's own page may " \
                        "change its state"
        return None


# --------------------------------------------------------------------------- the app

def require_token(request: Request) -> None:
    """401 unless the request carries the app's token in an ``Authorization: Bearer`` header.

    A ``?token=`` in the URL is not taken: only the page's own URL carries it, for the page's
    script to read.
    """
    token: str = request.app.state.token
    header = request.headers.get("authorization", "")
    given = header[7:].strip() if header[:7].lower() == "bearer " else None
    if given is None or not secrets.compare_digest(given.encode(), token.encode()):
        raise HTTPException(401, "a valid token is needed (Authorization: Bearer <token>)",
                            headers={"WWW-Authenticate": "Bearer"})


def check_token(token: str) -> None:
    """ValueError unless ``token`` is fit to guard the robot: at least `MIN_TOKEN_LENGTH`
    printable ASCII characters without spaces (it travels in a header). The token itself is
    never quoted."""
    if not isinstance(token, str) or len(token) < MIN_TOKEN_LENGTH:
        size = len(token) if isinstance(token, str) else 0
        raise ValueError(f"the service token must be at least {MIN_TOKEN_LENGTH} characters, "
                         f"got {size}: a short one is guessed")
    if not all("\x21" <= c <= "\x7e" for c in token):
        raise ValueError("the service token must be printable ASCII without spaces (it is "
                         "sent in an Authorization header)")


Auth = Annotated[None, Depends(require_token)]


def create_app(token: str, sessions_dir: Path | None = None, pace: float = 1.0,
               config_base: SessionConfig | None = None,
               session_factory: Callable[..., Session] = simulated_session,
               camera_fps: float = CAMERA_FPS, scene_fps: float = SCENE_FPS,
               rerun_viewer: RerunViewer | None = None) -> FastAPI:
    """The operator service. ``token`` guards every endpoint but the page; ``pace``: simulated
    seconds per wall second (1 real time, 0 as fast as possible); ``sessions_dir``: where each
    session's folder is written; ``config_base``: the configuration every request starts from;
    ``rerun_viewer``: Rerun's web viewer showing the running session (`start_rerun_viewer`).
    """
    check_token(token)
    manager = SessionManager(sessions_dir, pace, config_base, session_factory,
                             camera_fps=camera_fps, scene_fps=scene_fps,
                             rerun_grpc=None if rerun_viewer is None else
                             (rerun_viewer.grpc_host, rerun_viewer.grpc_port))

    @contextlib.asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        yield
        manager.shutdown()

    app = FastAPI(title="Handover operator service", version="0.1.0", lifespan=lifespan,
                  docs_url=None, redoc_url=None, openapi_url=None)
    app.state.manager = manager
    app.state.token = token
    app.add_middleware(RequestGuard)

    @app.exception_handler(ServiceError)
    async def service_error(_: Request, exc: ServiceError) -> JSONResponse:
        return JSONResponse({"detail": exc.detail}, status_code=exc.status)

    @app.exception_handler(RequestValidationError)
    async def invalid_request(_: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI's own reply quotes the input: a 5 MB body back, or a 500 for 1e400 (inf
        # is no JSON)
        return JSONResponse({"detail": short_errors(exc.errors())}, status_code=422)

    @app.get("/", include_in_schema=False)
    def page() -> FileResponse:
        # the page's URL holds the token: no Referer with it to anything the page loads
        return FileResponse(WEB_DIR / "index.html", media_type="text/html",
                            headers={"Cache-Control": "no-store",
                                     "Referrer-Policy": "no-referrer"})

    app.mount("/static", StaticFiles(directory=WEB_DIR), name="static")

    @app.get("/objects")
    def objects(_: Auth) -> dict[str, Any]:
        base = manager.config_base
        return {"objects": list(CATEGORIES),
                "instances": {name: instances_of(name) for name in CATEGORIES},
                "persons": list(get_args(PersonBehaviour)),
                "person": base.sim.person.behaviour, "pace": manager.pace}

    @app.post("/sessions", status_code=201)
    def start_session(body: HandoverRequest, _: Auth) -> dict[str, Any]:
        run = manager.start(body)
        return {"id": run.id, "status": "running"}

    @app.get("/sessions")
    def sessions(_: Auth) -> dict[str, Any]:
        return manager.overview()

    @app.get("/sessions/{session_id}")
    def session(session_id: str, _: Auth) -> dict[str, Any]:
        return manager.get(session_id)

    @app.post("/sessions/{session_id}/abort", status_code=202)
    def abort(session_id: str, _: Auth) -> dict[str, Any]:
        run = manager.abort(session_id)
        return {"id": run.id, "abort": "requested"}

    @app.post("/estop")
    def estop(_: Auth) -> dict[str, Any]:
        return manager.estop()

    @app.post("/estop/reset")
    def estop_reset(_: Auth) -> dict[str, Any]:
        return manager.reset_estop()

    @app.get("/tree")
    def tree(_: Auth) -> dict[str, Any]:
        return manager.snapshot().as_json()

    @app.get("/tree.svg")
    def tree_svg(_: Auth) -> Response:
        try:
            svg = manager.tree_svg()
        except GraphvizMissingError as exc:
            raise ServiceError(503, str(exc)) from None
        return Response(svg, media_type="image/svg+xml", headers={"Cache-Control": "no-store"})

    @app.get("/tree.txt")
    def tree_txt(_: Auth) -> Response:
        return Response(manager.tree_text(), media_type="text/plain; charset=utf-8",
                        headers={"Cache-Control": "no-store"})

    def image(which: str, after: int | None) -> Response:
        data, version = manager.image(which)
        headers = {"Cache-Control": "no-store", "X-Image-Version": str(version)}
        if after is not None and version <= after:
            return Response(status_code=204, headers=headers)
        if data is None:
            raise ServiceError(404, "no camera frame yet" if which == "frame"
                               else "no scene image yet (rendered in simulation only)")
        return Response(data, media_type="image/jpeg", headers=headers)

    @app.get("/frame.jpg")
    def frame(_: Auth, after: int | None = None) -> Response:
        return image("frame", after)

    @app.get("/scene.jpg")
    def scene(_: Auth, after: int | None = None) -> Response:
        return image("scene", after)

    @app.get("/live")
    def live(_: Auth) -> dict[str, Any]:
        return manager.live()

    @app.get("/viewer")
    def viewer(_: Auth) -> dict[str, Any]:
        if rerun_viewer is None:
            return {"url": None, "why": "Rerun's web viewer is off (handover serve "
                                        "--rerun-viewer)"}
        return {"url": rerun_viewer.url}

    @app.get("/sessions/{session_id}/files/{name}")
    def session_file(session_id: str, name: str, _: Auth) -> FileResponse:
        path = manager.session_file(session_id, name)
        return FileResponse(path, media_type=SESSION_FILES[name], filename=name,
                            headers={"Cache-Control": "no-store"})

    return app


@dataclass(frozen=True)
class RerunViewer:
    """Rerun's web viewer, served by the SDK next to the service, and where it reads the
    running session's recording (a gRPC server bound to ``grpc_host``)."""

    web_port: int
    grpc_port: int
    grpc_host: str = "127.0.0.1"
    page_host: str = "127.0.0.1"

    @property
    def url(self) -> str:
        from urllib.parse import quote

        data = f"rerun+http://{self.grpc_host}:{self.grpc_port}/proxy"
        return f"http://{self.page_host}:{self.web_port}/?url={quote(data, safe='')}"


def start_rerun_viewer(web_port: int = 9090, grpc_port: int = 9876,
                       page_host: str = "127.0.0.1") -> RerunViewer:
    """Serve Rerun's web viewer (bundled with rerun-sdk: works offline) on ``web_port``; each
    session's recording is served on ``grpc_port`` of this machine's loopback only, as the
    viewer's data carries no token."""
    import rerun as rr

    rr.serve_web_viewer(web_port=web_port, open_browser=False)
    return RerunViewer(web_port=web_port, grpc_port=grpc_port, page_host=page_host)


LOOPBACK = ("127.0.0.1", "localhost", "::1")


def page_url(host: str, port: int, token: str) -> str:
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}/?token={token}"


def serve(host: str = "127.0.0.1", port: int = 8765, token: str | None = None,
          sessions_dir: Path | None = None, pace: float = 1.0,
          config_base: SessionConfig | None = None,
          echo: Callable[[str], None] = print,
          rerun_ports: tuple[int, int] | None = None) -> None:
    """Run the service with uvicorn until interrupted; a random token is made when none is
    given, and printed with the page's URL. ``rerun_ports`` (web, gRPC): also serve Rerun's
    web viewer of the running session, embedded in the page."""
    import uvicorn

    token = token or secrets.token_urlsafe(24)
    viewer = None
    if rerun_ports is not None:
        viewer = start_rerun_viewer(*rerun_ports)
        echo(f"Rerun web viewer: http://127.0.0.1:{rerun_ports[0]}/ (its recording stream on "
             f"127.0.0.1:{rerun_ports[1]}, without the token: only this machine reads it)")
    app = create_app(token, sessions_dir, pace, config_base, rerun_viewer=viewer)
    if host not in LOOPBACK:
        echo(f"warning: listening on {host}, not only this machine: anyone who can reach it "
             "and has the token can move the robot")
    echo(f"operator page: {page_url(host, port, token)}")
    echo(f"token: {token}")
    # no access log: the page's image URLs carry the token
    uvicorn.run(app, host=host, port=port, log_level="warning", access_log=False)


__all__ = ["HandoverRequest", "RerunViewer", "ServiceError", "SessionManager",
           "SessionRun", "TreeSnapshot", "create_app", "encode_frame", "serve",
           "simulated_session", "start_rerun_viewer"]
