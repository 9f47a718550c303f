"""``handover bench``: the paper's ablation and the performance figures."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

bench_app = typer.Typer(add_completion=False, no_args_is_help=True,
                        help="Benchmarks: the paper's ablation tables and timing figures.")
err = Console(stderr=True)
out = Console()


def _pct(rate: float | None) -> str:
    return "-" if rate is None else f"{100.0 * rate:.1f}%"


def ablation_tables(report: dict[str, Any]) -> list[Table]:
    """The summary (beside the paper), the per-category table and the physical result."""
    rows = report["rows"]
    n = rows[0]["n"] if rows else 0
    cfg = report["config"]
    summary = Table(title=f"handover-grasp success, {n} trials ({cfg['grounder']} grounder, "
                          f"{cfg['grasps']} grasps)")
    for col in ("method", "", "successes", "ours", "ours, whole part", "paper"):
        summary.add_column(col, justify="left" if col in ("method", "") else "right")
    for row in rows:
        summary.add_row(row["method"], row["description"], f"{row['successes']}/{row['n']}",
                        _pct(row["success_rate"]), _pct(row["success_rate_surface"]),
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
        for col in ("category", "handed over", "rate"):
            physical.add_column(col, justify="left" if col == "category" else "right")
        for cat, v in phys["per_category"].items():
            physical.add_row(cat, f"{v['successes']}/{v['n']}", _pct(v["success_rate"]))
        physical.add_row("all", f"{phys['successes']}/{phys['n']}", _pct(phys["success_rate"]))
        tables.append(physical)
    return tables


def ablation_markdown(report: dict[str, Any]) -> str:
    """The ablation's tables in Markdown (for docs and reports)."""
    rows, cfg = report["rows"], report["config"]
    n = rows[0]["n"] if rows else 0
    lines = [f"{n} trials, {cfg['grounder']} grounder, {cfg['grasps']} grasps, seed "
             f"{cfg['seed']}"
             + (f", objects from {cfg['objects_dir']}" if cfg.get("objects_dir") else ""), "",
             "| method | | successes | ours | ours, whole part | paper |",
             "|---|---|---:|---:|---:|---:|"]
    for row in rows:
        lines.append(f"| {row['method']} | {row['description']} | {row['successes']}/{row['n']}"
                     f" | {_pct(row['success_rate'])} | {_pct(row['success_rate_surface'])} | "
                     f"{_pct(row['paper'])} |")
    lines += ["", f"A perfect choice among the same candidates: "
                  f"{_pct(report['best_choice_rate'])}; trials that failed before any choice: "
                  f"{report['failed_trials']}.", "",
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
                      f"({_pct(phys['success_rate'])}; {outcomes}; dropped {phys['dropped']})."]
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
    physical: Annotated[int, typer.Option(
        min=0, help="trials per category and instance also carried out as whole A3 handover "
                    "sessions in pybullet (0: none)")] = 1,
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
) -> None:
    """The paper's ablation (A1, A2, A3, B1, B2 and a LAN-grasp-style box) in simulation,
    scored with the paper's metric against the simulated person's true region."""
    import os

    from pydantic import ValidationError
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from executive.bench.ablation import (
        AblationError,
        AblationOptions,
        paper_order_holds,
        plan,
        run_ablation,
    )
    from executive.cli import _check_cgn, _check_out_path, _config_error, json_default
    from executive.config import VLMConfig
    from executive.sim.object_sets import ObjectSetError

    if grasps == "cgn":
        _check_cgn()
    _check_out_path(json_path, "--json")
    _check_out_path(report_path, "--report")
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
            workers=workers or os.cpu_count() or 1, seed=seed, vlm=vlm)
        specs = plan(options)
    except (AblationError, ObjectSetError) as exc:
        raise typer.BadParameter(str(exc)) from None
    total = len(specs)
    n_physical = sum(1 for s in specs if s.trial < options.physical)
    with Progress("[progress.description]{task.description}", BarColumn(),
                  MofNCompleteColumn(), TimeElapsedColumn(), console=err) as bar:
        task = bar.add_task(f"{total} trials + {n_physical} handovers, {options.workers} "
                            "workers", total=total + n_physical)

        def done(kind: str, result: Any) -> None:
            if kind == "trial" and result.error:
                bar.console.print(f"[yellow]{result.category} {result.instance} trial "
                                  f"{result.trial}[/yellow]: {result.error[:100]}")
            bar.advance(task)

        report = run_ablation(options, on_done=done)
    for table in ablation_tables(report):
        out.print(table)
    order = paper_order_holds(report)
    out.print("paper's ordering: " + ", ".join(
        f"{k} {'holds' if v else '[red]does not hold[/red]'}" for k, v in order.items()))
    out.print(f"a perfect choice among the same candidates: "
              f"{_pct(report['best_choice_rate'])} (some candidate passes the metric)")
    if report["failed_trials"]:
        out.print(f"{report['failed_trials']} trial(s) failed before any choice (counted as "
                  "failures of every method); reasons in the JSON")
    if json_path is not None:
        json_path.write_text(json.dumps(report, indent=1, default=json_default))
    if report_path is not None:
        report_path.write_text(ablation_markdown(report))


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
