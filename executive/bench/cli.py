"""``handover bench``: the paper's ablation and the performance figures."""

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

bench_app = typer.Typer(add_completion=False, no_args_is_help=True,
                        help="Benchmarks: the paper's ablation tables and timing figures.")
err = Console(stderr=True)
out = Console()


def _pct(rate: float | None) -> str:
    return "-" if rate is None else f"{100.0 * rate:.1f}%"


Z_95 = 1.959963984540054  # the standard normal's 97.5th percentile


def wilson(k: int, n: int, z: float = Z_95) -> list[float] | None:
    """The Wilson score interval of a rate of ``k`` in ``n`` (95 % by default), as
    [low, high]; None without trials. Unlike the normal approximation it stays in [0, 1] and
    is not empty at 0/n or n/n, as small ablations often are."""
    if n <= 0:
        return None
    p, z2 = k / n, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * ((p * (1 - p) / n + z2 / (4 * n * n)) ** 0.5) / (1 + z2 / n)
    # exactly 0 and 1 at the ends (rounding leaves 1 - 1e-16 at n/n)
    return [0.0 if k == 0 else max(0.0, centre - half),
            1.0 if k == n else min(1.0, centre + half)]


def _pct_ci(rate: float | None, ci: list[float] | None) -> str:
    """``"45.0% (32.1-58.6)"``: a rate and its 95 % interval."""
    if rate is None:
        return "-"
    return _pct(rate) + ("" if ci is None else f" ({100 * ci[0]:.1f}-{100 * ci[1]:.1f})")


def with_intervals(report: dict[str, Any]) -> dict[str, Any]:
    """The report with a Wilson 95 % interval beside every rate (``*_ci``), the project's
    version and commit (``version``), and no rate for what did not run: with no physical
    sessions ``physical.success_rate`` is None, not 0."""
    from executive.version import version_info

    out = dict(report)
    rows = []
    for row in report["rows"]:
        row = dict(row)
        n = row["n"]
        row["success_rate_ci"] = wilson(row["successes"], n)
        row["success_rate_surface_ci"] = None if n == 0 or row.get("success_rate_surface") \
            is None else wilson(round(row["success_rate_surface"] * n), n)
        row["per_category"] = {cat: {**v, "success_rate_ci": wilson(v["successes"], v["n"])}
                               for cat, v in row["per_category"].items()}
        rows.append(row)
    out["rows"] = rows
    phys = dict(report["physical"])
    if not phys["n"]:
        phys["success_rate"] = None
    phys["success_rate_ci"] = wilson(phys["successes"], phys["n"])
    phys["per_category"] = {cat: {**v, "success_rate_ci": wilson(v["successes"], v["n"])}
                            for cat, v in phys["per_category"].items()}
    phys["criteria"] = {
        name: {**v, "success_rate": v["success_rate"] if v["n"] else None,
               "success_rate_ci": wilson(v["successes"], v["n"]),
               "per_category": {cat: {**c, "success_rate_ci": wilson(c["successes"], c["n"])}
                                for cat, c in v["per_category"].items()}}
        for name, v in (phys.get("criteria") or {}).items()}
    out["physical"] = phys
    n_trials = rows[0]["n"] if rows else 0
    if report.get("best_choice_rate") is not None and n_trials:
        out["best_choice_rate_ci"] = wilson(round(report["best_choice_rate"] * n_trials),
                                            n_trials)
    else:
        out["best_choice_rate_ci"] = None
    out.setdefault("version", version_info())
    return out


