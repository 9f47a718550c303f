"""The CLI's bad-input handling: clear errors, no simulation started."""

import subprocess
import sys

import pytest


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "executive.cli", *args], capture_output=True,
                          text=True, timeout=120)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("run", "--object", "teapot"), "unknown object"),
        (("run", "--object", "mug", "--seed", "-1"), "seed"),
        (("run", "--object", "mug", "--instance", "99"), "instances"),
        (("run", "--object", "mug", "--json", "/no/such/folder/out.json"), "does not exist"),
        (("run", "--object", "mug", "--person", "ghost"), "person"),
        (("run", "--object", "mug", "--grounder", "crystal_ball"), "unknown grounder"),
        (("run", "--object", "mug", "--grounder", "vlm"), "--vlm-base-url"),
        (("run", "--object", "mug", "--vlm-timeout", "0"), "vlm-timeout"),
        (("run", "--object", "mug", "--vlm-key-env", "NOT A NAME",
          "--vlm-base-url", "http://127.0.0.1:9/v1"), "api_key_env"),
        (("run", "--object", "mug", "--grasps", "magic"), "unknown grasp back end"),
        (("run", "--object", "mug", "--selection", "C7"), "unknown selection"),
        (("prompt", "--object", "mug", "--out", "/no/such/folder/p.png"), "does not exist"),
        (("prompt", "--object", "mug", "--out", "p.jpg"), ".png"),
        (("prompt", "--object", "teapot", "--out", "p.png"), "unknown object"),
    ],
)
def test_bad_inputs_fail_clearly(args, message) -> None:
    proc = run_cli(*args)
    assert proc.returncode != 0
    assert message in (proc.stderr + proc.stdout)
    assert "Traceback" not in proc.stderr


def test_objects_lists_fifteen_categories() -> None:
    proc = run_cli("objects")
    assert proc.returncode == 0
    lines = [ln for ln in proc.stdout.splitlines() if "instances" in ln]
    assert len(lines) >= 15


def test_tree_prints_and_writes_dot(tmp_path) -> None:
    dot = tmp_path / "tree.dot"
    proc = run_cli("tree", "--dot", str(dot))
    assert proc.returncode == 0, proc.stderr
    for step in ("Perceive", "Ground regions", "Select grasp", "Plan grasp", "Track human",
                 "Compute handover pose", "Deliver", "Release on pull"):
        assert step in proc.stdout
    assert "digraph" in dot.read_text()


def test_prompt_writes_the_numbered_grid_image(tmp_path) -> None:
    import cv2
    import numpy as np

    png = tmp_path / "mug.png"
    proc = run_cli("prompt", "--object", "mug", "--seed", "1", "--grid", "4", "--out", str(png))
    assert proc.returncode == 0, proc.stderr
    image = cv2.imread(str(png))
    assert image is not None and image.shape == (480, 640, 3)
    # the grid's light lines are drawn: pure (255, 255, 0) RGB pixels are present
    assert np.any(np.all(image == (0, 255, 255), axis=2))  # BGR order on disk


def test_tree_formats(tmp_path) -> None:
    import shutil

    svg = tmp_path / "tree.svg"
    proc = run_cli("tree", "--format", "svg", "--out", str(svg))
    if shutil.which("dot") is None:
        assert proc.returncode != 0 and "graphviz" in proc.stderr.lower()
    else:
        assert proc.returncode == 0, proc.stderr
        assert "<svg" in svg.read_text()
    proc = run_cli("tree", "--format", "dot")
    assert proc.returncode == 0 and proc.stdout.lstrip().startswith("digraph")
    proc = run_cli("tree", "--format", "png")  # an image needs a file
    assert proc.returncode != 0 and "--out" in proc.stderr
    proc = run_cli("tree", "--format", "bogus")
    assert proc.returncode != 0 and "unknown format" in proc.stderr


def test_viewer_needs_a_recording() -> None:
    proc = run_cli("run", "--object", "mug", "--viewer")
    assert proc.returncode != 0 and "--record" in proc.stderr


def test_person_behaviours_agree_in_readme_help_and_error() -> None:
    import re
    from pathlib import Path
    from typing import get_args

    from executive.config import PersonBehaviour

    known = list(get_args(PersonBehaviour))
    assert {"pushes", "lifts"} <= set(known)
    readme = Path(__file__).resolve().parents[1].joinpath("README.md").read_text()
    listed = re.search(r"`--person\s+([a-z_|]+)`", readme)
    assert listed is not None and listed.group(1).split("|") == known
    env = {**__import__("os").environ, "COLUMNS": "400"}
    helped = subprocess.run([sys.executable, "-m", "executive.cli", "run", "--help"],
                            capture_output=True, text=True, timeout=120, env=env).stdout
    assert "the simulated person: " + " | ".join(known) in " ".join(helped.split())
    proc = subprocess.run([sys.executable, "-m", "executive.cli", "run", "--object", "mug",
                           "--person", "ghost"], capture_output=True, text=True, timeout=120,
                          env=env)
    assert "known: " + ", ".join(known) in " ".join((proc.stderr + proc.stdout).split())


def test_version_and_option_help() -> None:
    proc = run_cli("--version")
    assert proc.returncode == 0 and proc.stdout.startswith("handover-executive ")
    env = {**__import__("os").environ, "COLUMNS": "400"}
    helped = subprocess.run([sys.executable, "-m", "executive.cli", "run", "--help"],
                            capture_output=True, text=True, timeout=120, env=env).stdout
    assert "the VLM's model name" in helped and "--strict" in helped
    helped = subprocess.run([sys.executable, "-m", "executive.cli", "serve", "--help"],
                            capture_output=True, text=True, timeout=120, env=env).stdout
    assert "TCP port to listen on" in helped


@pytest.mark.integration
def test_run_lists_every_leaf_with_sim_and_wall_seconds() -> None:
    env = {**__import__("os").environ, "COLUMNS": "160"}
    proc = subprocess.run([sys.executable, "-m", "executive.cli", "run", "--object", "mug",
                           "--grounder", "oracle", "--strict"], capture_output=True, text=True,
                          timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    text = proc.stderr
    for leaf in ("Go to observe", "Perceive", "Make prompt", "Select grasp", "Plan grasp",
                 "Execute grasp", "Verify held", "Deliver", "Release on pull", "Retreat"):
        assert f" {leaf} " in text, leaf
    assert "[s]" in text and "wall" in text and "sim" in text
    assert "person's cells" in text
    assert "0 violations, 0 protective stops" in text
