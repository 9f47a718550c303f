"""An OpenAI-compatible chat-completions client (async, httpx) for the VLM grounder.

It speaks to any server with an OpenAI-style ``POST {base_url}/chat/completions``: the OpenAI API
itself, or a local vLLM, Ollama or LM Studio server. The API key is read from an environment
variable and never leaves the ``Authorization`` header: every error message and log line passes
through a redaction that replaces it with ``***``, and so do credentials in the base URL's
user-info part (``http://user:key@host/v1`` is shown as ``http://***@host/v1``).

A reply is read as a stream and given up once it passes ``max_reply_bytes`` (default 1 MiB): a
server that answers with megabytes fails that try with :class:`VLMReplyTooLargeError` instead of
filling the memory.

Transient failures (connection refused, dropped or reset, timeouts, HTTP 408, 429, 500, 502, 503,
504) are retried with jittered exponential backoff; anything else fails at once with a typed
:class:`VLMError`. A reply the caller cannot use (HTTP 200 without content) is not retried here:
the caller re-asks at its own level.

One module over 500 lines: one HTTP client, its options, its typed error tree and its
retry and size-cap rules, which callers import together.
"""

from __future__ import annotations

import asyncio
import base64
import email.utils
import json
import logging
import math
import os
import random
import re
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import Any

import cv2
import httpx
import numpy as np
from numpy.typing import NDArray

from perception.redaction import redact_url, url_userinfo

logger = logging.getLogger(__name__)

RETRY_STATUS = frozenset({408, 429, 500, 502, 503, 504})
_SNIPPET = 200  # characters of a response body quoted in an error message
MAX_REPLY_BYTES = 1 << 20  # a completion of a few hundred tokens is a few kB
_IMAGE_MIME = {"png": "image/png", "jpg": "image/jpeg", "jpeg": "image/jpeg", "webp": "image/webp"}
# Any bearer token, in case a library message quotes a header.
_BEARER = re.compile(r"(?i)(bearer\s+)[^\s'\",;]+")


@dataclass(frozen=True)
class VLMOptions:
    """Where the model is served and how hard to try.

    Attributes
    ----------
    base_url : str
        API root, e.g. ``"http://127.0.0.1:8000/v1"``; requests go to
        ``base_url.rstrip("/") + "/chat/completions"``.
    model : str
        Model name sent with each request.
    api_key_env : str
        Name of the environment variable holding the API key. When it is unset or empty the
        request carries no ``Authorization`` header (what local servers expect).
    timeout : float
        Limit on one HTTP request, s.
    max_retries : int
        Retries after the first try, for transient failures only.
    backoff_base, backoff_max : float
        Exponential backoff before retry k (0-based): ``min(backoff_max, backoff_base * 2**k)``, s.
    jitter : float
        The backoff is scaled by a uniform factor in ``[1 - jitter, 1]``; in [0, 1].
    retry_after_max : float
        Longest wait honoured from a server's ``Retry-After``, s (0: ignore it).
    temperature : float
        Sampling temperature, in [0, 2].
    max_tokens : int
        Upper bound on the reply length, tokens.
    max_reply_bytes : int
        Most bytes of a response body read (after decompression); a longer body fails the try
        with `VLMReplyTooLargeError` (a 2xx reply) or is cut (an error status).
    """

    base_url: str
    model: str = "gpt-4o"
    api_key_env: str = "HANDOVER_VLM_API_KEY"
    timeout: float = 20.0
    max_retries: int = 2
    backoff_base: float = 0.5
    backoff_max: float = 8.0
    jitter: float = 0.5
    retry_after_max: float = 30.0
    temperature: float = 0.0
    max_tokens: int = 300
    max_reply_bytes: int = MAX_REPLY_BYTES

    def __post_init__(self) -> None:
        if not isinstance(self.base_url, str) or not re.match(
            r"https?://[^/\s]+", self.base_url
        ):
            shown = redact_url(self.base_url) if isinstance(self.base_url, str) else self.base_url
            raise ValueError(f"base_url must be an http(s) URL, got {shown!r}")
        if not isinstance(self.model, str) or not self.model.strip():
            raise ValueError(f"model must be a non-empty string, got {self.model!r}")
        if not isinstance(self.api_key_env, str) or not re.fullmatch(
            r"[A-Za-z_][A-Za-z0-9_]*", self.api_key_env
        ):
            raise ValueError(
                f"api_key_env must be an environment variable name, got {self.api_key_env!r}"
            )
        _positive("timeout", self.timeout)
        _count("max_retries", self.max_retries, 0)
        _nonnegative("backoff_base", self.backoff_base)
        _nonnegative("backoff_max", self.backoff_max)
        _nonnegative("jitter", self.jitter)
        if self.jitter > 1.0:
            raise ValueError(f"jitter must be in [0, 1], got {self.jitter!r}")
        _nonnegative("retry_after_max", self.retry_after_max)
        _nonnegative("temperature", self.temperature)
        if self.temperature > 2.0:
            raise ValueError(f"temperature must be in [0, 2], got {self.temperature!r}")
        _count("max_tokens", self.max_tokens, 1)
        _count("max_reply_bytes", self.max_reply_bytes, 1)

    def __repr__(self) -> str:
        # the dataclass repr would show credentials in the base URL
        fields = ", ".join(f"{name}={getattr(self, name)!r}" for name in self.__dataclass_fields__
                           if name != "base_url")
        return f"VLMOptions(base_url={redact_url(self.base_url)!r}, {fields})"

    @property
    def url(self) -> str:
        """The chat-completions endpoint."""
        return self.base_url.rstrip("/") + "/chat/completions"

    @property
    def shown_url(self) -> str:
        """`url` as it may be shown: credentials in it replaced by ``***``."""
        return redact_url(self.url)


