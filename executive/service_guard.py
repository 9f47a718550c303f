"""What guards the operator service's routes: the Bearer token, and the origin and body-size
checks every request passes before it reaches a route (`RequestGuard`)."""

from __future__ import annotations

import json
import secrets

from fastapi import HTTPException, Request
from starlette.datastructures import Headers
from starlette.types import ASGIApp, Message, Receive, Scope, Send

MIN_TOKEN_LENGTH = 16  # characters; token_urlsafe(24) makes 32
MAX_BODY_BYTES = 64 * 1024  # a request body is a few dozen bytes of JSON
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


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


__all__ = ["MAX_BODY_BYTES", "MIN_TOKEN_LENGTH", "SAFE_METHODS", "RequestGuard", "check_token",
           "require_token"]
