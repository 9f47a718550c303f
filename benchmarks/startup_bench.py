"""Start-up benchmark of the ``handover`` command line: each command as a whole process.

Run from the repository root: ``python benchmarks/startup_bench.py [--repeat 5] [--json F]``.
Each command runs ``--repeat`` times in a fresh interpreter (the ``handover`` script next to
this Python, as a user runs it); the table gives the median wall-clock time, the median CPU
time of the process (user + system: less sensitive to other load on the machine) and the
bound it must keep. Commands that do not simulate must answer within 1 s; ``run`` must start
simulating within 3 s: its figure is the time from starting the process to the session's
first tick (the process is ended there, by a wrapper that starts the CLI as the script does).

``replay`` reads ``--session DIR`` when given, else a small session folder made from the
tree's shape (a few hundred transitions).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

MARK = "HANDOVER-FIRST-TICK"
# starts the CLI as the console script does, and ends the process at the first tick
FIRST_TICK = f"""
import os, sys
import executive.session as session
def first_tick(self):
    sys.stderr.write("{MARK}\\n"); sys.stderr.flush(); os._exit(0)
session.Session.tick_once = first_tick
from executive.cli import app
sys.argv = ["handover", *sys.argv[1:]]
app()
"""


def _handover() -> list[str]:
    script = Path(sys.executable).with_name("handover")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "executive.cli"]


def _fake_session(folder: Path, ticks: int = 300) -> Path:
    """A session folder whose log walks the handover's steps: the tree's shape and a
    RUNNING, then SUCCESS, entry for every node."""
    from executive.tree_outline import outline_structure

    structure = outline_structure()
    (folder / "tree.json").write_text(json.dumps(structure.to_json()))
    lines, tick = [], 0
    for node in structure:
        for old, new in (("INVALID", "RUNNING"), ("RUNNING", "SUCCESS")):
            tick += max(1, ticks // (2 * len(structure)))
            lines.append(json.dumps({"tick": tick, "t": tick / 30.0, "path": node.path,
                                     "node": node.name, "type": node.type,
                                     "old": old, "new": new, "message": ""}))
    (folder / "transitions.jsonl").write_text("\n".join(lines) + "\n")
    return folder


def _time(argv: list[str], until: str | None = None) -> tuple[float, float, int]:
    """(wall s, CPU s, exit status) of one process; with ``until``, the wall time is taken
    when that line appears on its standard error."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    wall = None
    with subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                          env={**os.environ, "COLUMNS": "120"}) as proc:
        assert proc.stderr is not None
        for line in proc.stderr:
            if until is not None and wall is None and line.strip() == until:
                wall = time.perf_counter() - t0
        rc = proc.wait()
    if wall is None:
        wall = time.perf_counter() - t0
        if until is not None:
            rc = rc or 1  # the session never ticked
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, rc


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs per command (median)")
    parser.add_argument("--session", type=Path, help="a recorded session folder for replay")
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()
    cli = _handover()
    with tempfile.TemporaryDirectory() as tmp:
        session = args.session or _fake_session(Path(tmp))
        commands: list[tuple[str, list[str], float, str | None]] = [
            ("handover --help", [*cli, "--help"], 1.0, None),
            ("handover run --help", [*cli, "run", "--help"], 1.0, None),
            ("handover tree", [*cli, "tree"], 1.0, None),
            ("handover tree --format dot", [*cli, "tree", "--format", "dot"], 1.0, None),
            ("handover objects", [*cli, "objects"], 1.0, None),
            ("handover faults --list", [*cli, "faults", "--list"], 1.0, None),
            ("handover replay SESSION", [*cli, "replay", str(session)], 1.0, None),
            ("handover run (to the first tick)",
             [sys.executable, "-c", FIRST_TICK, "run", "--object", "mug", "--grounder",
              "oracle"], 3.0, MARK),
        ]
        rows: list[dict[str, Any]] = []
        for name, argv, bound, until in commands:
            runs = [_time(argv, until) for _ in range(args.repeat)]
            wall = statistics.median(r[0] for r in runs)
            cpu = statistics.median(r[1] for r in runs)
            failed = sum(1 for r in runs if r[2] != 0)
            rows.append({"command": name, "wall_s": round(wall, 3), "cpu_s": round(cpu, 3),
                         "bound_s": bound, "ok": wall <= bound and not failed,
                         "failed_runs": failed})
    load = os.getloadavg()
    width = max(len(r["command"]) for r in rows)
    print(f"{'command':{width}s}  {'wall s':>7s}  {'cpu s':>6s}  {'bound s':>7s}  verdict")
    for r in rows:
        verdict = "ok" if r["ok"] else ("FAILED" if r["failed_runs"] else "too slow")
        print(f"{r['command']:{width}s}  {r['wall_s']:7.2f}  {r['cpu_s']:6.2f}  "
              f"{r['bound_s']:7.1f}  {verdict}")
    print(f"median of {args.repeat} runs; {os.cpu_count()} cores, load average "
          f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    if args.json is not None:
        args.json.write_text(json.dumps({"repeat": args.repeat, "cores": os.cpu_count(),
                                         "load_average": load, "commands": rows}, indent=1))
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
