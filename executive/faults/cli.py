"""``handover faults``: a fault campaign (locally or on Ray) and ``faults report``, which
rebuilds its tables from the results file without running anything."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from executive.runner.options import (
    BackendOption,
    RayAddressOption,
    RayMemoryOption,
    ResultsOption,
    ResumeOption,
    RetriesOption,
    SharedDirOption,
)
from executive.wording import plural

faults_app = typer.Typer(add_completion=False, invoke_without_command=True)
err = Console(stderr=True)
out = Console()

_COLOURS = {"unsafe": "red", "crash": "red", "safe_abort": "yellow"}


def _list_kinds() -> None:
    from executive.faults.catalogue import CATALOGUE

    table = Table(title="fault kinds")
    for col in ("kind", "what goes wrong", "recoverable", "expected", "fires", "parameters"):
        table.add_column(col)
    for k in CATALOGUE.values():
        table.add_row(k.name, k.summary, "yes" if k.recoverable else "no", k.expect,
                      k.when.describe(), ", ".join(f"{n}={v}" for n, v in k.defaults.items()))
    out.print(table)


def _show(results: list[Any], json_path: Path | None, report: Path | None) -> None:
    """Print the table, write --json and --report, and exit 1 on an unsafe or crashed one."""
    from executive.cli import json_default
    from executive.faults.campaign import markdown_report, rich_table, summarise, unrecovered
    from executive.faults.catalogue import CATALOGUE

    summary = summarise(results)
    out.print(rich_table(summary))
    if json_path is not None:
        json_path.write_text(json.dumps({"summary": summary,
                                         "episodes": [r.to_json() for r in results]}, indent=1,
                                        default=json_default))
    recoverable = {k.name: k.recoverable for k in CATALOGUE.values()}
    if report is not None:
        report.write_text(markdown_report(summary, results, recoverable=recoverable))
    for kind in unrecovered(summary, recoverable):
        err.print(f"[yellow]{kind}[/yellow]: recoverable, but no episode ended in a success")
    bad = summary["unsafe_or_crash"]
    if bad:
        err.print(f"{bad} episode(s) unsafe or crashed")
        raise typer.Exit(1)


@faults_app.callback(invoke_without_command=True)
def faults(
    ctx: typer.Context,
    kinds: Annotated[str | None, typer.Option(
        help="comma-separated fault kinds (default: the whole catalogue, see --list)")] = None,
    seeds: Annotated[int | None, typer.Option(
        min=1, max=1000, help="episodes per kind (seeds 0..N-1); default 5")] = None,
    workers: Annotated[int | None, typer.Option(
        min=1, help="parallel worker processes (default: the number of cores; with --backend "
                    "ray, the most episodes in flight, default the cluster's CPUs)")] = None,
    categories: Annotated[str | None, typer.Option(
        help="comma-separated object categories, taken in turn by seed (default: mug, "
             "flashlight, wrench; with --objects, every category of the set)")] = None,
    objects: Annotated[Path | None, typer.Option(
        help="an external object set folder (URDF + JSON per object, as `handover run "
             "--objects`); default: the built-in library")] = None,
    instances: Annotated[int | None, typer.Option(
        min=1, max=1000, help="instances per category, taken in turn after the categories "
                              "(default 1: each category's first)")] = None,
    json_path: Annotated[Path | None, typer.Option(
        "--json", help="write every episode and the summary here")] = None,
    report: Annotated[Path | None, typer.Option(help="write a Markdown report here")] = None,
    timeout: Annotated[float, typer.Option(min=10.0, help="wall-clock bound per episode, s")
                       ] = 600.0,
    list_kinds: Annotated[bool, typer.Option("--list", help="list the fault kinds and exit")
                          ] = False,
    backend: BackendOption = "local",
    ray_address: RayAddressOption = None,
    ray_memory: RayMemoryOption = 1024,
    max_retries: RetriesOption = 2,
    shared_dir: SharedDirOption = None,
    results: ResultsOption = None,
    resume: ResumeOption = None,
) -> None:
    """Run a fault-injection campaign in simulation, or rebuild one's report.

    Every fault kind over seeds, in parallel (here or on Ray), with the safety invariants
    checked on every control step. Every episode is appended to a results file as it ends:
    `faults report FILE` rebuilds the tables from it, `--resume FILE` continues it (with its
    kinds, seeds, categories and object set unless given again). Exits 1 when an episode is
    unsafe or crashes."""
    if ctx.invoked_subcommand is not None:
        return
    if list_kinds:
        _list_kinds()
        raise typer.Exit(0)
    from executive.cli import _check_out_dir, _check_out_path
    from executive.faults.catalogue import CATALOGUE
    from executive.faults.episode import NO_FAULT  # imports the whole simulation
    from executive.runner import options as runner_options

    _check_out_path(json_path, "--json")
    _check_out_path(report, "--report")
    _check_out_dir(shared_dir, "--shared-dir")
    runner_options.check_backend(backend, ray_address)
    path, log = runner_options.results_path("faults", results, resume, json_path)
    if log is not None:  # what was not given again is the resumed campaign's
        before = log.headers[-1].get("config") or {}
        if kinds is None and before.get("kinds"):
            kinds = ",".join(map(str, before["kinds"]))
        if seeds is None and isinstance(before.get("seeds"), int):
            seeds = before["seeds"]
        # "objects" is what older campaigns called the categories
        named = before.get("categories") or before.get("objects")
        if categories is None and named:
            categories = ",".join(map(str, named))
        if objects is None and before.get("objects_dir"):
            objects = Path(str(before["objects_dir"]))
        if instances is None and isinstance(before.get("instances"), int):
            instances = before["instances"]
    names = list(CATALOGUE) if kinds is None else [k.strip() for k in kinds.split(",")
                                                   if k.strip()]
    unknown = [k for k in names if k not in CATALOGUE and k != NO_FAULT]
    if unknown or not names:
        raise typer.BadParameter(f"unknown fault kind(s) {', '.join(unknown) or '(none given)'}"
                                 f"; known: {', '.join(CATALOGUE)} (and {NO_FAULT}: no fault)",
                                 param_hint="--kinds")
    category_list = [] if categories is None else [c.strip() for c in categories.split(",")
                                                   if c.strip()]
    scenes = _scenes(category_list, objects, instances or 1)
    objects_dir = "" if objects is None else str(objects.resolve())
    from executive.config import (
        TreeConfig,
        recorded_switches,
        switches_differing,
        tree_switches,
    )

    switches = tree_switches(TreeConfig())
    config = {"kinds": names, "seeds": seeds or 5, "categories": category_list,
              "objects_dir": objects_dir or None, "instances": instances or 1,
              "timeout": timeout, "backend": backend, "tree_switches": switches}
    if log is not None:  # episodes of two trees would be mixed in one table
        differ = switches_differing(switches,
                                    recorded_switches(log.headers[-1].get("config") or {}))
        if differ:
            raise typer.BadParameter(f"the campaign was run with other tree switches: {differ}"
                                     "; start a new results file", param_hint="--resume")
    _campaign(names, seeds or 5, scenes, objects_dir, config, workers, timeout, backend,
              ray_address, ray_memory, max_retries, shared_dir, path, log, json_path, report)


def _scenes(categories: list[str], objects: Path | None, instances: int
            ) -> list[tuple[str, int]]:
    """The (category, instance) pairs the seeds take in turn: each category's first instance,
    then each one's second, and so on (a category with fewer instances drops out); empty for
    the campaign's own choice. Unknown categories, instances or object sets are usage
    errors."""
    from executive.cli import _check_scene, _load_objects

    if objects is None:
        from executive.sim.object_library import instances_of

        if not categories and instances > 1:
            raise typer.BadParameter("needs --categories (or --objects)",
                                     param_hint="--instances")
        for c in categories:
            _check_scene(c, 0)
        count = {c: instances_of(c) for c in categories}
    else:
        if not objects.is_dir():
            hint = " (library categories are --categories)" if "," in str(objects) or \
                not objects.suffix else ""
            raise typer.BadParameter(f"{objects} is not an object set folder{hint}",
                                     param_hint="--objects")
        found = _load_objects(objects)
        categories = categories or list(found.categories)
        for c in categories:
            _check_scene(c, 0, objects)
        count = {c: len(found.instances(c)) for c in categories}
    return [(c, i) for i in range(instances) for c in categories if i < count[c]]


def _campaign(names: list[str], seeds: int, scenes: list[tuple[str, int]], objects_dir: str,
              config: dict[str, Any], workers: int | None, timeout: float, backend_name: str,
              ray_address: str | None, ray_memory: int, max_retries: int,
              shared_dir: Path | None, path: Path, log: Any, json_path: Path | None,
              report: Path | None) -> None:
    from executive.faults.campaign import EpisodeSpec, episode_key, results_from_log
    from executive.runner import options as runner_options
    from executive.runner.results import read_results

    def spec(kind: str, seed: int) -> EpisodeSpec:
        if not scenes:
            return EpisodeSpec(kind, seed)
        category, instance = scenes[seed % len(scenes)]
        return EpisodeSpec(kind, seed, object=category, instance=instance,
                           objects_dir=objects_dir)

    episodes = [spec(kind, seed) for kind in names for seed in range(seeds)]
    skip = runner_options.skipped(episodes, episode_key, log)
    if len(skip) < len(episodes):
        _run(episodes, skip, workers, timeout, backend_name, ray_address, ray_memory,
             max_retries, shared_dir, path, log, config)
    else:
        err.print(f"every episode is in {path} already", soft_wrap=True, highlight=False)
    err.print(f"results in {path} (handover faults report {path} rebuilds the tables)",
              soft_wrap=True, highlight=False)
    _show(results_from_log(read_results(path, "faults"), episodes), json_path, report)


def _run(episodes: list[Any], skip: set[int], workers: int | None, timeout: float,
         backend_name: str, ray_address: str | None, ray_memory: int, max_retries: int,
         shared_dir: Path | None, path: Path, log: Any, config: dict[str, Any]) -> None:
    """Run the episodes not in ``skip``, each row written to ``path`` as it ends."""
    from functools import partial

    from executive.faults.campaign import campaign_rows, results_record
    from executive.faults.episode import run_episode
    from executive.runner import options as runner_options
    from executive.runner.progress import CampaignProgress
    from executive.runner.results import ResultsWriter

    backend = runner_options.build_backend(backend_name, workers=workers,
                                           episode_timeout=timeout, ray_address=ray_address,
                                           memory_mib=ray_memory, max_retries=max_retries)
    run = partial(run_episode, record_dir=str(shared_dir.resolve())) if shared_dir else \
        run_episode
    where = getattr(backend, "workers", None)
    description = (f"{len(episodes)} episodes, {plural(where, 'worker')}" if where else
                   f"{len(episodes)} episodes on Ray")
    try:
        with ResultsWriter(path, "faults", config, resume=log is not None) as writer, \
                CampaignProgress(err, description, len(episodes), len(skip)) as progress:

            def keep(item: Any) -> None:
                row, result = item
                writer.write(results_record(row, result))
                colour = _COLOURS.get(result.outcome, "green")
                line = (f"{result.outcome:10s} {result.kind} seed {result.seed} "
                        f"({result.object}): {result.reason[:90]}")
                progress.result(f"[{colour}]{result.outcome:10s}[/{colour}] {result.kind} seed "
                                f"{result.seed} ({result.object}): "
                                f"{escape(result.reason[:90])}", line)

            def interrupted() -> None:
                err.print(f"interrupted: the episodes that ended are in {path}; "
                          f"--resume {path} continues the campaign", soft_wrap=True,
                          highlight=False)

            runner_options.run_rows(campaign_rows(episodes, run, backend, skip), keep,
                                    interrupted)
    finally:
        runner_options.close_backend(backend)


@faults_app.command("report")
def faults_report(
    file: Annotated[Path, typer.Argument(help="a results file (handover faults --results)")],
    json_path: Annotated[Path | None, typer.Option(
        "--json", help="write every episode and the summary here")] = None,
    report: Annotated[Path | None, typer.Option(help="write a Markdown report here")] = None,
) -> None:
    """Rebuild a campaign's tables from its results file, running nothing.

    Exits 1 when an episode is unsafe or crashed."""
    from executive.cli import _check_out_path
    from executive.faults.campaign import results_from_log
    from executive.runner.options import read_log
    from executive.runner.results import ResultsFileError

    _check_out_path(json_path, "--json")
    _check_out_path(report, "--report")
    log = read_log(file, "faults")
    try:
        results = results_from_log(log)
    except ResultsFileError as exc:
        raise typer.BadParameter(str(exc), param_hint="FILE") from None
    if log.torn:
        err.print(f"[yellow]{file}[/yellow]: its last line was cut short (ignored)")
    _show(results, json_path, report)
