"""What ``handover faults`` and ``handover bench ablation`` share on the command line: the back
end options, the results file (``--results``, ``--resume``) and a run that keeps every row.

Everything here checks its input before any episode runs, and turns a bad option into
``typer.BadParameter`` (one line, exit 2).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Annotated, Any

import typer

from executive.runner.core import Backend, BackendUnavailableError, RunnerError
from executive.runner.results import ResultsFileError, ResultsLog, read_results

# Options as both commands declare them (typer reads the annotations)
BackendOption = Annotated[str, typer.Option(
    "--backend", help="where episodes run: local (child processes here) | ray (Ray tasks, "
                      "locally or on a cluster; pip install -e '.\\[cluster]')")]
RayAddressOption = Annotated[str | None, typer.Option(
    "--ray-address", help="with --backend ray: auto (the cluster this machine joined with "
                          "`ray start`) | ray://HOST:10001 (Ray Client); default: RAY_ADDRESS, "
                          "else a Ray instance started here")]
RayMemoryOption = Annotated[int, typer.Option(
    "--ray-memory", min=64, max=1 << 20, help="with --backend ray: memory each task asks the "
                                              "cluster for, MiB")]
RetriesOption = Annotated[int, typer.Option(
    "--max-retries", min=0, max=20, help="with --backend ray: times an episode whose worker "
                                         "was lost (crash, OOM kill, node down) starts again")]
SharedDirOption = Annotated[Path | None, typer.Option(
    "--shared-dir", help="keep each episode's session folder (recording, transitions) under "
                         "this folder; on a cluster, a folder every node mounts")]
ResultsOption = Annotated[Path | None, typer.Option(
    "--results", help="append every episode here as it ends (JSON lines); default: next to "
                      "--json, else a new file in the current folder")]
ResumeOption = Annotated[Path | None, typer.Option(
    "--resume", help="continue the campaign of this results file: episodes it holds are not "
                     "run again, new ones are appended to it")]


def check_backend(name: str, ray_address: str | None) -> None:
    """Refuse an unknown back end, Ray options without Ray, or Ray that is not installed."""
    if name not in ("local", "ray"):
        raise typer.BadParameter(f"unknown back end {name!r}; known: local, ray",
                                 param_hint="--backend")
    if name == "local" and ray_address is not None:
        raise typer.BadParameter("--ray-address needs --backend ray", param_hint="--ray-address")
    if ray_address is not None and ray_address != "auto" \
            and not ray_address.startswith(("ray://", "http://", "https://")) \
            and ":" not in ray_address:
        raise typer.BadParameter(f"{ray_address!r} is neither auto, ray://HOST:PORT nor "
                                 "HOST:PORT", param_hint="--ray-address")
    if name == "ray":
        from executive.runner.ray_backend import load_ray

        try:
            load_ray()
        except BackendUnavailableError as exc:
            raise typer.BadParameter(str(exc), param_hint="--backend") from None


def build_backend(name: str, *, workers: int | None, episode_timeout: float,
                  ray_address: str | None, memory_mib: int, max_retries: int) -> Backend:
    """The back end the options name, connected (Ray) before anything is written.

    ``workers`` is the local back end's process count; with Ray it caps the episodes in
    flight when given (else the cluster's CPUs do).
    """
    import os

    from executive import runner

    if name == "local":
        return runner.LocalBackend(workers or os.cpu_count() or 1, episode_timeout)
    from executive.runner.ray_backend import RayBackend

    backend = RayBackend(ray_address, memory_mib=memory_mib, max_retries=max_retries,
                         episode_timeout=episode_timeout, max_in_flight=workers)
    try:
        backend.connect()
    except RunnerError as exc:
        raise typer.BadParameter(str(exc), param_hint="--ray-address") from None
    return backend


def close_backend(backend: Backend) -> None:
    """Shut down what the back end started (a local Ray instance)."""
    close = getattr(backend, "close", None)
    if callable(close):
        close()


def results_path(campaign: str, results: Path | None, resume: Path | None,
                 json_path: Path | None) -> tuple[Path, ResultsLog | None]:
    """Where this run's results go, and the file it resumes (read), checked up front.

    Parameters
    ----------
    campaign
        The campaign's name (``"faults"``, ``"ablation"``): a resumed file must be one.
    results, resume, json_path
        The options.

    Returns
    -------
    (path, log)
        ``log`` is the resumed file as read, None for a new campaign.

    Raises
    ------
    typer.BadParameter
        For a resumed file that cannot be read or is another campaign's, ``--results`` naming
        another file than ``--resume``, an explicit ``--results`` that already holds results,
        or a path that cannot be written.
    """
    from executive.cli import _check_out_path

    if resume is not None:
        if results is not None and results.resolve() != resume.resolve():
            raise typer.BadParameter("--resume appends to its own file; --results names "
                                     "another", param_hint="--results")
        if not resume.is_file():
            raise typer.BadParameter(f"{resume} is not a file", param_hint="--resume")
        try:
            log = read_results(resume, campaign)
        except ResultsFileError as exc:
            raise typer.BadParameter(str(exc), param_hint="--resume") from None
        _check_out_path(resume, "--resume")
        return resume, log
    if results is not None:
        if results.is_file() and results.stat().st_size > 0:
            raise typer.BadParameter(f"{results} holds results already: --resume {results} "
                                     "continues that campaign", param_hint="--results")
        path = results
    elif json_path is not None:
        path = json_path.with_name(json_path.stem + ".results.jsonl")
    else:
        path = Path(f"{campaign}-{time.strftime('%Y%m%d-%H%M%S')}.jsonl")
    _check_out_path(path, "--results")
    return path, None


def read_log(path: Path, campaign: str) -> ResultsLog:
    """A results file for a report command (typer.BadParameter when it cannot be read)."""
    try:
        return read_results(path, campaign)
    except ResultsFileError as exc:
        raise typer.BadParameter(str(exc), param_hint="FILE") from None


def run_rows(rows: Iterator[Any], write: Callable[[Any], None],
             on_interrupt: Callable[[], None]) -> None:
    """Consume ``rows``, ``write`` each; on Ctrl-C stop the episodes in flight, call
    ``on_interrupt`` and exit 130."""
    try:
        for row in rows:
            write(row)
    except KeyboardInterrupt:
        close = getattr(rows, "close", None)
        if callable(close):
            close()
        on_interrupt()
        raise typer.Exit(130) from None


def skipped(specs: Sequence[Any], key: Callable[[Any], str], log: ResultsLog | None) -> set[int]:
    """Indices of the specs whose key the resumed file holds."""
    if log is None:
        return set()
    done = log.keys()
    return {i for i, spec in enumerate(specs) if key(spec) in done}
