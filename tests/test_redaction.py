"""Credentials in a VLM URL are never shown: `redact_url`, and every place that shows a URL."""

from __future__ import annotations

import asyncio
import json
import logging
import socket
import traceback
from typing import Any

import httpx
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from executive.bench.ablation import AblationOptions, summarise
from perception.redaction import redact_url, url_userinfo
from perception.vlm_client import VLMClient, VLMConnectionError, VLMError, VLMOptions

SECRET = "sk-live-9f2TESTKEY0c71"
URL = f"http://alice:{SECRET}@127.0.0.1:{{port}}/v1"


@pytest.mark.parametrize(("url", "shown"), [
    ("http://user:key@host/v1", "http://***@host/v1"),
    (f"https://me:{SECRET}@vlm.example.com:8443/v1?x=1#f", "https://***@vlm.example.com:8443/v1?x=1#f"),
    ("http://token@host/v1", "http://***@host/v1"),
    ("http://user:p@ss@host/v1", "http://***@host/v1"),  # an unescaped "@": the last one counts
    ("HTTP://U:K@[::1]:8000/v1", "HTTP://***@[::1]:8000/v1"),
    ("user:key@host/v1", "***@host/v1"),  # no scheme
    ("//user:key@host/v1", "//***@host/v1"),
    ("  http://user:key@host", "  http://***@host"),
    ("http://host/v1", "http://host/v1"),
    ("http://127.0.0.1:8000/v1/", "http://127.0.0.1:8000/v1/"),
    ("http://host/v1/models@latest", "http://host/v1/models@latest"),  # "@" in the path
    ("http://host/v1?who=a@b", "http://host/v1?who=a@b"),  # "@" in the query
    ("http://@host/v1", "http://@host/v1"),  # empty user-info: nothing to hide
    ("", ""),
    ("not a url", "not a url"),
])
def test_redact_url(url: str, shown: str) -> None:
    assert redact_url(url) == shown
    assert redact_url(shown) == shown  # idempotent


_userinfo_char = st.characters(blacklist_characters="/?#@\x00", blacklist_categories=("Cs", "Z",
                                                                                       "Cc"))


@settings(max_examples=200, deadline=None)
@given(user=st.text(_userinfo_char, max_size=12), password=st.text(_userinfo_char, max_size=24),
       scheme=st.sampled_from(["http", "https", "HTTPS"]),
       rest=st.sampled_from(["", "/", "/v1", ":8000/v1?q=1", "/v1#x"]))
def test_any_userinfo_is_replaced(user: str, password: str, scheme: str, rest: str) -> None:
    userinfo = f"{user}:{password}" if password else user
    url = f"{scheme}://{userinfo}@vlm.example.com{rest}"
    if userinfo:
        assert url_userinfo(url) == userinfo
        assert redact_url(url) == f"{scheme}://***@vlm.example.com{rest}"
    else:
        assert redact_url(url) == url


# --- the client ----------------------------------------------------------------------------


def _refused_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_the_client_never_shows_url_credentials(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG)
    options = VLMOptions(base_url=URL.format(port=_refused_port()), timeout=0.5, max_retries=1,
                         backoff_base=0.0, backoff_max=0.0)
    client = VLMClient(options)
    shown = [repr(options), str(options), repr(client), str(client), options.shown_url]
    with pytest.raises(VLMConnectionError) as info:
        asyncio.run(client.complete([{"role": "user", "content": "hi"}]))
    err = info.value
    shown += [str(err), repr(err), str(err.attempts), "".join(traceback.format_exception(err)),
              caplog.text]
    assert "***@127.0.0.1" in str(err)  # the URL is still named, less its credentials
    for text in shown:
        assert SECRET not in text and "alice" not in text, text


def test_a_library_message_quoting_the_credentials_is_redacted() -> None:
    def quoting(request: httpx.Request) -> httpx.Response:
        raise httpx.ConnectError(f"proxy refused alice:{SECRET} (password {SECRET})",
                                 request=request)

    client = VLMClient(VLMOptions(base_url=URL.format(port=1), max_retries=0),
                       transport=httpx.MockTransport(quoting))
    with pytest.raises(VLMError) as info:
        asyncio.run(client.complete([{"role": "user", "content": "hi"}]))
    assert SECRET not in str(info.value) and "***" in str(info.value)


def test_a_bad_base_url_is_refused_without_its_credentials() -> None:
    with pytest.raises(ValueError) as info:
        VLMOptions(base_url=f"ftp://alice:{SECRET}@host/v1")
    assert SECRET not in str(info.value) and "ftp://***@host/v1" in str(info.value)


def test_options_repr_keeps_the_other_fields() -> None:
    text = repr(VLMOptions(base_url="http://u:k@host/v1", model="m", timeout=3.0))
    assert text.startswith("VLMOptions(base_url='http://***@host/v1', model='m'")
    assert "timeout=3.0" in text and "max_reply_bytes=" in text


# --- written reports -----------------------------------------------------------------------


def test_the_ablation_report_redacts_the_vlm_url() -> None:
    options = AblationOptions(grounder="vlm", vlm={"base_url": "http://u:k@host/v1",
                                                   "model": "m", "api_key": "sk-x"})
    report: dict[str, Any] = summarise(options, [], [])
    assert report["config"]["vlm"] == {"base_url": "http://***@host/v1", "model": "m"}
    assert "u:k" not in json.dumps(report)
