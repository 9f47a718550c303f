"""The ``handover`` command line.

One module over 500 lines: the top-level commands (run, prompt, objects, tree, replay,
serve) with their typer options, which are most of it; each command checks its input before
anything starts. The sub-apps live beside it: `executive/bench/cli.py`,
`executive/faults/cli.py` and `executive/generate_cli.py`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, get_args

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from executive.config import PersonBehaviour

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Robot-to-human handover executive.")
err = Console(stderr=True)
out = Console()
#: The simulated person's behaviours, as the configuration defines them (README, --help and
#: the error message all list these).
PERSON_BEHAVIOURS: tuple[str, ...] = get_args(PersonBehaviour)


def _show_version(value: bool) -> None:
    if value:
        from executive.version import version_line

        out.print(version_line(), highlight=False, markup=False)
        raise typer.Exit(0)


@app.callback()
def _main(version: Annotated[bool, typer.Option(
        "--version", callback=_show_version, is_eager=True,
        help="print the version (and the git commit of a checkout) and exit")] = False) -> None:
    """Robot-to-human handover executive."""


def _validation_message(exc: Exception) -> str:
    from pydantic import ValidationError

    if isinstance(exc, ValidationError):
        return "; ".join(f"{'.'.join(map(str, e['loc'])) or 'config'}: "
                         f"{e['msg'].removeprefix('Value error, ')}" for e in exc.errors())
    return str(exc)


def _config_error(exc: Exception) -> typer.BadParameter:
    """A configuration's validation error as a usage error, naming the option where one
    field maps to one."""
    from pydantic import ValidationError

    option = None
    if isinstance(exc, ValidationError) and exc.errors():
        loc = exc.errors()[0]["loc"]
        option = {"base_url": "--vlm-base-url", "api_key_env": "--vlm-key-env",
                  "model": "--vlm-model"}.get(str(loc[-1]) if loc else "")
    return typer.BadParameter(_validation_message(exc), param_hint=option)


def _check_scene(object: str, instance: int, objects_dir: Path | None = None) -> None:
    if objects_dir is not None:
        from executive.sim.object_sets import ObjectSetError

        try:
            _load_objects(objects_dir).get(object, instance)
        except ObjectSetError as exc:
            raise typer.BadParameter(str(exc), param_hint="--object") from None
        return
    from executive.sim.object_library import CATEGORIES, instances_of

    if object not in CATEGORIES:
        raise typer.BadParameter(
            f"unknown object {object!r}; known: {', '.join(CATEGORIES)}", param_hint="--object")
    if instance >= instances_of(object):
        raise typer.BadParameter(
            f"{object} has {instances_of(object)} instances (0..{instances_of(object) - 1})",
            param_hint="--instance")


def _check_choice(value: str, known: tuple[str, ...], what: str, hint: str) -> None:
    if value not in known:
        raise typer.BadParameter(f"unknown {what} {value!r}; known: {', '.join(known)}",
                                 param_hint=hint)


def _check_cgn() -> None:
    """Fail before any simulation when Contact-GraspNet's packages are missing."""
    import importlib.util

    from perception.contact_graspnet import INSTALL_HINT

    missing = [m for m in ("torch", "torch_geometric", "cgn_pytorch")
               if importlib.util.find_spec(m) is None]
    if missing:
        raise typer.BadParameter(f"--grasps cgn needs {', '.join(missing)}: {INSTALL_HINT}",
                                 param_hint="--grasps")


def json_default(value: Any) -> Any:
    """``json.dumps``'s ``default``: paths as text, numpy values as Python numbers and lists,
    so a result never fails to be written after the run it reports."""
    import numpy as np

    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"Object of type {type(value).__name__} is not JSON serializable")


def _writable_folder(folder: Path) -> bool:
    """Whether a file can be made in ``folder``: tried, since os.access says yes to root on
    /proc and read-only mounts."""
    import tempfile

    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".handover-check-"):
            pass
    except OSError:
        return False
    return True


