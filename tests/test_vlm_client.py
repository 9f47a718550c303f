"""The chat-completions client against a scripted local server: retries, timeouts, deadlines,
cancellation, typed errors, and that the API key is sent yet never shown."""

from __future__ import annotations

import asyncio
import base64
import gzip
import json
import logging
import random
import socket
import time
import traceback
from datetime import datetime, timedelta, timezone
from email.utils import format_datetime
from fractions import Fraction
from typing import Any, TypeVar

import cv2
import httpx
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from perception.region_reply import RegionReplyError
from perception.vlm_client import (
    HTTPAttempt,
    VLMClient,
    VLMConnectionError,
    VLMError,
    VLMHTTPError,
    VLMOptions,
    VLMProtocolError,
    VLMRateLimitError,
    VLMReplyTooLargeError,
    VLMTimeoutError,
    backoff_delay,
    encode_image_data_url,
    parse_retry_after,
)
from perception.vlm_grounding import SYSTEM_PROMPT, ask_regions, region_messages, region_question
from tests.vlm_server import (
    Raw,
    ScriptedVLMServer,
    completion_json,
    drop,
    empty,
    json_body,
    malformed,
    rate_limited,
    reply,
    slow,
    status,
)

KEY_ENV = "HANDOVER_VLM_API_KEY"
SECRET = "sk-proj-Zq8x7TESTSECRET-41f0c9"
GOOD = "human:[1, 2, 3], robot:[7, 8, 9]"
MESSAGES = [{"role": "user", "content": "hello"}]
E = TypeVar("E", bound=VLMError)


