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

The pieces live beside this module: the request model and its errors in
`executive.service_requests`, the token and request checks in `executive.service_guard`, the
session thread and the kept sessions in `executive.service_sessions` (what it publishes in
`executive.service_state`), the camera frame's encoding in `executive.service_frames` and
Rerun's web viewer in `executive.service_viewer`.
"""

from __future__ import annotations

import contextlib
import secrets
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Annotated, Any, get_args

from fastapi import Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles

from executive.config import PersonBehaviour, SessionConfig
from executive.service_guard import RequestGuard, check_token, require_token
from executive.service_requests import HandoverRequest, ServiceError, short_errors
from executive.service_sessions import CAMERA_FPS, SCENE_FPS, SESSION_FILES, SessionManager
from executive.service_viewer import RerunViewer, start_rerun_viewer
from executive.session import Session
from executive.sim.object_library import CATEGORIES, instances_of
from executive.sim.session import simulated_session
from executive.tree_view import GraphvizMissingError

WEB_DIR = Path(__file__).resolve().parent / "web"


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


__all__ = ["LOOPBACK", "WEB_DIR", "create_app", "page_url", "serve"]
