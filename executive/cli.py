"""The ``handover`` command line."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Robot-to-human handover executive.")
err = Console(stderr=True)
out = Console()


def _check_out_path(path: Path | None, hint: str) -> None:
    if path is None:
        return
    parent = path.expanduser().resolve().parent
    if not parent.is_dir():
        raise typer.BadParameter(f"folder {parent} does not exist", param_hint=hint)
    if path.exists() and path.is_dir():
        raise typer.BadParameter(f"{path} is a folder", param_hint=hint)


@app.command()
def run(
    object: Annotated[str, typer.Option("--object", help="object category, see `objects`")],
    seed: Annotated[int, typer.Option(min=0, max=2**31 - 1, help="scene seed")] = 0,
    instance: Annotated[int, typer.Option(min=0, help="which instance of the category")] = 0,
    gui: Annotated[bool, typer.Option(help="open the pybullet window")] = False,
    json_path: Annotated[Path | None, typer.Option("--json", help="write the result here")] = None,
    person: Annotated[str, typer.Option(help="cooperative | never_pull | walk_away | absent")
                      ] = "cooperative",
    pull_force: Annotated[float, typer.Option(min=0.0, max=80.0, help="person's pull, N")] = 12.0,
) -> None:
    """Run one simulated handover session."""
    from executive.sim.objects import CATEGORIES, instances_of

    if object not in CATEGORIES:
        raise typer.BadParameter(
            f"unknown object {object!r}; known: {', '.join(CATEGORIES)}", param_hint="--object")
    if instance >= instances_of(object):
        raise typer.BadParameter(
            f"{object} has {instances_of(object)} instances (0..{instances_of(object) - 1})",
            param_hint="--instance")
    _check_out_path(json_path, "--json")
    from typing import get_args

    from pydantic import ValidationError

    from executive.config import PersonBehaviour, PersonConfig, SessionConfig, SimConfig

    if person not in get_args(PersonBehaviour):
        raise typer.BadParameter(
            f"unknown person behaviour {person!r}; known: {', '.join(get_args(PersonBehaviour))}",
            param_hint="--person")
    from executive.session import run_simulated

    try:
        cfg = SessionConfig(
            object=object, instance=instance, seed=seed,
            sim=SimConfig(gui=gui, person=PersonConfig(behaviour=person,  # type: ignore[arg-type]
                                                       pull_force=pull_force)),
        )
    except ValidationError as exc:
        raise typer.BadParameter(str(exc).splitlines()[-1]) from None
    result = run_simulated(cfg)
    table = Table(title=f"handover: {object} (instance {instance}, seed {seed})")
    for col in ("step", "status", "duration [s]", "detail"):
        table.add_column(col)
    for name, rec in result.steps.items():
        d = rec.duration
        table.add_row(name, rec.status, "-" if d is None else f"{d:.2f}", rec.message)
    err.print(table)
    if json_path is not None:
        json_path.write_text(json.dumps({"request": cfg.model_dump(), **result.to_json()},
                                        indent=2))
    line = f"{result.outcome}: {result.reason} ({result.sim_time:.1f} s simulated, " \
           f"{result.wall_time:.1f} s wall)"
    if result.outcome == "success":
        out.print(line)
        raise typer.Exit(0)
    err.print(line)
    raise typer.Exit(1)


@app.command()
def objects() -> None:
    """List the object categories of the simulated library."""
    from executive.sim.objects import CATEGORIES, HUMAN_PART_OF, instances_of

    for name in CATEGORIES:
        out.print(f"{name:12s} {instances_of(name)} instances, a person holds the "
                  f"{HUMAN_PART_OF[name]}")


@app.command()
def tree(
    dot: Annotated[Path | None, typer.Option(help="write the tree's dot source here")] = None,
) -> None:
    """Print the handover tree."""
    import py_trees

    from trees.handover import create_tree

    root = create_tree()
    out.print(py_trees.display.unicode_tree(root), highlight=False)
    if dot is not None:
        _check_out_path(dot, "--dot")
        dot.write_text(py_trees.display.dot_tree(root).to_string())
        err.print(f"dot source written to {dot}")


if __name__ == "__main__":
    app()