def _real(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def _positive(name: str, value: object) -> None:
    if _real(name, value) <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")


def _nonnegative(name: str, value: object) -> None:
    if _real(name, value) < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")


def _count(name: str, value: object, least: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")


@dataclass
class HTTPAttempt:
    """One HTTP try.

    Attributes
    ----------
    status : int or None
        HTTP status, None when no response came.
    error : str or None
        What went wrong (redacted), None on success.
    wait_before : float
        Time slept before this try, s.
    duration : float
        Time the try took, s.
    """

    status: int | None
    error: str | None
    wait_before: float
    duration: float


@dataclass
class VLMReply:
    """The model's answer: its text, the model the server reported, and every HTTP try."""

    text: str
    model: str
    attempts: list[HTTPAttempt] = field(default_factory=list)


class VLMError(Exception):
    """A chat completion failed. ``attempts`` lists every HTTP try made."""

    def __init__(self, message: str, attempts: list[HTTPAttempt] | None = None) -> None:
        super().__init__(message)
        self.attempts: list[HTTPAttempt] = list(attempts or [])


class VLMTimeoutError(VLMError):
    """No reply within the request timeout or before the caller's deadline."""


class VLMConnectionError(VLMError):
    """The connection was refused, dropped or reset."""


class VLMHTTPError(VLMError):
    """The server answered with an HTTP error status (``status``)."""

    def __init__(
        self, message: str, status: int, attempts: list[HTTPAttempt] | None = None
    ) -> None:
        super().__init__(message, attempts)
        self.status = status


class VLMRateLimitError(VLMHTTPError):
    """HTTP 429. ``retry_after`` is the server's requested wait, s, when it gave one."""

    def __init__(
        self,
        message: str,
        status: int = 429,
        attempts: list[HTTPAttempt] | None = None,
        retry_after: float | None = None,
    ) -> None:
        super().__init__(message, status, attempts)
        self.retry_after = retry_after


class VLMProtocolError(VLMError):
    """HTTP 200 without a usable completion: empty or non-JSON body, no message or content."""


class VLMReplyTooLargeError(VLMProtocolError):
    """A 2xx reply longer than ``limit`` bytes (`VLMOptions.max_reply_bytes`); not retried."""

    def __init__(
        self, message: str, limit: int, attempts: list[HTTPAttempt] | None = None
    ) -> None:
        super().__init__(message, attempts)
        self.limit = limit


class _Secret:
    """Holds the API key out of every repr, str and ``vars()`` listing."""

    __slots__ = ("_value",)

    def __init__(self, value: str) -> None:
        self._value = value

    def reveal(self) -> str:
        return self._value

    def __repr__(self) -> str:
        return "'***'" if self._value else "''"

    __str__ = __repr__

    def __reduce__(self) -> Any:
        raise TypeError("the API key is not picklable")


def redact(text: str, key: str) -> str:
    """``text`` with ``key`` and any bearer token replaced by ``***``."""
    if key:
        text = text.replace(key, "***")
    return _BEARER.sub(r"\1***", text)


def _cut(text: str, limit: int = _SNIPPET) -> str:
    return repr(text if len(text) <= limit else text[:limit] + "…")


def parse_retry_after(value: str | None, now: datetime | None = None) -> float | None:
    """A ``Retry-After`` header as seconds to wait, or None when absent or unparseable.

    Parameters
    ----------
    value : str or None
        delta-seconds (``"3"``, also ``"1.5"``) or an HTTP-date
        (``"Wed, 21 Oct 2015 07:28:00 GMT"``).
    now : datetime, optional
        The current time for an HTTP-date (default: now, UTC).

    Returns
    -------
    float or None
        Seconds, >= 0 (a date in the past gives 0).
    """
    if value is None:
        return None
    value = value.strip()
    if re.fullmatch(r"[0-9]+(\.[0-9]*)?", value):
        seconds = float(value)
        return seconds if math.isfinite(seconds) else None
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError, IndexError, OverflowError):
        return None
    if when is None:
        return None
    if when.tzinfo is None:  # HTTP-dates are GMT
        when = when.replace(tzinfo=timezone.utc)
    now = now or datetime.now(timezone.utc)
    return max(0.0, (when - now).total_seconds())


def backoff_delay(
    retry: int, options: VLMOptions, rng: random.Random, retry_after: float | None = None
) -> float:
    """Seconds to wait before retry ``retry`` (0 for the first retry).

    The exponential delay ``min(backoff_max, backoff_base * 2**retry)`` is scaled by a uniform
    factor in ``[1 - jitter, 1]``, so clients that failed together do not retry together. When the
    server sent ``Retry-After`` (``retry_after``, s) the wait is
    ``max(delay, min(retry_after, retry_after_max))``: the server's request is honoured up to
    ``retry_after_max`` (a server asking for minutes is not waited for in full, the caller's step
    has its own deadline), and never shortens the plain backoff. With the defaults
    (``backoff_max <= retry_after_max``) no wait exceeds ``retry_after_max``.
    """
    if isinstance(retry, bool) or not isinstance(retry, int) or retry < 0:
        raise ValueError(f"retry must be an integer >= 0, got {retry!r}")
    try:
        # ldexp is exact and only overflows when the product is past any finite backoff_max
        full = min(options.backoff_max, math.ldexp(options.backoff_base, retry))
    except OverflowError:
        full = options.backoff_max
    factor = min(1.0, max(1.0 - options.jitter, rng.uniform(1.0 - options.jitter, 1.0)))
    delay = full * factor
    if retry_after is not None and math.isfinite(retry_after):
        delay = max(delay, min(retry_after, options.retry_after_max))
    return delay


def encode_image_data_url(rgb: NDArray[np.uint8], fmt: str = "png") -> str:
    """Encode an RGB image as a ``data:`` URL for an ``image_url`` message part.

    Parameters
    ----------
    rgb : (H, W, 3) uint8
        The image, RGB channel order.
    fmt : str
        ``"png"`` (lossless, default), ``"jpeg"``/``"jpg"`` or ``"webp"``.

    Returns
    -------
    str
        ``"data:image/png;base64,..."`` (or the matching MIME type).
    """
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3:
        shape = getattr(rgb, "shape", None)
        raise ValueError(f"rgb must be an (H, W, 3) array, got shape {shape}")
    if rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8, got {rgb.dtype}")
    if rgb.shape[0] == 0 or rgb.shape[1] == 0:
        raise ValueError(f"rgb must not be empty, got shape {rgb.shape}")
    fmt = fmt.lower()
    if fmt not in _IMAGE_MIME:
        raise ValueError(f"fmt must be one of {sorted(_IMAGE_MIME)}, got {fmt!r}")
    ok, buf = cv2.imencode("." + fmt, np.ascontiguousarray(rgb[:, :, ::-1]))
    if not ok:
        raise ValueError(f"OpenCV could not encode the image as {fmt}")
    return f"data:{_IMAGE_MIME[fmt]};base64," + base64.b64encode(buf.tobytes()).decode("ascii")


class _Borrowed(httpx.AsyncBaseTransport):
    """A caller's transport, kept open when a per-call client closes (the caller owns it)."""

    def __init__(self, inner: httpx.AsyncBaseTransport) -> None:
        self._inner = inner

    async def handle_async_request(self, request: httpx.Request) -> httpx.Response:
        return await self._inner.handle_async_request(request)

    async def aclose(self) -> None:
        pass


@dataclass
class _Outcome:
    """One try's result: a reply, or an error and whether it is worth retrying."""

    attempt: HTTPAttempt
    reply: VLMReply | None = None
    error: VLMError | None = None
    retryable: bool = False
    retry_after: float | None = None


class VLMClient:
    """Asks an OpenAI-compatible server for chat completions.

    Parameters
    ----------
    options : VLMOptions
    rng : random.Random, optional
        Source of the backoff jitter (seeded in tests).
    transport : httpx.AsyncBaseTransport, optional
        Replaces the network transport (tests, proxies); it stays open across calls and its
        owner closes it.

    Notes
    -----
    The API key is read from ``os.environ[options.api_key_env]`` once, here. Each call opens
    its own connection and closes it on return, error or cancellation.
    """

    def __init__(
        self,
        options: VLMOptions,
        *,
        rng: random.Random | None = None,
        transport: httpx.AsyncBaseTransport | None = None,
    ) -> None:
        key = os.environ.get(options.api_key_env, "").strip()
        if key and not re.fullmatch(r"[\x21-\x7e]+", key):
            # never quote the value: it is a secret
            raise ValueError(
                f"the API key in ${options.api_key_env} holds characters not allowed in a header"
            )
        self.options = options
        self._key = _Secret(key)
        # credentials in the URL are a secret too; a library message might quote them bare
        self._userinfo = _Secret(url_userinfo(options.base_url))
        self._rng = rng if rng is not None else random.Random()
        self._transport = None if transport is None else _Borrowed(transport)

    def __repr__(self) -> str:
        return (f"VLMClient(base_url={redact_url(self.options.base_url)!r}, "
                f"model={self.options.model!r})")

    __str__ = __repr__

    @property
    def has_key(self) -> bool:
        """Whether requests carry an ``Authorization`` header."""
        return bool(self._key.reveal())

    def _redact(self, text: str) -> str:
        text = text.replace(self.options.url, self.options.shown_url)
        userinfo = self._userinfo.reveal()
        if userinfo:
            text = text.replace(userinfo, "***")
            _, _, password = userinfo.partition(":")
            if len(password) >= 4:  # shorter would garble the message more than it hides
                text = text.replace(password, "***")
        return redact(text, self._key.reveal())

    async def complete(
        self, messages: list[dict[str, Any]], *, deadline: float | None = None
    ) -> VLMReply:
        """Send one chat completion request, retrying transient failures.

        Parameters
        ----------
        messages : list of dict
            OpenAI chat messages.
        deadline : float, optional
            A ``time.monotonic()`` instant bounding the whole call, sleeps included: each try's
            timeout is cut to the time left, and a backoff that would pass it is not slept.

        Returns
        -------
        VLMReply

        Raises
        ------
        VLMTimeoutError, VLMConnectionError, VLMHTTPError, VLMRateLimitError, VLMProtocolError
            The last failure, carrying every try in ``attempts``; `VLMReplyTooLargeError` (a
            `VLMProtocolError`) for a reply over ``max_reply_bytes``.
        """
        opts = self.options
        payload = {
            "model": opts.model,
            "messages": messages,
            "temperature": opts.temperature,
            "max_tokens": opts.max_tokens,
        }
        headers = {"Accept": "application/json"}
        if self.has_key:
            headers["Authorization"] = "Bearer " + self._key.reveal()
        attempts: list[HTTPAttempt] = []
        wait = 0.0
        async with httpx.AsyncClient(transport=self._transport, follow_redirects=False) as http:
            for retry in range(opts.max_retries + 1):
                limit = opts.timeout
                if deadline is not None:
                    left = deadline - time.monotonic()
                    if left <= 0.0:
                        raise self._deadline_error(attempts)
                    limit = min(limit, left)
                outcome = await self._try_once(http, payload, headers, limit, wait)
                attempts.append(outcome.attempt)
                tries = f"{len(attempts)}/{opts.max_retries + 1}"
                if outcome.reply is not None:
                    logger.debug(
                        "VLM try %s: HTTP %s in %.3f s (waited %.3f s)",
                        tries, outcome.attempt.status, outcome.attempt.duration, wait,
                    )
                    outcome.reply.attempts = attempts
                    return outcome.reply
                assert outcome.error is not None
                outcome.error.attempts = list(attempts)
                last_try = retry == opts.max_retries
                logger.log(
                    logging.INFO if outcome.retryable and not last_try else logging.DEBUG,
                    "VLM try %s failed in %.3f s (waited %.3f s): %s",
                    tries, outcome.attempt.duration, wait, outcome.attempt.error,
                )
                if not outcome.retryable or last_try:
                    raise outcome.error
                wait = backoff_delay(retry, opts, self._rng, outcome.retry_after)
                if deadline is not None and time.monotonic() + wait >= deadline:
                    if time.monotonic() >= deadline:
                        raise self._deadline_error(attempts)
                    raise outcome.error
                await asyncio.sleep(wait)
        raise AssertionError("unreachable: the retry loop returns or raises")

    def _deadline_error(self, attempts: list[HTTPAttempt]) -> VLMTimeoutError:
        tries = f"{len(attempts)} {'try' if len(attempts) == 1 else 'tries'}"
        return VLMTimeoutError(f"deadline passed after {tries} without a reply", attempts)

    async def _try_once(
        self,
        http: httpx.AsyncClient,
        payload: dict[str, Any],
        headers: dict[str, str],
        limit: float,
        wait: float,
    ) -> _Outcome:
        """One POST; never raises for a network or HTTP failure (it is returned instead)."""
        start = time.monotonic()
        cut_by_deadline = limit < self.options.timeout
        fetched: _Fetched | None = None
        error: VLMError | None = None
        retryable = False
        try:
            # wait_for bounds the whole request; httpx's timeout bounds each phase only
            fetched = await asyncio.wait_for(
                self._fetch(http, payload, headers, limit), timeout=limit)
        except (asyncio.TimeoutError, httpx.TimeoutException):
            why = "before the deadline" if cut_by_deadline else "(request timeout)"
            error, retryable = VLMTimeoutError(f"no reply within {limit:.3g} s {why}"), True
        except (httpx.NetworkError, httpx.RemoteProtocolError) as exc:
            # refused, reset, or closed before a response: the next try may get through
            error = VLMConnectionError(self._redact(f"{_describe(exc)} ({self.options.url})"))
            retryable = True
        except httpx.HTTPError as exc:
            error = VLMConnectionError(self._redact(f"{_describe(exc)} ({self.options.url})"))
        duration = time.monotonic() - start
        if fetched is None:
            assert error is not None
            return _Outcome(HTTPAttempt(None, str(error), wait, duration), error=error,
                            retryable=retryable)
        return self._judge(fetched, wait, duration)

    async def _fetch(
        self,
        http: httpx.AsyncClient,
        payload: dict[str, Any],
        headers: dict[str, str],
        limit: float,
    ) -> _Fetched:
        """POST and read the body as a stream, stopping after ``max_reply_bytes``."""
        cap = self.options.max_reply_bytes
        async with http.stream("POST", self.options.url, json=payload, headers=headers,
                               timeout=httpx.Timeout(limit)) as response:
            declared = response.headers.get("content-length", "")
            if declared.isdigit() and int(declared) > cap:
                # said too long up front: not one byte of it is read
                return _Fetched(response, "", int(declared))
            body = bytearray()
            async for chunk in response.aiter_bytes():
                body += chunk
                if len(body) > cap:
                    # leaving the block closes the connection with the rest unread
                    return _Fetched(response, "", len(body))
            text = bytes(body).decode(response.encoding or "utf-8", errors="replace")
            return _Fetched(response, text, None)

    def _judge(self, fetched: _Fetched, wait: float, duration: float) -> _Outcome:
        """Turn a response into a reply or a typed error."""
        response, body = fetched.response, fetched.body
        status = response.status_code
        cap = self.options.max_reply_bytes
        if fetched.over is not None and 200 <= status < 300:
            big = VLMReplyTooLargeError(
                f"HTTP {status}: reply over max_reply_bytes = {cap} bytes "
                f"({fetched.over}+ bytes); not read", cap)
            return _Outcome(HTTPAttempt(status, str(big), wait, duration), error=big)
        if 200 <= status < 300:
            try:
                text, model = _completion_text(body)
            except _BadBody as exc:
                bad = VLMProtocolError(self._redact(f"HTTP {status}: {exc}"))
                return _Outcome(HTTPAttempt(status, str(bad), wait, duration), error=bad)
            reply = VLMReply(text=text, model=model or self.options.model)
            return _Outcome(HTTPAttempt(status, None, wait, duration), reply=reply)
        retry_after = parse_retry_after(response.headers.get("retry-after"))
        message = f"HTTP {status} {response.reason_phrase}".rstrip()
        if fetched.over is not None:
            message += f" (body over max_reply_bytes = {cap} bytes, not read)"
        elif body.strip():
            message += f": {_cut(body.strip())}"
        message = self._redact(message)
        error: VLMError
        if status == 429:
            error = VLMRateLimitError(message, status, retry_after=retry_after)
        else:
            error = VLMHTTPError(message, status)
        return _Outcome(
            HTTPAttempt(status, message, wait, duration),
            error=error,
            retryable=status in RETRY_STATUS,
            retry_after=retry_after,
        )


@dataclass
class _Fetched:
    """A response (its body no longer readable), the body text read, and ``over``: how many
    bytes were seen or announced when the body passed the cap (None when it did not)."""

    response: httpx.Response
    body: str
    over: int | None


class _BadBody(Exception):
    """A 2xx body that holds no completion text."""


def _completion_text(body: str) -> tuple[str, str | None]:
    """The first choice's message content and the reported model, from a completion body."""
    if not body.strip():
        raise _BadBody("empty response body")
    try:
        data = json.loads(body)
    except ValueError:
        raise _BadBody(f"response is not JSON: {_cut(body)}") from None
    if not isinstance(data, dict):
        raise _BadBody(f"response is not a JSON object: {_cut(body)}")
    choices = data.get("choices")
    if not isinstance(choices, list) or not choices:
        raise _BadBody(f"response has no choices: {_cut(body)}")
    first = choices[0]
    message = first.get("message") if isinstance(first, dict) else None
    if not isinstance(message, dict):
        raise _BadBody(f"first choice has no message: {_cut(body)}")
    content = message.get("content")
    if isinstance(content, list):
        # some servers return content parts instead of one string
        content = "".join(
            p.get("text", "") for p in content if isinstance(p, dict) and p.get("type") == "text"
        )
    if not isinstance(content, str) or not content.strip():
        refusal = message.get("refusal")
        if isinstance(refusal, str) and refusal.strip():
            raise _BadBody(f"model refused: {_cut(refusal)}")
        raise _BadBody(f"message content is empty: {_cut(body)}")
    model = data.get("model")
    return content, model if isinstance(model, str) and model else None


def _describe(exc: BaseException) -> str:
    """Exception type and message, e.g. ``ConnectError: [Errno 111] Connection refused``."""
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