def _check_out_path(path: Path | None, hint: str) -> None:
    """Refuse, before anything runs, an output file that could not be written afterwards: its
    folder missing or not writable, or the path a folder or an unwritable file."""
    if path is None:
        return
    path = path.expanduser()
    if path.is_dir():
        raise typer.BadParameter(f"{path} is a folder", param_hint=hint)
    parent = path.resolve().parent
    if parent.exists() and not parent.is_dir():
        raise typer.BadParameter(f"{parent} is not a folder", param_hint=hint)
    if not parent.is_dir():
        raise typer.BadParameter(f"folder {parent} does not exist", param_hint=hint)
    if path.exists():
        try:  # append mode: opens for writing without touching the content
            with path.open("ab"):
                pass
        except OSError as exc:
            raise typer.BadParameter(f"cannot write {path}: {exc.strerror or exc}",
                                     param_hint=hint) from None
    elif not _writable_folder(parent):
        raise typer.BadParameter(f"cannot write files in {parent}", param_hint=hint)


def _check_out_dir(path: Path | None, hint: str) -> None:
    """Refuse, before anything runs, an output folder that could not be made or written: a
    file in its place or on its way, or a folder that takes no files."""
    if path is None:
        return
    path = path.expanduser()
    if path.exists() and not path.is_dir():
        raise typer.BadParameter(f"{path} is not a folder", param_hint=hint)
    existing = path.absolute()
    while not existing.exists():  # the folder and its missing parents are made later
        existing = existing.parent
    if not existing.is_dir():
        raise typer.BadParameter(f"{existing} is not a folder: cannot make {path}",
                                 param_hint=hint)
    if not _writable_folder(existing):
        raise typer.BadParameter(f"cannot write files in {existing}", param_hint=hint)


