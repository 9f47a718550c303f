"""Credentials out of what is shown: URLs with a user and password in them.

A VLM base URL may carry credentials in its user-info part (``http://user:key@host/v1``, the
way some proxies and self-hosted servers take them). Anything that shows, logs or writes such
a URL (error messages, result JSON, session folders) passes it through `redact_url` first.
"""

from __future__ import annotations

import re

__all__ = ["redact_url", "url_userinfo"]

# An optional scheme and "//", then the authority's user-info: everything up to the last "@"
# before the path, query or fragment starts (RFC 3986 allows no unescaped "@" in a password,
# but people write them; greedy matching takes the last "@").
_USERINFO = re.compile(
    r"^(?P<head>\s*(?:[A-Za-z][A-Za-z0-9+.\-]*:)?//)?(?P<userinfo>[^/?#\s]*)@")


def url_userinfo(url: str) -> str:
    """The user-info part of ``url`` (``"user:key"`` of ``http://user:key@host``), or ``""``."""
    match = _USERINFO.match(url) if isinstance(url, str) else None
    return "" if match is None else match.group("userinfo")


def redact_url(url: str) -> str:
    """``url`` with its user-info (user name and password) replaced by ``***``.

    Parameters
    ----------
    url : str
        Any URL, well-formed or not (``"user:key@host/v1"`` without a scheme is redacted too).

    Returns
    -------
    str
        ``"http://***@host/v1"`` for ``"http://user:key@host/v1"``; a URL without user-info
        comes back unchanged.

    Examples
    --------
    >>> redact_url("https://me:sk-123@vlm.example.com:8443/v1")
    'https://***@vlm.example.com:8443/v1'
    >>> redact_url("http://127.0.0.1:8000/v1")
    'http://127.0.0.1:8000/v1'
    """
    if not isinstance(url, str):
        return url
    if not url_userinfo(url):
        return url
    return _USERINFO.sub(lambda m: f"{m.group('head') or ''}***@", url, count=1)
