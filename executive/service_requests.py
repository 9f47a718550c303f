"""The operator service's request model and its refusals: the body of ``POST /sessions``,
the error a request is refused with, and pydantic errors told in one short line."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from executive.config import PersonBehaviour

MAX_PACE = 20.0  # simulated seconds per wall second a request may ask for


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


__all__ = ["MAX_PACE", "HandoverRequest", "ServiceError", "short_errors"]