def ablation_tables(report: dict[str, Any]) -> list[Table]:
    """The summary (beside the paper), the per-category table and the physical result."""
    rows = report["rows"]
    n = rows[0]["n"] if rows else 0
    cfg = report["config"]
    summary = Table(title=f"handover-grasp success, {n} trials ({cfg['grounder']} grounder, "
                          f"{cfg['grasps']} grasps)")
    for col in ("method", "", "successes", "ours (95% CI)", "ours, whole part (95% CI)",
                "paper"):
        summary.add_column(col, justify="left" if col in ("method", "") else "right")
    for row in rows:
        summary.add_row(row["method"], row["description"], f"{row['successes']}/{row['n']}",
                        _pct_ci(row["success_rate"], row.get("success_rate_ci")),
                        _pct_ci(row["success_rate_surface"],
                                row.get("success_rate_surface_ci")),
                        _pct(row["paper"]))
    per_cat = Table(title="per category (successes / trials)")
    per_cat.add_column("category")
    for row in rows:
        per_cat.add_column(row["method"], justify="right")
    categories = list(rows[0]["per_category"]) if rows else []
    for cat in categories:
        per_cat.add_row(cat, *(f"{r['per_category'][cat]['successes']}/"
                               f"{r['per_category'][cat]['n']}" for r in rows))
    tables = [summary, per_cat]
    phys = report["physical"]
    if phys["n"]:
        physical = Table(title="A3 carried out in pybullet (whole handover sessions)")
        for col in ("category", "handed over", "rate (95% CI)"):
            physical.add_column(col, justify="left" if col == "category" else "right")
        for cat, v in phys["per_category"].items():
            physical.add_row(cat, f"{v['successes']}/{v['n']}",
                             _pct_ci(v["success_rate"], v.get("success_rate_ci")))
        physical.add_row("all", f"{phys['successes']}/{phys['n']}",
                         _pct_ci(phys["success_rate"], phys.get("success_rate_ci")))
        tables.append(physical)
        criteria = phys.get("criteria") or {}
        if criteria:
            table = Table(title="the five criteria of the whole handovers")
            for col in ("category", *criteria):
                table.add_column(col, justify="left" if col == "category" else "right")
            first = next(iter(criteria.values()))
            for cat in first["per_category"]:
                table.add_row(cat, *(f"{v['per_category'][cat]['successes']}/"
                                     f"{v['per_category'][cat]['n']}"
                                     for v in criteria.values()))
            table.add_row("all", *(f"{v['successes']}/{v['n']}" for v in criteria.values()))
            tables.append(table)
    return tables


def ablation_markdown(report: dict[str, Any]) -> str:
    """The ablation's tables in Markdown (for docs and reports)."""
    rows, cfg = report["rows"], report["config"]
    n = rows[0]["n"] if rows else 0
    version = report.get("version") or {}
    made = (f"{version.get('version', '?')}" + (f", commit {version['commit']}"
                                                if version.get("commit") else ""))
    lines = [f"{n} trials, {cfg['grounder']} grounder, {cfg['grasps']} grasps, seed "
             f"{cfg['seed']}"
             + (f", objects from {cfg['objects_dir']}" if cfg.get("objects_dir") else ""), "",
             f"handover-executive {made}; the configuration: "
             f"`{json.dumps(cfg, sort_keys=True, default=str)}`. Intervals: Wilson 95 %.", "",
             "| method | | successes | ours (95% CI) | ours, whole part (95% CI) | paper |",
             "|---|---|---:|---:|---:|---:|"]
    for row in rows:
        lines.append(f"| {row['method']} | {row['description']} | {row['successes']}/{row['n']}"
                     f" | {_pct_ci(row['success_rate'], row.get('success_rate_ci'))} | "
                     f"{_pct_ci(row['success_rate_surface'], row.get('success_rate_surface_ci'))}"
                     f" | {_pct(row['paper'])} |")
    lines += ["", f"A perfect choice among the same candidates: "
                  f"{_pct_ci(report['best_choice_rate'], report.get('best_choice_rate_ci'))}; "
                  f"trials that failed before any choice: {report['failed_trials']}.", "",
              "| category | " + " | ".join(r["method"] for r in rows) + " |",
              "|---|" + "---:|" * len(rows)]
    for cat in (rows[0]["per_category"] if rows else {}):
        lines.append(f"| {cat} | " + " | ".join(
            f"{r['per_category'][cat]['successes']}/{r['per_category'][cat]['n']}"
            for r in rows) + " |")
    phys = report["physical"]
    if phys["n"]:
        outcomes = ", ".join(f"{k} {v}" for k, v in sorted(phys["outcomes"].items()))
        lines += ["", f"A3 carried out in pybullet: {phys['successes']}/{phys['n']} handed over "
                      f"({_pct_ci(phys['success_rate'], phys.get('success_rate_ci'))}; "
                      f"{outcomes}; dropped {phys['dropped']})."]
        criteria = phys.get("criteria") or {}
        if criteria:
            first = next(iter(criteria.values()))
            lines += ["", "The five criteria of the whole handovers (plan: grasp and carry "
                          "planned; reach: within 2 cm and 10 deg of the handover pose; "
                          "stability: kept from lift to release, under 1 cm of slip; "
                          "affordance: the paper's metric on the executed grasp; safe: speed "
                          "and separation kept, no contact with the person but the hand):", "",
                      "| category | " + " | ".join(criteria) + " |",
                      "|---|" + "---:|" * len(criteria)]
            for cat in first["per_category"]:
                lines.append(f"| {cat} | " + " | ".join(
                    f"{v['per_category'][cat]['successes']}/{v['per_category'][cat]['n']}"
                    for v in criteria.values()) + " |")
            lines.append("| **all** | " + " | ".join(
                f"{v['successes']}/{v['n']} "
                f"({_pct_ci(v['success_rate'], v.get('success_rate_ci'))})"
                for v in criteria.values()) + " |")
    return "\n".join(lines) + "\n"


