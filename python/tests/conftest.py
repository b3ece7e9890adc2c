"""Shared fixtures: a small simulated block and the rigor CLI to compare against."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

# A 500 m site, 2 strips and a cross strip of 300 m at 20 kHz: about 10 s to simulate.
SMALL_BLOCK = """[site]
size_m = [500.0, 500.0]
[scene]
buildings = 10
trees = 20
[flight]
strips = 2
cross_strips = 1
length_m = 300.0
[scanner]
pulse_rate_hz = 20000.0
"""


def rigor_bin():
    """The CLI built from this tree (RIGOR_BIN overrides)."""
    path = Path(os.environ.get("RIGOR_BIN", REPO / "target" / "release" / "rigor"))
    if not path.is_file():
        pytest.fail(f"{path}: build the CLI first (cargo build --release) or set RIGOR_BIN")
    return path


def run_cli(*args):
    """Runs the CLI; returns its completed process (stdout, stderr as text)."""
    return subprocess.run([str(rigor_bin()), *map(str, args)], capture_output=True, text=True)


@pytest.fixture(scope="session")
def block(tmp_path_factory):
    """A simulated block (made by the CLI, so the Python side is not its own oracle)."""
    root = tmp_path_factory.mktemp("block")
    cfg = root / "sim.toml"
    cfg.write_text(SMALL_BLOCK)
    sim = root / "sim"
    p = run_cli("simulate", "--config", cfg, "-o", sim)
    assert p.returncode == 0, p.stderr
    # Small partitions of the adjustment, so that a LocalCluster's workers share several
    # (the CLI reads the same project file, so both use them).
    project = sim / "project.toml"
    text = project.read_text()
    if "[adjust]" in text:
        text = text.replace("[adjust]", "[adjust]\npartition_points = 150", 1)
    else:
        text += "\n[adjust]\npartition_points = 150\n"
    project.write_text(text)
    return sim


@pytest.fixture
def block_copy(block, tmp_path):
    """A private copy of the block, for tests that write into it."""
    dst = tmp_path / "sim"
    shutil.copytree(block, dst)
    text = (dst / "project.toml").read_text()
    assert str(block) not in text, "the project file must use relative paths"
    return dst
