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