@bench_app.command()
def ablation(
    trials: Annotated[int, typer.Option(min=1, max=1000, help="trials per category and "
                                                              "instance")] = 10,
    instances: Annotated[int, typer.Option(min=1, max=100, help="instances per category")] = 2,
    grounder: Annotated[str, typer.Option(help="oracle | geometric | vlm")] = "oracle",
    grasps: Annotated[str, typer.Option(help="sampler | cgn (Contact-GraspNet)")] = "sampler",
    objects: Annotated[Path | None, typer.Option(
        help="an external object set folder (URDF + JSON per object, see docs/benchmarks.md); "
             "default: the built-in library")] = None,
    categories: Annotated[str | None, typer.Option(
        help="comma-separated categories (default: all)")] = None,
    tree: Annotated[str | None, typer.Option(
        help="comma-separated tree switches to turn on for the tree's row and the physical "
             "sessions, e.g. lean_grasps,thin_part_grasps,approach_side_first,widen_ranking; "
             "no-<switch> turns one off (default: the configuration's own)")] = None,
    min_quality: Annotated[float | None, typer.Option(
        min=0.0, max=1.0, help="the tree's sampler quality floor (tree.min_grasp_quality) for "
                               "its row and the physical sessions (default: the "
                               "configuration's own)")] = None,
    physical: Annotated[int, typer.Option(
        min=0, help="trials per category and instance also carried out as whole A3 handover "
                    "sessions in pybullet (0: none)")] = 1,
    receivers: Annotated[str, typer.Option(
        help="fixed (the simulated person as configured) | random (each physical session's "
             "receiver drawn from its seed: height 1.50-1.95 m, standing or seated, where "
             "across the table; recorded per session)")] = "fixed",
    workers: Annotated[int | None, typer.Option(
        min=1, help="parallel worker processes (default: the number of cores)")] = None,
    seed: Annotated[int, typer.Option(min=0, max=2**31 - 1, help="base seed")] = 0,
    vlm_base_url: Annotated[str | None, typer.Option(
        envvar="HANDOVER_VLM_BASE_URL", help="OpenAI-compatible API root (grounder vlm)")
    ] = None,
    vlm_model: Annotated[str, typer.Option(envvar="HANDOVER_VLM_MODEL")] = "gpt-4o",
    json_path: Annotated[Path | None, typer.Option("--json", help="write the results here")
                         ] = None,
    report_path: Annotated[Path | None, typer.Option(
        "--report", help="write the tables as Markdown here")] = None,
    timeout: Annotated[float, typer.Option(min=10.0, help="wall-clock bound per trial or "
                                                          "session, s")] = 3600.0,
    backend: BackendOption = "local",
    ray_address: RayAddressOption = None,
    ray_memory: RayMemoryOption = 2048,
    max_retries: RetriesOption = 2,
    shared_dir: SharedDirOption = None,
    results: ResultsOption = None,
    resume: ResumeOption = None,
) -> None:
    """The paper's ablation (A1, A2, A3, B1, B2 and a LAN-grasp-style box) in simulation,
    scored with the paper's metric against the simulated person's true region. Every trial
    and session is appended to a results file as it ends (`bench report FILE` rebuilds the
    tables, `--resume FILE` continues the run)."""
    import os

    from pydantic import ValidationError

    from executive.bench.ablation import (
        AblationError,
        AblationOptions,
        check_resumable,
        config_json,
        plan,
        run_ablation,
    )
    from executive.cli import (
        _check_cgn,
        _check_out_dir,
        _check_out_path,
        _config_error,
    )
    from executive.config import VLMConfig
    from executive.runner import options as runner_options
    from executive.runner.progress import CampaignProgress
    from executive.runner.results import ResultsWriter
    from executive.sim.object_sets import ObjectSetError

    if grasps == "cgn":
        _check_cgn()
    _check_out_path(json_path, "--json")
    _check_out_path(report_path, "--report")
    _check_out_dir(shared_dir, "--shared-dir")
    runner_options.check_backend(backend, ray_address)
    vlm: dict[str, Any] = {}
    if vlm_base_url:
        vlm = {"base_url": vlm_base_url, "model": vlm_model}
        # the URL and the key are checked here, not by the first trial's client
        try:
            VLMConfig(**vlm).check_api_key()
        except ValidationError as exc:
            raise _config_error(exc) from None
        except ValueError as exc:
            raise typer.BadParameter(str(exc)) from None
    try:
        options = AblationOptions(
            trials=trials, instances=instances, grounder=grounder, grasps=grasps,
            objects_dir=objects, physical=min(physical, trials),
            categories=tuple(c.strip() for c in categories.split(",") if c.strip())
            if categories else None,
            workers=workers or os.cpu_count() or 1, seed=seed, vlm=vlm,
            tree=tuple(t.strip() for t in tree.split(",") if t.strip()) if tree else (),
            min_quality=min_quality, receivers=receivers)
        specs = plan(options)
    except (AblationError, ObjectSetError) as exc:
        raise typer.BadParameter(str(exc)) from None
    path, log = runner_options.results_path("ablation", results, resume, json_path)
    if log is not None:
        try:
            check_resumable(options, log.config)
        except AblationError as exc:
            raise typer.BadParameter(f"{resume}: {exc}", param_hint="--resume") from None
    total = len(specs) + sum(1 for s in specs if s.trial < options.physical)
    runner_backend = runner_options.build_backend(
        backend, workers=options.workers if backend == "local" else workers,
        episode_timeout=timeout, ray_address=ray_address, memory_mib=ray_memory,
        max_retries=max_retries)
    n_physical = total - len(specs)
    where = plural(options.workers, "worker") if backend == "local" else "on Ray"
    try:
        with ResultsWriter(path, "ablation", config_json(options),
                           resume=log is not None) as writer, \
                CampaignProgress(err, f"{plural(len(specs), 'trial')} + "
                                 f"{plural(n_physical, 'handover')}, {where}",
                                 total, len(log.keys()) if log is not None else 0) as bar:

            def done(kind: str, result: Any) -> None:
                name = f"{result.category} {result.instance} trial {result.trial}"
                if kind == "trial":
                    text = f"error: {result.error[:100]}" if result.error else (
                        f"{sum(result.success.values())}/{len(result.success)} methods pass")
                    colour = "yellow" if result.error else "green"
                else:
                    text = f"handover {result.outcome}: {result.reason[:90]}"
                    colour = "green" if result.success else "yellow"
                bar.result(f"[{colour}]{kind:8s}[/{colour}] {name}: {escape(text)}",
                           f"{kind:8s} {name}: {text}")

            try:
                report = run_ablation(options, on_done=done, backend=runner_backend,
                                      results=writer, resumed=log,
                                      record_dir=str(shared_dir.resolve()) if shared_dir
                                      else None)
            except KeyboardInterrupt:
                err.print(f"interrupted: the episodes that ended are in {path}; --resume {path} "
                          "continues the run", soft_wrap=True, highlight=False)
                raise typer.Exit(130) from None
    finally:
        runner_options.close_backend(runner_backend)
    err.print(f"results in {path} (handover bench report {path} rebuilds the tables)",
              soft_wrap=True, highlight=False)
    _show_ablation(report, json_path, report_path)


