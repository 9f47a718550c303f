"""A scripted OpenAI-style chat-completions server on localhost, for tests.

Each POST to ``/v1/chat/completions`` consumes the next step of the script (the last step repeats
once the script is used up)::

    with ScriptedVLMServer([status(500), reply("human:[1], robot:[2]")]) as server:
        VLMOptions(base_url=server.base_url)
"""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

COMPLETIONS_PATH = "/v1/chat/completions"


@dataclass(frozen=True)
class Reply:
    """HTTP 200 with a chat.completion whose first message holds ``text``."""

    text: str
    model: str = "scripted-vlm"


@dataclass(frozen=True)
class Raw:
    """Any status, body and headers, sent as given."""

    code: int
    body: bytes
    headers: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class Slow:
    """Wait ``seconds`` (cut short by shutdown), then reply with ``text``."""

    seconds: float
    text: str


@dataclass(frozen=True)
class Drop:
    """Close the connection without any response."""


Step = Reply | Raw | Slow | Drop


def reply(text: str, model: str = "scripted-vlm") -> Reply:
    """A proper chat.completion with ``choices[0].message.content == text``."""
    return Reply(text, model)


def malformed() -> Raw:
    """HTTP 200 whose body is not JSON."""
    return Raw(200, b"<html>this is not json", (("Content-Type", "text/html"),))


def empty() -> Raw:
    """HTTP 200 with an empty body."""
    return Raw(200, b"", (("Content-Type", "application/json"),))


def json_body(obj: Any, code: int = 200) -> Raw:
    """Any JSON document, e.g. one without ``choices``."""
    return Raw(code, json.dumps(obj).encode(), (("Content-Type", "application/json"),))


def status(code: int, body: str = '{"error": {"message": "scripted failure"}}') -> Raw:
    """An HTTP error status with ``body``."""
    return Raw(code, body.encode(), (("Content-Type", "application/json"),))


def rate_limited(retry_after: str | None = "1") -> Raw:
    """HTTP 429, with ``Retry-After: retry_after`` unless it is None."""
    headers = [("Content-Type", "application/json")]
    if retry_after is not None:
        headers.append(("Retry-After", retry_after))
    body = b'{"error": {"message": "rate limit reached", "type": "rate_limit"}}'
    return Raw(429, body, tuple(headers))


def slow(seconds: float, text: str) -> Slow:
    """Reply with ``text`` after ``seconds``."""
    return Slow(seconds, text)


def drop() -> Drop:
    """Close the connection without responding."""
    return Drop()


@dataclass(frozen=True)
class RecordedRequest:
    """A request as the server saw it; ``time`` is ``time.monotonic()`` on arrival, s."""

    path: str
    headers: dict[str, str]
    body: Any
    time: float


def completion_json(text: str, model: str, number: int) -> bytes:
    """The body of a chat.completion response."""
    return json.dumps({
        "id": f"chatcmpl-scripted-{number}",
        "object": "chat.completion",
        "created": int(time.time()),
        "model": model,
        "choices": [{
            "index": 0,
            "message": {"role": "assistant", "content": text},
            "finish_reason": "stop",
        }],
        "usage": {"prompt_tokens": 100, "completion_tokens": 20, "total_tokens": 120},
    }).encode()


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"  # keep-alive, as real servers do
    timeout = 10.0  # s; an idle keep-alive connection never holds a thread for long
    # headers and body in one segment, sent at once: no Nagle / delayed-ACK stall of ~40 ms
    wbufsize = 1 << 16
    disable_nagle_algorithm = True
    server: _Server

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - base signature
        pass

    def do_GET(self) -> None:  # noqa: N802 - http.server's naming
        self._send(404, b'{"error": "not found"}', ())

    def do_POST(self) -> None:  # noqa: N802 - http.server's naming
        arrived = time.monotonic()
        length = int(self.headers.get("Content-Length") or 0)
        raw = self.rfile.read(length) if length else b""
        try:
            body: Any = json.loads(raw) if raw else None
        except ValueError:
            body = None
        path = self.path
        owner = self.server.owner
        owner._record(RecordedRequest(path, dict(self.headers.items()), body, arrived))
        if path != COMPLETIONS_PATH:
            self._send(404, b'{"error": "not found"}', ())
            return
        step, number = owner._next_step()
        if isinstance(step, Drop):
            self._drop()
        elif isinstance(step, Reply):
            self._send(200, completion_json(step.text, step.model, number),
                       (("Content-Type", "application/json"),))
        elif isinstance(step, Slow):
            if owner._stopping.wait(step.seconds):
                self._drop()  # shutting down: do not keep the server waiting
                return
            self._send(200, completion_json(step.text, "scripted-vlm", number),
                       (("Content-Type", "application/json"),))
        else:
            self._send(step.code, step.body, step.headers)

    def _send(self, code: int, body: bytes, headers: Sequence[tuple[str, str]]) -> None:
        try:
            self.send_response(code)
            for name, value in headers:
                self.send_header(name, value)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)
            self.wfile.flush()
        except OSError:  # the client gave up (timeout, cancellation)
            self.close_connection = True

    def _drop(self) -> None:
        self.close_connection = True
        try:
            self.connection.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    block_on_close = False  # shutdown must not wait for a slow handler
    owner: ScriptedVLMServer

    def handle_error(self, request: Any, client_address: Any) -> None:
        pass  # a client hanging up mid-reply is expected here


class ScriptedVLMServer:
    """A chat-completions server on 127.0.0.1 (a free port) answering from a script.

    Parameters
    ----------
    script : sequence of steps
        Consumed one per completion request; the last step repeats. Default: one good reply.
    """

    def __init__(self, script: Sequence[Step] | None = None) -> None:
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._requests: list[RecordedRequest] = []
        self._script: list[Step] = []
        self._served = 0
        self.set_script(script or [reply("human:[1, 2, 3], robot:[7, 8, 9]")])
        self._httpd = _Server(("127.0.0.1", 0), _Handler)
        self._httpd.owner = self
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        return int(self._httpd.server_address[1])

    @property
    def base_url(self) -> str:
        """``http://127.0.0.1:PORT/v1``."""
        return f"http://127.0.0.1:{self.port}/v1"

    @property
    def requests(self) -> list[RecordedRequest]:
        """A copy of the requests received so far, in arrival order."""
        with self._lock:
            return list(self._requests)

    def set_script(self, script: Sequence[Step]) -> None:
        """Replace the script; the next request gets its first step."""
        if not script:
            raise ValueError("a script needs at least one step")
        with self._lock:
            self._script = list(script)
            self._served = 0

    def start(self) -> ScriptedVLMServer:
        if self._thread is None:
            self._thread = threading.Thread(
                target=self._httpd.serve_forever, kwargs={"poll_interval": 0.02},
                name="scripted-vlm", daemon=True,
            )
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving; slow steps in progress end at once."""
        self._stopping.set()
        if self._thread is not None:
            self._httpd.shutdown()
            self._thread.join(timeout=2.0)
            self._thread = None
        self._httpd.server_close()

    def __enter__(self) -> ScriptedVLMServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _record(self, request: RecordedRequest) -> None:
        with self._lock:
            self._requests.append(request)

    def _next_step(self) -> tuple[Step, int]:
        with self._lock:
            step = self._script[min(self._served, len(self._script) - 1)]
            self._served += 1
            return step, self._served
