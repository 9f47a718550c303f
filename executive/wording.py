"""Small helpers for the words the command line prints (no heavy imports: the CLI's start-up
reads this)."""

from __future__ import annotations

__all__ = ["plural"]


def plural(n: int, word: str, many: str | None = None) -> str:
    """``"1 violation"``, ``"2 violations"``; ``many`` for an irregular plural."""
    return f"{n} {word if n == 1 else (many or word + 's')}"