def _show_ablation(report: dict[str, Any], json_path: Path | None,
                   report_path: Path | None) -> None:
    """Print the ablation's tables and write --json and --report."""
    from executive.bench.ablation import paper_order_holds
    from executive.cli import json_default

    report = with_intervals(report)
    for table in ablation_tables(report):
        out.print(table)
    order = paper_order_holds(report)
    out.print("paper's ordering: " + ", ".join(
        f"{k} {'holds' if v else '[red]does not hold[/red]'}" for k, v in order.items()))
    out.print(f"a perfect choice among the same candidates: "
              f"{_pct_ci(report['best_choice_rate'], report.get('best_choice_rate_ci'))} "
              "(some candidate passes the metric)")
    if report["failed_trials"]:
        out.print(f"{plural(report['failed_trials'], 'trial')} failed before any choice "
                  "(counted as failures of every method); reasons in the JSON")
    if json_path is not None:
        json_path.write_text(json.dumps(report, indent=1, default=json_default))
    if report_path is not None:
        report_path.write_text(ablation_markdown(report))


@bench_app.command("report")
def bench_report(
    file: Annotated[Path, typer.Argument(help="a results file (handover bench ablation "
                                              "--results)")],
    json_path: Annotated[Path | None, typer.Option("--json", help="write the results here")
                         ] = None,
    report_path: Annotated[Path | None, typer.Option(
        "--report", help="write the tables as Markdown here")] = None,
) -> None:
    """Rebuild the ablation's tables from its results file, running nothing."""
    from executive.bench.ablation import (
        AblationError,
        options_from_config,
        results_from_log,
        summarise,
    )
    from executive.cli import _check_out_path
    from executive.runner.options import read_log
    from executive.runner.results import ResultsFileError

    _check_out_path(json_path, "--json")
    _check_out_path(report_path, "--report")
    log = read_log(file, "ablation")
    try:
        options = options_from_config(log.headers[-1].get("config") or {})
        trials, physical = results_from_log(log)
    except (AblationError, ResultsFileError) as exc:
        raise typer.BadParameter(str(exc), param_hint="FILE") from None
    if log.torn:
        err.print(f"[yellow]{escape(str(file))}[/yellow]: its last line was cut short (ignored)")
    _show_ablation(summarise(options, trials, physical, log.elapsed_s()), json_path,
                   report_path)


@bench_app.command()
def perf(
    json_path: Annotated[Path | None, typer.Option("--json", help="write the figures here")
                         ] = None,
    repeats: Annotated[int, typer.Option(min=3, max=1000, help="samples per figure")] = 20,
    quick: Annotated[bool, typer.Option(help="fewer samples and IK targets (a smoke run)")
                     ] = False,
) -> None:
    """Median and 95th percentile, on this machine, of each stage's time."""
    from executive.bench.perf import PerfOptions, perf_table, run_perf
    from executive.cli import _check_out_path, json_default

    _check_out_path(json_path, "--json")
    options = PerfOptions.quick() if quick else PerfOptions(repeats=repeats)
    with err.status("measuring", spinner="dots") as status:
        report = run_perf(options, progress=lambda name: status.update(f"measuring {name}"))
    out.print(perf_table(report))
    if json_path is not None:
        json_path.write_text(json.dumps(report, indent=1, default=json_default))