@app.command()
def run(
    object: Annotated[str, typer.Option("--object", help="object category, see `objects`")],
    seed: Annotated[int, typer.Option(min=0, max=2**31 - 1, help="scene seed")] = 0,
    instance: Annotated[int, typer.Option(min=0, help="which instance of the category")] = 0,
    gui: Annotated[bool, typer.Option(help="open the pybullet window")] = False,
    json_path: Annotated[Path | None, typer.Option("--json", help="write the result here")] = None,
    person: Annotated[str, typer.Option(help="the simulated person: " + " | ".join(
        PERSON_BEHAVIOURS))] = "cooperative",
    pull_force: Annotated[float, typer.Option(min=0.0, max=80.0, help="person's pull, N")] = 12.0,
    grounder: Annotated[str, typer.Option(
        help="oracle | vlm | geometric | auto (the VLM when one is configured, else geometric)")
    ] = "auto",
    vlm_base_url: Annotated[str | None, typer.Option(
        envvar="HANDOVER_VLM_BASE_URL",
        help="OpenAI-compatible API root, e.g. http://127.0.0.1:8000/v1")] = None,
    vlm_model: Annotated[str, typer.Option(
        envvar="HANDOVER_VLM_MODEL", help="the VLM's model name, as its API knows it")
    ] = "gpt-4o",
    vlm_key_env: Annotated[str, typer.Option(
        help="environment variable holding the VLM's API key")] = "HANDOVER_VLM_API_KEY",
    vlm_timeout: Annotated[float, typer.Option(min=0.1, max=300.0,
                                               help="per VLM question, s")] = 20.0,
    vlm_attempts: Annotated[int, typer.Option(min=1, max=10,
                                              help="VLM questions before the fallback")] = 3,
    grid: Annotated[int, typer.Option(min=2, max=10, help="visual prompt cells per side")] = 5,
    second_look: Annotated[bool, typer.Option(
        help="look again from further back at an object the first view cuts at the image "
             "border (docs/benchmarks.md)")] = False,
    grasps: Annotated[str, typer.Option(
        help="grasp candidates: sampler (antipodal, default) | cgn (Contact-GraspNet)")
    ] = "sampler",
    selection: Annotated[str, typer.Option(
        help="grasp choice: A3 (the paper's method) | A2 (person's region only) | "
             "A1 (no regions) | B1 (random robot-region grasp)")] = "A3",
    record: Annotated[Path | None, typer.Option(
        help="keep the session's files (session.json, transitions.jsonl, tree.json, "
             "recording.rrd, prompt.png) in this folder")] = None,
    viewer: Annotated[bool, typer.Option(
        help="also stream the recording to a Rerun viewer it starts (needs --record and a "
             "display)")] = False,
    faults_file: Annotated[Path | None, typer.Option(
        "--faults", help="inject the faults this YAML or JSON file declares (see "
                         "`handover faults --list`)")] = None,
    objects_dir: Annotated[Path | None, typer.Option(
        "--objects", help="take the object from this external object set folder (URDF + "
                          "JSON per object, see docs/benchmarks.md)")] = None,
    platform: Annotated[str, typer.Option(
        help="sim (pybullet) | gen3 (the real arm: see docs/hardware.md)")] = "sim",
    robot_ip: Annotated[str, typer.Option(help="gen3: the arm's address")] = "192.168.1.10",
    robot_user: Annotated[str, typer.Option(
        help="gen3: the arm's user name; its password is read from $HANDOVER_GEN3_PASSWORD "
             "(default: the factory admin)")] = "admin",
    camera_calibration: Annotated[Path | None, typer.Option(
        help="gen3: YAML/JSON file with T_endeffector_camera of the wrist RealSense")] = None,
    camera_serial: Annotated[str | None, typer.Option(
        help="gen3: serial number of the RealSense (default: the first found)")] = None,
    pose_model: Annotated[Path | None, typer.Option(
        help="gen3: person-pose model, a MediaPipe PoseLandmarker .task or a MoveNet .onnx")
    ] = None,
    detector_model: Annotated[Path | None, typer.Option(
        help="gen3: local OWL-ViT/OWLv2 folder (default: a lone object on the table)")] = None,
    segmenter_model: Annotated[Path | None, typer.Option(
        help="gen3: local SAM folder, with --detector-model")] = None,
    speed_scale: Annotated[float, typer.Option(
        min=0.05, max=1.0, help="gen3: fraction of the planned speed the arm plays")] = 0.3,
    table_top: Annotated[float, typer.Option(
        min=-1.0, max=1.0, help="gen3: z of the table surface in the arm's base frame, m")
    ] = 0.0,
    strict: Annotated[bool, typer.Option(
        help="exit 1 on any safety finding (a speed, separation or contact violation, or a "
             "protective stop), even when the person took the object")] = False,
) -> None:
    """Run one handover session: in simulation (default) or on a real Gen3."""
    hardware = None
    _check_choice(platform, ("sim", "gen3"), "platform", "--platform")
    if platform == "gen3":
        hardware = _hardware_config(
            robot_ip=robot_ip, robot_user=robot_user, camera_calibration=camera_calibration,
            camera_serial=camera_serial, pose_model=pose_model, detector_model=detector_model,
            segmenter_model=segmenter_model, speed_scale=speed_scale, table_top=table_top,
            sim_only={"--faults": faults_file, "--objects": objects_dir,
                      "--gui": gui or None, "--viewer": viewer or None})
    else:
        _check_scene(object, instance, objects_dir)
    fault_specs: list[Any] = []
    if faults_file is not None:
        from executive.faults.spec import FaultFileError, load_faults

        try:
            fault_specs = load_faults(faults_file)
        except FaultFileError as exc:
            raise typer.BadParameter(str(exc), param_hint="--faults") from None
    _check_out_path(json_path, "--json")
    _check_out_dir(record, "--record")
    if viewer and record is None:
        raise typer.BadParameter("--viewer streams the recording: give --record DIR too",
                                 param_hint="--viewer")
    from pydantic import ValidationError

    from executive.config import (
        GraspBackend,
        GrounderName,
        PersonConfig,
        SelectionMode,
        SessionConfig,
        SimConfig,
        TreeConfig,
        VLMConfig,
    )

    _check_choice(grounder, get_args(GrounderName), "grounder", "--grounder")
    if grounder == "vlm" and not vlm_base_url:
        raise typer.BadParameter("--grounder vlm needs --vlm-base-url (or HANDOVER_VLM_BASE_URL)",
                                 param_hint="--grounder")
    _check_choice(grasps, get_args(GraspBackend), "grasp back end", "--grasps")
    if grasps == "cgn":
        _check_cgn()
    _check_choice(selection, get_args(SelectionMode), "selection", "--selection")
    _check_choice(person, PERSON_BEHAVIOURS, "person behaviour", "--person")
    try:
        cfg = SessionConfig(
            object=object, instance=instance, seed=seed,
            grounder=grounder,  # type: ignore[arg-type]
            grasps=grasps,  # type: ignore[arg-type]
            selection=selection,  # type: ignore[arg-type]
            vlm=VLMConfig(base_url=vlm_base_url or None, model=vlm_model,
                          api_key_env=vlm_key_env, timeout=vlm_timeout, attempts=vlm_attempts),
            sim=SimConfig(gui=gui, person=PersonConfig(behaviour=person,  # type: ignore[arg-type]
                                                       pull_force=pull_force),
                          objects_dir=objects_dir),
            tree=TreeConfig(grid=grid, second_look=second_look),
        )
    except ValidationError as exc:
        raise _config_error(exc) from None
    if cfg.vlm.configured:
        try:
            cfg.vlm.check_api_key()
        except ValueError as exc:
            raise typer.BadParameter(str(exc), param_hint="--vlm-key-env") from None
    from executive.run_summary import LeafClock

    leaf_clock = LeafClock()
    with err.status("starting the simulated cell", spinner="dots") as status:
        def progress(session: Any) -> None:
            leaf_clock.after_tick(session)
            step, message = session.current_step()
            if step:
                status.update(f"[bold]{step}[/bold] {escape(message[:70])} "
                              f"(t = {session.platform.now():.1f} s)")

        if hardware is not None:
            result = _run_gen3(cfg, hardware, record, progress)
        else:
            result = _run_simulated(cfg, record, progress, viewer, fault_specs, leaf_clock)
    title = f"handover: {object} on the Gen3 at {robot_ip}" if hardware is not None else \
        f"handover: {object} (instance {instance}, seed {seed})"
    _report_run(result, cfg, title, leaf_clock, record=record, json_path=json_path,
                strict=strict, on_hardware=hardware is not None)


