"""The operator service's session manager: it builds a session per request, runs it on its
own thread, publishes what the HTTP side shows of it, and keeps the finished sessions.

It is over 500 lines because `SessionManager` is one lock's worth of state: the request side
and the session thread read and write the same fields under the same lock, so they stay one
class.
"""

from __future__ import annotations

import contextlib
import inspect
import logging
import shutil
import tempfile
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from py_trees.common import Status
from pydantic import ValidationError

from executive.config import SessionConfig
from executive.live_view import LiveView, jpeg
from executive.run_summary import LeafClock, leaf_rows
from executive.service_frames import encode_frame
from executive.service_requests import HandoverRequest, ServiceError, short_errors
from executive.service_state import SessionRun, TreeSnapshot
from executive.session import Session, new_session_id
from executive.session_result import SessionResult, write_session_folder
from executive.sim.object_library import CATEGORIES, instances_of
from executive.sim.session import simulated_session
from executive.tree_shape import node_path, tree_shape
from executive.tree_view import ActivityCounter, render_dot, render_structure
from perception.redaction import redact_url
from trees.handover import STEPS, create_tree

log = logging.getLogger(__name__)

MAX_KEPT = 100  # finished sessions kept in memory (the oldest are dropped)
SVG_CACHE = 8
CAMERA_FPS = 6.0  # live wrist-camera renders per wall second, at most
SCENE_FPS = 3.0  # third-person renders per wall second, at most
TABLE_PERIOD = 0.25  # s of wall time between updates of the leaf table and safety figures
#: What a session folder holds that the page may download.
SESSION_FILES = {"session.json": "application/json", "recording.rrd": "application/octet-stream",
                 "transitions.jsonl": "application/x-ndjson", "tree.json": "application/json",
                 "prompt.png": "image/png"}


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


__all__ = ["CAMERA_FPS", "MAX_KEPT", "SCENE_FPS", "SESSION_FILES", "SVG_CACHE", "TABLE_PERIOD",
           "SessionManager"]