@pytest.fixture(autouse=True)
def _no_key(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(KEY_ENV, raising=False)


def _options(server: ScriptedVLMServer, **kw: Any) -> VLMOptions:
    base: dict[str, Any] = dict(base_url=server.base_url, model="test-vlm", timeout=1.0,
                                max_retries=2, backoff_base=0.01, backoff_max=0.05, jitter=0.5,
                                retry_after_max=2.0)
    base.update(kw)
    return VLMOptions(**base)


def _client(server: ScriptedVLMServer, **kw: Any) -> VLMClient:
    return VLMClient(_options(server, **kw), rng=random.Random(0))


def _complete(client: VLMClient, deadline: float | None = None) -> Any:
    return asyncio.run(client.complete(MESSAGES, deadline=deadline))


def _fail(client: VLMClient, kind: type[E], deadline: float | None = None) -> E:
    with pytest.raises(kind) as info:
        _complete(client, deadline)
    return info.value


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# --- replies and protocol errors -----------------------------------------------------------


def test_a_good_reply(vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([reply(GOOD, model="served-model")])
    out = _complete(_client(vlm_server))
    assert out.text == GOOD
    assert out.model == "served-model"
    assert len(out.attempts) == 1
    a = out.attempts[0]
    assert (a.status, a.error, a.wait_before) == (200, None, 0.0)
    assert 0.0 < a.duration < 1.0
    req = vlm_server.requests[0]
    assert req.path == "/v1/chat/completions"
    assert req.body == {"model": "test-vlm", "messages": MESSAGES, "temperature": 0.0,
                        "max_tokens": 300}


def test_the_requested_model_stands_in_when_the_server_names_none(
        vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([json_body({"choices": [{"message": {"content": GOOD}}]})])
    assert _complete(_client(vlm_server)).model == "test-vlm"


def test_a_trailing_slash_in_the_base_url_is_harmless(vlm_server: ScriptedVLMServer) -> None:
    _complete(_client(vlm_server, base_url=vlm_server.base_url + "/"))
    assert vlm_server.requests[0].path == "/v1/chat/completions"


def test_content_parts_are_joined() -> None:
    def answer(request: httpx.Request) -> httpx.Response:
        content = [{"type": "text", "text": "human:[1], "}, {"type": "text", "text": "robot:[2]"}]
        return httpx.Response(200, json={"choices": [{"message": {"content": content}}]})

    client = VLMClient(VLMOptions(base_url="http://vlm.invalid/v1"),
                       transport=httpx.MockTransport(answer))
    assert asyncio.run(client.complete(MESSAGES)).text == "human:[1], robot:[2]"


def test_a_given_transport_serves_several_calls(vlm_server: ScriptedVLMServer) -> None:
    async def main() -> list[str]:
        async with httpx.AsyncHTTPTransport() as transport:
            client = VLMClient(_options(vlm_server), transport=transport)
            return [(await client.complete(MESSAGES)).text for _ in range(2)]

    assert asyncio.run(main()) == [GOOD, GOOD]
    assert len(vlm_server.requests) == 2


@pytest.mark.parametrize(("step", "message"), [
    (malformed(), "not JSON"),
    (empty(), "empty response body"),
    (json_body([1, 2]), "not a JSON object"),
    (json_body({"object": "chat.completion"}), "no choices"),
    (json_body({"choices": []}), "no choices"),
    (json_body({"choices": [{"text": GOOD}]}), "no message"),
    (json_body({"choices": [{"message": {"content": None}}]}), "content is empty"),
    (json_body({"choices": [{"message": {"content": "  \n"}}]}), "content is empty"),
    (json_body({"choices": [{"message": {"content": None, "refusal": "I can't."}}]}),
     "model refused"),
])
def test_unusable_200_replies_are_protocol_errors_without_retry(
        vlm_server: ScriptedVLMServer, step: Any, message: str) -> None:
    vlm_server.set_script([step, reply(GOOD)])
    err = _fail(_client(vlm_server), VLMProtocolError)
    assert message in str(err)
    assert "HTTP 200" in str(err)
    assert len(vlm_server.requests) == 1
    assert [a.status for a in err.attempts] == [200]
    assert err.attempts[0].error == str(err)


# --- retries -------------------------------------------------------------------------------


def test_two_500s_then_a_good_reply(vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([status(500), status(500), reply(GOOD)])
    out = _complete(_client(vlm_server))
    assert out.text == GOOD
    assert len(vlm_server.requests) == 3
    assert [a.status for a in out.attempts] == [500, 500, 200]
    assert out.attempts[0].error is not None and "HTTP 500" in out.attempts[0].error
    assert out.attempts[2].error is None
    assert out.attempts[0].wait_before == 0.0
    # jittered exponential backoff: 0.01 * [0.5, 1], then 0.02 * [0.5, 1]
    assert 0.005 <= out.attempts[1].wait_before <= 0.01
    assert 0.01 <= out.attempts[2].wait_before <= 0.02
    gaps = np.diff([r.time for r in vlm_server.requests])
    assert np.all(gaps >= [0.005, 0.01])


def test_500_forever_gives_up_after_the_retries(vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([status(500, '{"error": "' + "x" * 500 + '"}')])
    err = _fail(_client(vlm_server, max_retries=2), VLMHTTPError)
    assert err.status == 500
    assert len(vlm_server.requests) == 3
    assert [a.status for a in err.attempts] == [500, 500, 500]
    assert str(err).startswith("HTTP 500")
    assert "xxxx" in str(err) and len(str(err)) < 260  # the body is quoted, cut short


@pytest.mark.parametrize("code", [408, 502, 503, 504])
def test_transient_statuses_are_retried(vlm_server: ScriptedVLMServer, code: int) -> None:
    vlm_server.set_script([status(code), reply(GOOD)])
    assert [a.status for a in _complete(_client(vlm_server)).attempts] == [code, 200]


@pytest.mark.parametrize("code", [400, 401, 403, 404, 422])
def test_other_client_errors_fail_at_once(vlm_server: ScriptedVLMServer, code: int) -> None:
    vlm_server.set_script([status(code, '{"error": "no such thing"}'), reply(GOOD)])
    err = _fail(_client(vlm_server), VLMHTTPError)
    assert not isinstance(err, VLMRateLimitError)
    assert err.status == code
    assert f"HTTP {code}" in str(err) and "no such thing" in str(err)
    assert len(vlm_server.requests) == 1


def test_429_waits_for_retry_after(vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([rate_limited("1"), reply(GOOD)])
    out = _complete(_client(vlm_server, retry_after_max=2.0))
    first, second = (r.time for r in vlm_server.requests)
    assert 1.0 <= second - first <= 2.0
    assert [a.status for a in out.attempts] == [429, 200]
    assert out.attempts[1].wait_before == pytest.approx(1.0)


def test_retry_after_is_capped(vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([rate_limited("3600"), reply(GOOD)])
    out = _complete(_client(vlm_server, retry_after_max=0.2))
    first, second = (r.time for r in vlm_server.requests)
    assert 0.2 <= second - first < 0.6
    assert out.attempts[1].wait_before == pytest.approx(0.2)


def test_429_forever_is_a_rate_limit_error(vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([rate_limited("0")])
    err = _fail(_client(vlm_server, max_retries=1), VLMRateLimitError)
    assert isinstance(err, VLMHTTPError)
    assert err.status == 429 and err.retry_after == 0.0
    assert "rate limit reached" in str(err)
    assert len(vlm_server.requests) == 2


def test_a_dropped_connection_is_retried(vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([drop(), reply(GOOD)])
    out = _complete(_client(vlm_server))
    assert out.text == GOOD
    assert [a.status for a in out.attempts] == [None, 200]
    assert out.attempts[0].error


def test_always_dropped_is_a_connection_error(vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([drop()])
    err = _fail(_client(vlm_server, max_retries=2), VLMConnectionError)
    assert len(vlm_server.requests) == 3
    assert [a.status for a in err.attempts] == [None] * 3
    assert "RemoteProtocolError" in str(err) or "ReadError" in str(err)


def test_connection_refused_is_a_connection_error() -> None:
    url = f"http://127.0.0.1:{_free_port()}/v1"
    client = VLMClient(VLMOptions(base_url=url, max_retries=1, backoff_base=0.01,
                                  backoff_max=0.01))
    with pytest.raises(VLMConnectionError) as info:
        asyncio.run(client.complete(MESSAGES))
    assert "ConnectError" in str(info.value) and url in str(info.value)
    assert len(info.value.attempts) == 2


# --- time bounds ---------------------------------------------------------------------------


def test_a_slow_reply_times_out(vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([slow(5.0, GOOD)])
    t0 = time.monotonic()
    err = _fail(_client(vlm_server, timeout=0.3, max_retries=0), VLMTimeoutError)
    assert 0.3 <= time.monotonic() - t0 < 0.6
    assert "0.3 s" in str(err) and "timeout" in str(err)
    assert [a.status for a in err.attempts] == [None]


def test_a_timeout_is_retried(vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([slow(5.0, GOOD), reply(GOOD)])
    out = _complete(_client(vlm_server, timeout=0.2))
    assert [a.status for a in out.attempts] == [None, 200]


def test_the_deadline_bounds_the_whole_call(vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([slow(5.0, GOOD)])
    client = _client(vlm_server, timeout=1.0, max_retries=5)
    t0 = time.monotonic()
    err = _fail(client, VLMTimeoutError, deadline=t0 + 0.4)
    assert time.monotonic() - t0 < 0.4 + 0.2
    assert "deadline" in str(err)
    assert len(vlm_server.requests) == 1


def test_a_backoff_past_the_deadline_is_not_slept(vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([status(503)])
    client = _client(vlm_server, backoff_base=5.0, backoff_max=5.0, jitter=0.0)
    t0 = time.monotonic()
    err = _fail(client, VLMHTTPError, deadline=t0 + 1.0)
    assert time.monotonic() - t0 < 0.5
    assert err.status == 503 and len(err.attempts) == 1


def test_a_passed_deadline_sends_nothing(vlm_server: ScriptedVLMServer) -> None:
    err = _fail(_client(vlm_server), VLMTimeoutError, deadline=time.monotonic() - 1.0)
    assert err.attempts == [] and vlm_server.requests == []


async def _cancel_after_arrival(client: VLMClient, server: ScriptedVLMServer) -> float:
    task = asyncio.create_task(client.complete(MESSAGES))
    t_end = time.monotonic() + 5.0
    while not server.requests and time.monotonic() < t_end:
        await asyncio.sleep(0.005)
    assert server.requests, "the request never arrived"
    await asyncio.sleep(0.05)  # in the server's wait, or in the client's backoff
    t0 = time.monotonic()
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    return time.monotonic() - t0


def test_cancelling_a_request_in_flight_stops_at_once(vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([slow(30.0, GOOD)])
    assert asyncio.run(_cancel_after_arrival(_client(vlm_server, timeout=20.0),
                                             vlm_server)) < 0.2


def test_cancelling_during_a_backoff_stops_at_once(vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([status(500)])
    client = _client(vlm_server, backoff_base=10.0, backoff_max=10.0, jitter=0.0)
    assert asyncio.run(_cancel_after_arrival(client, vlm_server)) < 0.2
    assert len(vlm_server.requests) == 1


def test_the_server_stops_quickly_with_a_slow_request_open() -> None:
    server = ScriptedVLMServer([slow(30.0, GOOD)]).start()
    client = VLMClient(VLMOptions(base_url=server.base_url, timeout=10.0, max_retries=0))

    async def main() -> float:
        task = asyncio.create_task(client.complete(MESSAGES))
        while not server.requests:
            await asyncio.sleep(0.005)
        t0 = time.monotonic()
        await asyncio.to_thread(server.stop)
        stopped = time.monotonic() - t0
        with pytest.raises(VLMConnectionError):  # the slow step hangs up on shutdown
            await task
        return stopped

    assert asyncio.run(main()) < 0.5


# --- backoff and Retry-After ---------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(
    retry=st.integers(0, 2000),
    base=st.floats(0.0, 10.0),
    cap=st.floats(0.0, 60.0),
    jitter=st.floats(0.0, 1.0),
    retry_after=st.none() | st.floats(0.0, 1e6),
    retry_after_max=st.floats(0.0, 120.0),
    seed=st.integers(0, 2**32 - 1),
)
@example(retry=1001, base=0.0, cap=1.0, jitter=0.0, retry_after=None, retry_after_max=0.0, seed=0)
@example(retry=1030, base=5e-324, cap=1.0, jitter=0.0, retry_after=None, retry_after_max=0.0,
         seed=0)
@example(retry=2000, base=0.5, cap=8.0, jitter=1.0, retry_after=30.0, retry_after_max=10.0,
         seed=1)
def test_backoff_delay_bounds(retry: int, base: float, cap: float, jitter: float,
                              retry_after: float | None, retry_after_max: float,
                              seed: int) -> None:
    opts = VLMOptions(base_url="http://x/v1", backoff_base=base, backoff_max=cap, jitter=jitter,
                      retry_after_max=retry_after_max)
    full = float(min(Fraction(cap), Fraction(base) * 2**retry))
    plain = backoff_delay(retry, opts, random.Random(seed))
    assert (1.0 - jitter) * full <= plain <= full
    hinted = backoff_delay(retry, opts, random.Random(seed), retry_after)
    if retry_after is None:
        assert hinted == plain
    else:
        assert hinted == max(plain, min(retry_after, retry_after_max))
        assert hinted <= max(full, retry_after_max)


def test_backoff_rejects_a_negative_retry() -> None:
    with pytest.raises(ValueError, match="retry"):
        backoff_delay(-1, VLMOptions(base_url="http://x/v1"), random.Random(0))


def test_retry_after_parsing() -> None:
    now = datetime(2026, 5, 9, 12, 0, 0, tzinfo=timezone.utc)
    assert parse_retry_after("1") == 1.0
    assert parse_retry_after(" 120 ") == 120.0
    assert parse_retry_after("1.5") == 1.5
    assert parse_retry_after(format_datetime(now + timedelta(seconds=42), usegmt=True),
                             now) == 42.0
    assert parse_retry_after("Sat, 09 May 2026 12:00:10 GMT", now) == 10.0
    assert parse_retry_after("Sat, 09 May 2026 11:00:00 GMT", now) == 0.0  # in the past
    for junk in (None, "", "soon", "-1", "1e3", "nan", "Sat, 99 Foo 2026"):
        assert parse_retry_after(junk, now) is None


# --- the API key ---------------------------------------------------------------------------


def _key_raising_transport(request: httpx.Request) -> httpx.Response:
    # a transport whose error text quotes the request's headers
    raise httpx.ConnectError(f"cannot connect; headers were {dict(request.headers)}",
                             request=request)


def test_the_key_is_sent_but_never_shown(vlm_server: ScriptedVLMServer,
                                         monkeypatch: pytest.MonkeyPatch,
                                         caplog: pytest.LogCaptureFixture) -> None:
    monkeypatch.setenv(KEY_ENV, SECRET)
    caplog.set_level(logging.DEBUG)
    client = _client(vlm_server, max_retries=1, timeout=0.3)
    shown: list[str] = [repr(client), str(client), repr(client.options), repr(vars(client)),
                        str(vars(client))]
    errors: list[VLMError] = []
    vlm_server.set_script([status(500), reply(GOOD)])
    out = _complete(client)
    shown += [repr(out), str(out.attempts)]
    for script in ([status(401, f'{{"error": "Incorrect API key provided: {SECRET}"}}')],
                   [status(500, f"upstream saw Bearer {SECRET}")],
                   [drop()], [slow(5.0, GOOD)], [malformed()], [rate_limited("0")]):
        vlm_server.set_script(script)
        with pytest.raises(VLMError) as info:
            _complete(client)
        errors.append(info.value)
    mocked = VLMClient(_options(vlm_server, max_retries=0),
                       transport=httpx.MockTransport(_key_raising_transport))
    with pytest.raises(VLMConnectionError) as info:
        asyncio.run(mocked.complete(MESSAGES))
    errors.append(info.value)
    assert "***" in str(info.value)  # the quoted header was there, and redacted
    for err in errors:
        assert err.__cause__ is None and err.__context__ is None  # no httpx request attached
        shown += [str(err), repr(err), str(err.args), str(err.attempts),
                  "".join(traceback.format_exception(err))]
    shown += [caplog.text] + [r.getMessage() for r in caplog.records]
    assert caplog.records, "nothing was logged, so the log check is vacuous"
    for text in shown:
        assert SECRET not in text
    sent = [r.headers.get("Authorization") for r in vlm_server.requests]
    assert sent and all(h == f"Bearer {SECRET}" for h in sent)


@pytest.mark.parametrize("value", [None, ""])
def test_without_a_key_no_authorization_header(vlm_server: ScriptedVLMServer,
                                               monkeypatch: pytest.MonkeyPatch,
                                               value: str | None) -> None:
    if value is not None:
        monkeypatch.setenv(KEY_ENV, value)
    client = _client(vlm_server)
    assert not client.has_key
    _complete(client)
    assert all(k.lower() != "authorization" for k in vlm_server.requests[0].headers)


def test_the_key_is_read_from_the_named_variable(vlm_server: ScriptedVLMServer,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MY_VLM_KEY", SECRET)
    _complete(_client(vlm_server, api_key_env="MY_VLM_KEY"))
    assert vlm_server.requests[0].headers.get("Authorization") == f"Bearer {SECRET}"


def test_a_key_unfit_for_a_header_is_refused_without_quoting_it(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(KEY_ENV, "sk-abc\ndef")
    with pytest.raises(ValueError) as info:
        VLMClient(VLMOptions(base_url="http://x/v1"))
    assert "sk-abc" not in str(info.value) and KEY_ENV in str(info.value)


# --- options and images --------------------------------------------------------------------


@pytest.mark.parametrize(("field", "value"), [
    ("base_url", "127.0.0.1:8000/v1"), ("base_url", ""), ("model", " "),
    ("api_key_env", "MY KEY"), ("api_key_env", ""), ("timeout", 0.0), ("timeout", float("inf")),
    ("max_retries", -1), ("max_retries", 1.5), ("max_retries", True), ("backoff_base", -0.1),
    ("backoff_max", float("nan")), ("jitter", 1.5), ("jitter", -0.1), ("retry_after_max", -1.0),
    ("temperature", -0.5), ("temperature", 3.0), ("max_tokens", 0), ("max_reply_bytes", 0),
    ("max_reply_bytes", 1.5e6), ("max_reply_bytes", True),
])
def test_options_are_validated(field: str, value: Any) -> None:
    kw: dict[str, Any] = {"base_url": "http://127.0.0.1:8000/v1", field: value}
    with pytest.raises(ValueError, match=field):
        VLMOptions(**kw)


def test_image_data_url_round_trips() -> None:
    rgb = np.random.default_rng(0).integers(0, 256, (12, 17, 3), dtype=np.uint8)
    url = encode_image_data_url(rgb)
    assert url.startswith("data:image/png;base64,")
    decoded = cv2.imdecode(np.frombuffer(base64.b64decode(url.split(",", 1)[1]), np.uint8),
                           cv2.IMREAD_COLOR)
    assert decoded is not None
    assert np.array_equal(decoded[:, :, ::-1], rgb)
    assert encode_image_data_url(rgb, "jpeg").startswith("data:image/jpeg;base64,")


@pytest.mark.parametrize(("image", "fmt"), [
    (np.zeros((4, 4), np.uint8), "png"), (np.zeros((4, 4, 4), np.uint8), "png"),
    (np.zeros((4, 4, 3), np.float32), "png"), (np.zeros((0, 4, 3), np.uint8), "png"),
    ([[0, 0, 0]], "png"), (np.zeros((4, 4, 3), np.uint8), "gif"),
])
def test_image_encoding_is_validated(image: Any, fmt: str) -> None:
    with pytest.raises(ValueError):
        encode_image_data_url(image, fmt)


# --- the region question -------------------------------------------------------------------


def test_region_question_follows_the_paper() -> None:
    q = region_question("coffee_mug", 5)
    assert "coffee mug" in q and "_" not in q
    assert "5 x 5" in q and "25" in q
    assert q.endswith("in the form human:[id1, id2, id3], robot:[id1, id2, id3].")
    with pytest.raises(ValueError):
        region_question("mug", 0)
    with pytest.raises(ValueError):
        region_question(" ", 5)


def test_ask_regions_sends_the_prompt_and_parses_the_reply(
        vlm_server: ScriptedVLMServer) -> None:
    rgb = np.full((40, 60, 3), (200, 60, 40), np.uint8)
    vlm_server.set_script([reply("Sure! human:[4, 5, 4], robot:[5, 20]")])
    cells, out = asyncio.run(ask_regions(_client(vlm_server), rgb, "coffee_mug", 5))
    assert (cells.human, cells.robot, cells.grounder) == ((4, 5), (20,), "vlm")
    assert out.text.startswith("Sure!")
    body = vlm_server.requests[0].body
    assert body["model"] == "test-vlm"
    system, user = body["messages"]
    assert system == {"role": "system", "content": SYSTEM_PROMPT}
    assert user["role"] == "user"
    text, image = user["content"]
    assert text == {"type": "text", "text": region_question("coffee_mug", 5)}
    assert "coffee mug" in text["text"]
    assert image["type"] == "image_url"
    assert image["image_url"]["url"] == encode_image_data_url(rgb)
    assert body["messages"] == region_messages(rgb, "coffee_mug", 5)


def test_ask_regions_attaches_the_reply_to_a_parse_error(vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([status(502), reply("I cannot see any object.")])
    rgb = np.zeros((8, 8, 3), np.uint8)
    with pytest.raises(RegionReplyError, match="no indices in reply") as info:
        asyncio.run(ask_regions(_client(vlm_server), rgb, "knife", 3))
    got = info.value.reply
    assert got is not None and got.text == "I cannot see any object."
    assert [a.status for a in got.attempts] == [502, 200]
    assert all(isinstance(a, HTTPAttempt) for a in got.attempts)


def test_ask_regions_checks_indices_against_the_grid(vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([reply("human:[1], robot:[10]")])
    with pytest.raises(RegionReplyError, match="outside 1..9"):
        asyncio.run(ask_regions(_client(vlm_server), np.zeros((8, 8, 3), np.uint8), "knife", 3))


def test_recorded_request_bodies_are_json(vlm_server: ScriptedVLMServer) -> None:
    _complete(_client(vlm_server))
    json.dumps(vlm_server.requests[0].body)


# --- the reply size cap --------------------------------------------------------------------


CAP = 4096


def _padded_completion(size: int) -> bytes:
    """A good completion body of exactly ``size`` bytes (JSON padded with spaces)."""
    body = completion_json(GOOD, "scripted-vlm", 1)
    assert len(body) <= size
    return body + b" " * (size - len(body))


def test_a_reply_at_the_cap_is_read(vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([Raw(200, _padded_completion(CAP),
                               (("Content-Type", "application/json"),))])
    assert _complete(_client(vlm_server, max_reply_bytes=CAP)).text == GOOD


def test_a_reply_over_the_cap_fails_naming_the_cap(vlm_server: ScriptedVLMServer) -> None:
    # the server says Content-Length up front: refused before the body is read
    vlm_server.set_script([Raw(200, _padded_completion(CAP + 1),
                               (("Content-Type", "application/json"),)), reply(GOOD)])
    err = _fail(_client(vlm_server, max_reply_bytes=CAP), VLMReplyTooLargeError)
    assert isinstance(err, VLMProtocolError) and err.limit == CAP
    assert f"max_reply_bytes = {CAP} bytes" in str(err) and "HTTP 200" in str(err)
    assert len(vlm_server.requests) == 1  # the same server would send the same again
    assert [a.status for a in err.attempts] == [200] and err.attempts[0].error == str(err)


def test_the_default_cap_is_one_mib() -> None:
    assert VLMOptions(base_url="http://x/v1").max_reply_bytes == 1 << 20


def _endless(pulled: list[int], chunk: bytes) -> httpx.AsyncBaseTransport:
    """A transport answering 200 with a chunked body that never ends; counts chunks read."""

    async def body() -> Any:
        yield b'{"choices": [{"message": {"content": "'
        while True:
            pulled.append(len(chunk))
            yield chunk

    def answer(request: httpx.Request) -> httpx.Response:
        return httpx.Response(200, content=body(), headers={"Content-Type": "application/json"})

    return httpx.MockTransport(answer)


def test_a_streamed_reply_is_read_only_up_to_the_cap() -> None:
    # no Content-Length (chunked): read until past the cap, then the connection is dropped
    pulled: list[int] = []
    chunk = b"x" * 1000
    client = VLMClient(VLMOptions(base_url="http://vlm.invalid/v1", max_reply_bytes=CAP,
                                  max_retries=2), transport=_endless(pulled, chunk))
    err = _fail(client, VLMReplyTooLargeError)
    assert err.limit == CAP and f"{CAP} bytes" in str(err)
    assert len(err.attempts) == 1  # not retried
    assert sum(pulled) <= CAP + len(chunk)


def test_a_never_ending_reply_is_not_held_in_memory() -> None:
    import tracemalloc

    pulled: list[int] = []
    chunk = b"x" * (1 << 16)
    client = VLMClient(VLMOptions(base_url="http://vlm.invalid/v1"),
                       transport=_endless(pulled, chunk))
    tracemalloc.start()
    try:
        _fail(client, VLMReplyTooLargeError)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert sum(pulled) <= (1 << 20) + len(chunk)
    assert peak < 8 << 20, peak  # the cap and a few chunks, not 50 MB


def test_the_cap_counts_decompressed_bytes() -> None:
    # a few kB of gzip that inflates to 2 MB
    packed = gzip.compress(_padded_completion(2_000_000))
    assert len(packed) < CAP

    def answer(request: httpx.Request) -> httpx.Response:
        return httpx.Response(200, content=packed, headers={
            "Content-Type": "application/json", "Content-Encoding": "gzip"})

    client = VLMClient(VLMOptions(base_url="http://vlm.invalid/v1", max_reply_bytes=CAP),
                       transport=httpx.MockTransport(answer))
    _fail(client, VLMReplyTooLargeError)


def test_an_error_status_with_a_huge_body_keeps_its_status(vlm_server: ScriptedVLMServer) -> None:
    vlm_server.set_script([Raw(503, b"e" * (CAP + 1)), reply(GOOD)])
    out = _complete(_client(vlm_server, max_reply_bytes=CAP))
    assert out.text == GOOD  # 503 is retried as ever
    first = out.attempts[0]
    assert first.status == 503 and first.error is not None
    assert f"body over max_reply_bytes = {CAP} bytes, not read" in first.error
    assert "eeee" not in first.error