def _report_run(result: Any, cfg: Any, title: str, leaf_clock: Any, record: Path | None,
                json_path: Path | None, strict: bool, on_hardware: bool) -> None:
    """Print the run's summary, write its JSON, and exit: 0 when the person took the object
    (and, with ``strict``, nothing unsafe was found), else 1."""
    findings = _print_summary(result, title, leaf_clock)
    for fault in result.faults:
        when = "never fired" if fault.fired_at_s is None else \
            f"fired at {fault.fired_at_s:.2f} s"
        err.print(f"  fault {fault.kind} ({fault.when}): {when}, acted "
                  f"{_plural(fault.occurrences, 'time')}", highlight=False, markup=False)
    if record is not None:
        err.print(f"session files in {record}")
    if json_path is not None:
        json_path.write_text(json.dumps({"request": cfg.shown(),
                                         **result.to_json()}, indent=2, default=json_default))
    clock = "platform time" if on_hardware else "simulated"
    line = f"{result.outcome}: {result.reason} ({result.sim_time:.1f} s {clock}, " \
           f"{result.wall_time:.1f} s wall)"
    if strict and findings:
        err.print(line)
        err.print(f"--strict: {_plural(findings, 'safety finding')} (violations and "
                  "protective stops, listed above)", highlight=False, markup=False)
        raise typer.Exit(1)
    if result.outcome == "success":
        out.print(line)
        raise typer.Exit(0)
    err.print(line)
    raise typer.Exit(1)


def _plural(n: int, word: str) -> str:
    from executive.wording import plural

    return plural(n, word)


