"""``handover objects generate`` and the settling table of ``handover objects --check``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

GENERATE_HELP = (
    "Write N procedural objects (URDF + JSON, meshes in OUT/meshes/) as an object set.\n\n"
    "Families: spatula, knife, paddle, lid, mallet, cup, saucepan, magnifier, fork, key, "
    "shears, box, bottle, mug, double_ended. Object i is drawn from seed SEED + i alone and "
    "named <family>_<seed>; its family is the (filtered) list's entry seed % its length. The "
    "same seed gives byte-identical files.\n\n"
    "Seeds below 1000 are for tuning the generator; report figures on seeds 1000 and above.\n\n"
    "Needs trimesh (the cgn extra, or pip install 'trimesh>=4,<6')."
)


def generate(
    n: Annotated[int, typer.Option("--n", min=1, max=10_000, help="how many objects")],
    seed: Annotated[int, typer.Option(
        min=0, max=2**31 - 10_001,
        help="first seed (below 1000: tuning; 1000 and above: reporting)")],
    out_dir: Annotated[Path, typer.Option("--out", help="a new or empty folder to write")],
    families: Annotated[str | None, typer.Option(
        help="comma-separated families to draw from (default: all of them)")] = None,
) -> None:
    """Write procedural objects as an object set (help: GENERATE_HELP)."""
    from executive.sim.gen_families import FAMILIES, parse_families
    from executive.sim.gen_meshes import GeneratorError
    from executive.sim.generator import generate_set
    from executive.sim.object_sets import ObjectSetError, load_object_set

    out = Console()
    err = Console(stderr=True)
    try:
        chosen = parse_families(families)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--families") from None
    if out_dir.exists() and not out_dir.is_dir():
        raise typer.BadParameter(f"{out_dir} is not a folder", param_hint="--out")
    if out_dir.is_dir() and any(out_dir.iterdir()):
        raise typer.BadParameter(f"{out_dir} is not empty: give a new or empty folder",
                                 param_hint="--out")
    if seed < 1000:
        err.print(f"note: seeds below 1000 are for tuning the generator (first seed {seed})")

    def progress(obj: Any, i: int) -> None:
        out.print(f"[{i + 1}/{n}] {obj.name}: {escape(obj.description)}", highlight=False)

    try:
        generate_set(out_dir, n, seed, chosen, progress=progress)
    except (GeneratorError, ValueError, OSError) as exc:
        err.print(f"[red]{escape(str(exc))}[/red]")
        raise typer.Exit(1) from None
    try:
        found = load_object_set(out_dir)
    except ObjectSetError as exc:  # a generator bug: say so, do not hide it
        err.print(f"[red]the generated set does not load: {escape(str(exc))}[/red]")
        raise typer.Exit(1) from None
    counts = {f: len(found.instances(f)) for f in FAMILIES if found.instances(f)}
    out.print(f"{len(found.objects)} objects written to {out_dir} and loaded: "
              + ", ".join(f"{f} {k}" for f, k in counts.items()))


def print_settling(found: Any, out: Console, err: Console) -> bool:
    """Settle each object of ``found`` in pybullet, print a table of the tilt it rests at and
    the time it took (information), then each refusal; True when none was refused."""
    from executive.sim.object_sets import settle_objects

    results = settle_objects(found)
    table = Table(title="settled on a table (information, not a check)")
    for column in ("object", "category", "tilt (deg)", "settling time (s)"):
        table.add_column(column, justify="left" if column in ("object", "category")
                         else "right")
    categories = {o.name: o.category for o in found.objects}
    for r in results:
        if r.problem is None:
            table.add_row(r.name, categories[r.name], f"{r.tilt_deg:.1f}", f"{r.settle_s:.2f}")
        else:
            table.add_row(r.name, categories[r.name], "-", "refused")
    out.print(table)
    problems = [r.problem for r in results if r.problem is not None]
    for problem in problems:
        err.print(f"[red]{escape(problem)}[/red]")
    return not problems
