"""Progress of a campaign: a rich bar on a terminal, one plain line per result elsewhere.

On a terminal, a bar with the count, the rate and the time left, each result printed above it.
When the output is a file or a pipe (CI logs, ``ray job logs``), one line per result with the
same count, rate and time left, so a log shows how far a campaign got without escape codes.
"""

from __future__ import annotations

import time
from types import TracebackType
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    Task,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text


def rate_text(per_s: float | None) -> str:
    """An episode rate for people: per second from 1/s up, else per minute."""
    if not per_s:
        return "-/min"
    return f"{per_s:.1f}/s" if per_s >= 1.0 else f"{60.0 * per_s:.1f}/min"


def eta_text(seconds: float | None) -> str:
    """Time left as H:MM:SS, or ``-:--:--`` when not known yet."""
    if seconds is None:
        return "-:--:--"
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class _RateColumn(ProgressColumn):
    def render(self, task: Task) -> Text:
        return Text(rate_text(task.speed), style="progress.data.speed")


class CampaignProgress:
    """Shows a campaign's progress on ``console``.

    Parameters
    ----------
    console
        Where to show it (stderr); a bar when it is a terminal, plain lines otherwise.
    description
        What runs (``"40 episodes, 2 workers"``).
    total
        Episodes in the campaign, including those done before (a resumed one).
    done
        Episodes done before this run (already in the results file).
    """

    def __init__(self, console: Console, description: str, total: int, done: int = 0) -> None:
        self.console = console
        self.total = total
        self.done = done
        self._start_done = done
        self._t0 = time.monotonic()
        self._bar: Progress | None = None
        self._task: Any = None
        if console.is_terminal:
            self._bar = Progress("[progress.description]{task.description}", BarColumn(),
                                 MofNCompleteColumn(), _RateColumn(), TimeElapsedColumn(),
                                 "eta", TimeRemainingColumn(), console=console)
            self._task = self._bar.add_task(description, total=total, completed=done)
        else:
            self._plain(description + (f" ({done} done before)" if done else ""))

    def _plain(self, line: str) -> None:
        self.console.print(line, markup=False, highlight=False, soft_wrap=True)

    def __enter__(self) -> CampaignProgress:
        if self._bar is not None:
            self._bar.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._bar is not None:
            self._bar.stop()

    def rate(self) -> float | None:
        """Episodes per second in this run so far (None before the first)."""
        n = self.done - self._start_done
        elapsed = time.monotonic() - self._t0
        return n / elapsed if n and elapsed > 0 else None

    def eta(self) -> float | None:
        """Seconds left at this run's rate (None before the first episode)."""
        per_s = self.rate()
        return (self.total - self.done) / per_s if per_s else None

    def result(self, markup: str, plain: str | None = None) -> None:
        """One episode ended: count it and show its line.

        Parameters
        ----------
        markup
            The line with rich markup (on a terminal, above the bar).
        plain
            The line without markup (elsewhere); None strips ``markup``'s.
        """
        self.done += 1
        if self._bar is not None:
            self._bar.console.print(markup, highlight=False)
            self._bar.update(self._task, completed=self.done)
            return
        text = plain if plain is not None else Text.from_markup(markup).plain
        self._plain(f"[{self.done}/{self.total}] {text} ({rate_text(self.rate())}, eta "
                    f"{eta_text(self.eta())})")

    def note(self, markup: str) -> None:
        """A line that is not a result (a warning), above the bar or as a plain line."""
        if self._bar is not None:
            self._bar.console.print(markup, highlight=False)
        else:
            self._plain(Text.from_markup(markup).plain)