def _run_simulated(cfg: Any, record: Path | None, progress: Any, viewer: bool,
                   fault_specs: list[Any], leaf_clock: Any) -> Any:
    """`executive.sim.session.run_simulated`, with the leaf clock on the tree before its first
    tick."""
    from executive.session import run_recorded
    from executive.sim.session import simulated_session

    if fault_specs:
        from executive.faults.episode import configure

        cfg = configure(cfg, fault_specs)
    return run_recorded(
        cfg, lambda recorder: leaf_clock.attach(simulated_session(cfg, recorder, fault_specs)),
        record, progress, viewer)


def _print_summary(result: Any, title: str, leaf_clock: Any) -> int:
    """Every leaf that ran, the regions' cells, grounding and safety; returns the number of
    safety findings."""
    from rich import box

    from executive.run_summary import leaf_rows, region_cells, safety_report
    from trees.handover import STEPS

    # no inner borders: the detail keeps some room at 80 columns
    table = Table(title=title, box=box.SIMPLE_HEAD, pad_edge=False)
    table.add_column("leaf", no_wrap=True)
    table.add_column("ended", no_wrap=True)
    table.add_column("runs", justify="right", no_wrap=True)
    for name in ("start", "sim", "wall"):  # units under the name: narrow columns
        table.add_column(escape(f"{name}\n[s]"), justify="right", no_wrap=True)
    table.add_column("detail", overflow="fold", min_width=16)
    cells = region_cells(result.grounding_attempts)
    rows = [] if result.tree is None else leaf_rows(result.tree, result.transitions,
                                                    leaf_clock.walls, STEPS)
    for row in rows:
        detail = row.message
        if row.name == "Ground regions" and cells:
            detail = cells
        table.add_row(("  " * row.depth) + row.name, row.status, str(row.runs),
                      "-" if row.start is None else f"{row.start:.2f}", f"{row.sim_s:.2f}",
                      "-" if row.wall_s is None else f"{row.wall_s:.2f}", escape(detail))
    err.print(table)
    err.print("  start, sim: simulated s (its first start, its time running); wall: real s",
              highlight=False, markup=False)
    for attempt in result.grounding_attempts:
        verdict = "ok" if attempt.ok else attempt.reason
        err.print(f"  grounder {attempt.grounder} #{attempt.attempt} "
                  f"({attempt.wall_s:.2f} s): {verdict}", highlight=False, markup=False)
    lines, findings = safety_report(result)
    for text in lines:
        err.print(text, highlight=False, markup=False)
    if result.delivery and result.delivery.retargets:
        err.print(f"  followed the hand: {_plural(result.delivery.retargets, 're-target')}, "
                  f"up to {result.delivery.peak_shift_m:.2f} m", highlight=False,
                  markup=False)
    return findings


def _hardware_config(sim_only: dict[str, Any], **given: Any) -> Any:
    """Check what a Gen3 session needs, in the order a user can fix it: the vendor package
    first (with its install steps), then the camera's, then the files; a usage error or exit 1
    with the reason, never a traceback."""
    import os

    from pydantic import ValidationError

    from executive.gen3.kortex import KortexUnavailableError, load_kortex
    from perception.realsense import RealSenseUnavailableError, load_pyrealsense2

    try:
        load_kortex()
    except KortexUnavailableError as exc:
        err.print(escape(str(exc)), highlight=False, soft_wrap=True)
        raise typer.Exit(1) from None
    try:
        load_pyrealsense2()
    except RealSenseUnavailableError as exc:
        err.print(escape(str(exc)), highlight=False, soft_wrap=True)
        raise typer.Exit(1) from None
    for option, value in sim_only.items():
        if value is not None:
            raise typer.BadParameter("runs in simulation only", param_hint=option)
    for option, key in (("--camera-calibration", "camera_calibration"),
                        ("--pose-model", "pose_model")):
        if given[key] is None:
            raise typer.BadParameter("is required with --platform gen3 (docs/hardware.md)",
                                     param_hint=option)
    from executive.gen3.config import Gen3Config
    from executive.gen3.session import HardwareConfig

    try:
        return HardwareConfig(
            robot=Gen3Config(robot_ip=given["robot_ip"], speed_scale=given["speed_scale"],
                             username=given["robot_user"],
                             password=os.environ.get("HANDOVER_GEN3_PASSWORD", "admin")),
            camera_calibration=given["camera_calibration"], camera_serial=given["camera_serial"],
            pose_model=given["pose_model"], detector_model=given["detector_model"],
            segmenter_model=given["segmenter_model"], table_top=given["table_top"])
    except ValidationError as exc:
        raise typer.BadParameter(_validation_message(exc)) from None


def _run_gen3(cfg: Any, hardware: Any, record: Path | None, progress: Any) -> Any:
    """One session on the real arm; a package, model or connection problem exits 1 with the
    reason."""
    from executive.gen3.session import run_gen3
    from executive.platform import PlatformError
    from perception.exceptions import PerceptionError

    try:
        return run_gen3(cfg, hardware, record, on_tick=progress)
    except (PlatformError, PerceptionError, OSError) as exc:
        err.print(f"the Gen3 session could not start: {escape(str(exc))}")
        raise typer.Exit(1) from None


@app.command()
def prompt(
    object: Annotated[str, typer.Option("--object", help="object category, see `objects`")],
    out_path: Annotated[Path, typer.Option("--out", help="PNG file to write")],
    seed: Annotated[int, typer.Option(min=0, max=2**31 - 1, help="scene seed")] = 0,
    instance: Annotated[int, typer.Option(min=0, help="which instance of the category")] = 0,
    grid: Annotated[int, typer.Option(min=2, max=10, help="cells per side")] = 5,
) -> None:
    """Write the visual prompt (numbered grid over the object) of a simulated scene."""
    _check_scene(object, instance)
    _check_out_path(out_path, "--out")
    if out_path.suffix.lower() != ".png":
        raise typer.BadParameter(f"{out_path} must end in .png", param_hint="--out")
    import cv2

    from executive.sim.snapshot import observe_scene
    from perception.visual_prompt import draw_visual_prompt

    obs = observe_scene(object, instance, seed)
    vp = draw_visual_prompt(obs.frame.rgb, obs.bbox, grid)
    if not cv2.imwrite(str(out_path), cv2.cvtColor(vp.image, cv2.COLOR_RGB2BGR)):
        err.print(f"could not write {out_path}")
        raise typer.Exit(1)
    out.print(f"{grid}x{grid} prompt over box {vp.bbox} written to {out_path}")


objects_app = typer.Typer(add_completion=False)


@objects_app.callback(invoke_without_command=True)
def objects(
    ctx: typer.Context,
    objects_dir: Annotated[Path | None, typer.Option(
        "--objects", help="list (and check) an external object set folder instead")] = None,
    check: Annotated[bool, typer.Option(
        help="with --objects: also load each object in pybullet and let it come to rest "
             "(prints each one's settled tilt and settling time)")] = False,
) -> None:
    """List the library's object categories, or an external set's objects; or `generate` one."""
    if ctx.invoked_subcommand is not None:
        return
    if objects_dir is None:
        from executive.sim.object_library import CATEGORIES, HUMAN_PART_OF, instances_of

        for name in CATEGORIES:
            out.print(f"{name:12s} {instances_of(name)} instances, a person holds the "
                      f"{HUMAN_PART_OF[name]}")
        return
    found = _load_objects(objects_dir)
    for category in found.categories:
        for i, obj in enumerate(found.instances(category)):
            out.print(f"{category:12s} instance {i}: {obj.name} ({obj.urdf.name}), a person "
                      f"holds {escape(obj.human_part)}"
                      + (f" - {escape(obj.description)}" if obj.description else ""))
    for warning in found.warnings:
        err.print(f"[yellow]warning[/yellow]: {escape(warning)}")
    if check:
        from executive.generate_cli import print_settling

        if not print_settling(found, out, err):
            raise typer.Exit(1)
        out.print(f"all {len(found.objects)} objects load and settle in pybullet")


def _load_objects(folder: Path) -> Any:
    """The validated object set in ``folder``, or a usage error naming what is wrong."""
    from executive.sim.object_sets import ObjectSetError, load_object_set

    try:
        return load_object_set(folder)
    except ObjectSetError as exc:
        raise typer.BadParameter(str(exc), param_hint="--objects") from None


@app.command()
def tree(
    format: Annotated[str, typer.Option(
        "--format", help="unicode | dot | svg | png | xml")] = "unicode",
    out_path: Annotated[Path | None, typer.Option(
        "--out", help="write it here instead of printing (svg and png need a file)")] = None,
    check: Annotated[Path | None, typer.Option(
        "--check", help="validate a tree file (BehaviorTree.CPP v4 XML) and exit")] = None,
    vlm: Annotated[bool, typer.Option(help="the tree as it is with a VLM configured")] = True,
    dot: Annotated[Path | None, typer.Option(
        help="also write the dot source here (same as --format dot --out)")] = None,
) -> None:
    """Show the handover tree, or check a tree file."""
    from executive.config import SessionConfig, VLMConfig
    from executive.tree_view import FORMATS, GraphvizMissingError, render_outline

    if check is not None:
        from trees.loader import TreeFileError, check_tree_text, read_tree_file

        # a file that cannot be read safely (a folder, too large, too deep) is a usage error;
        # what the checker finds in a readable one exits 1
        try:
            data = read_tree_file(check)
        except TreeFileError as exc:
            (issue,) = exc.issues
            raise typer.BadParameter(f"{check}:{issue.line}: {issue.message}" if issue.line
                                     else issue.message, param_hint="--check") from None
        issues = check_tree_text(data)
        for issue in issues:
            err.print(f"{check}:{issue.line}: {issue.message}", highlight=False, markup=False)
        if issues:
            raise typer.Exit(1)
        out.print(f"{check}: ok")
        raise typer.Exit(0)
    if format not in FORMATS:
        raise typer.BadParameter(f"unknown format {format!r}; known: {', '.join(FORMATS)}",
                                 param_hint="--format")
    if format in ("svg", "png") and out_path is None:
        raise typer.BadParameter(f"--format {format} needs --out FILE", param_hint="--out")
    _check_out_path(out_path, "--out")
    _check_out_path(dot, "--dot")
    # the URL only switches the VLM branch on; nothing is contacted
    config = SessionConfig(vlm=VLMConfig(base_url="http://127.0.0.1/v1" if vlm else None))
    # the shape from the file alone: building the tree would import every leaf's libraries
    from executive.tree_outline import outline_structure

    structure = outline_structure(config)
    try:
        if format == "xml":
            from trees.handover import create_tree, tree_to_xml

            rendered: str | bytes = tree_to_xml(create_tree(config))
        else:
            rendered = render_outline(structure, format)
    except GraphvizMissingError as exc:
        err.print(str(exc), highlight=False, markup=False)
        raise typer.Exit(1) from None
    if dot is not None:
        dot.write_text(str(render_outline(structure, "dot")))
        err.print(f"dot source written to {dot}")
    if out_path is None:
        out.print(str(rendered), highlight=False, markup=False, soft_wrap=True)
        return
    if isinstance(rendered, bytes):
        out_path.write_bytes(rendered)
    else:
        out_path.write_text(rendered)
    err.print(f"{format} written to {out_path}")


@app.command()
def replay(
    session: Annotated[Path, typer.Argument(help="a session folder (handover run --record)")],
    at: Annotated[float | None, typer.Option(
        "--at", help="show the tree as it was at this time, s; default: every change")] = None,
) -> None:
    """Replay a recorded session's tree in the terminal, transition by transition."""
    from executive.transitions import read_transitions
    from executive.tree_view import replay_at, replay_frames

    tree_file, log_file = session / "tree.json", session / "transitions.jsonl"
    for f in (tree_file, log_file):
        if not f.is_file():
            raise typer.BadParameter(f"{session} holds no {f.name}: not a session folder",
                                     param_hint="SESSION")
    from executive.safe_load import load_data
    from executive.tree_shape import TreeShape, TreeShapeError

    try:
        data = load_data(tree_file, fmt="json", what="session file")
        transitions = read_transitions(log_file)
        try:
            structure = TreeShape.from_json(data)
        except TreeShapeError as exc:
            raise ValueError(f"{tree_file}: {exc}") from None
    except ValueError as exc:  # ConfigFileError, and the log's own errors
        raise typer.BadParameter(str(exc), param_hint="SESSION") from None
    except OSError as exc:
        raise typer.BadParameter(f"cannot read {log_file}: {exc.strerror or exc}",
                                 param_hint="SESSION") from None
    except RecursionError:  # a transitions line nested thousands deep
        raise typer.BadParameter(f"{log_file}: a line is nested too deeply",
                                 param_hint="SESSION") from None
    if at is not None:
        out.print(replay_at(structure, transitions, at), highlight=False, markup=False,
                  soft_wrap=True)
        return
    for t, tick, text in replay_frames(structure, transitions):
        out.print(f"--- tick {tick}, t = {t:.2f} s", highlight=False, markup=False)
        out.print(text, highlight=False, markup=False, soft_wrap=True)


@app.command()
def serve(
    host: Annotated[str, typer.Option(
        help="address to listen on; anything but 127.0.0.1/localhost/::1 lets other machines "
             "reach the robot (the token still guards it)")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=1, max=65535, help="TCP port to listen on")] = 8765,
    token: Annotated[str | None, typer.Option(
        envvar="HANDOVER_SERVICE_TOKEN",
        help="the API token; default: a random one, printed at start")] = None,
    sessions: Annotated[Path | None, typer.Option(
        "--sessions", help="keep each session's folder here (<DIR>/<session id>)")] = None,
    pace: Annotated[float, typer.Option(
        min=0.0, help="simulated seconds per wall second (1 real time, 0 as fast as possible)")
    ] = 1.0,
    rerun_viewer: Annotated[bool, typer.Option(
        help="also serve Rerun's web viewer of the running session, shown in the page "
             "(its data on this machine's loopback only, without the token)")] = False,
    rerun_web_port: Annotated[int, typer.Option(
        min=1, max=65535, help="with --rerun-viewer: the viewer's TCP port")] = 9090,
    rerun_grpc_port: Annotated[int, typer.Option(
        min=1, max=65535, help="with --rerun-viewer: the recording stream's TCP port")] = 9876,
) -> None:
    """Serve the operator page and API: start handovers, watch the camera, the cell and the
    tree, STOP."""
    if sessions is not None:
        _check_out_dir(sessions, "--sessions")
        sessions.mkdir(parents=True, exist_ok=True)
    from executive.service import serve as run_service
    from executive.service_guard import check_token

    if token is not None:
        try:
            check_token(token)
        except ValueError as exc:
            raise typer.BadParameter(str(exc), param_hint="--token") from None

    try:
        run_service(host=host, port=port, token=token, sessions_dir=sessions, pace=pace,
                    echo=lambda line: out.print(line, highlight=False, markup=False,
                                                soft_wrap=True),
                    rerun_ports=(rerun_web_port, rerun_grpc_port) if rerun_viewer else None)
    except KeyboardInterrupt:
        pass


def _add_bench() -> None:
    from executive.bench.cli import bench_app

    app.add_typer(bench_app, name="bench")


def _add_objects() -> None:
    from executive.generate_cli import GENERATE_HELP, generate

    objects_app.command("generate", help=GENERATE_HELP)(generate)
    app.add_typer(objects_app, name="objects")


def _add_faults() -> None:
    from executive.faults.cli import faults_app

    app.add_typer(faults_app, name="faults")


_add_faults()
_add_bench()
_add_objects()

# last: ``python -m executive.cli`` runs the app only once every command is registered
if __name__ == "__main__":
    app()
