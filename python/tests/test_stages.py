"""The stage calls from Python against the CLI's verbs on the same inputs, and their trust
rules: a failed call leaves none of its outputs."""

import json

import pytest

import rigor

from conftest import SMALL_BLOCK, run_cli


def test_precision_equals_the_cli(block):
    sensor = rigor.Sensor.load(block / "sensor.toml")
    ours = rigor.precision(sensor, 1000.0, 20.0, heading=45.0)
    p = run_cli(
        "precision", "--sensor", block / "sensor.toml", "--agl", 1000, "--half-fov", 20,
        "--heading", 45, "--json",
    )
    assert p.returncode == 0, p.stderr
    cli = json.loads(p.stdout)
    assert ours == cli
    assert 0.01 < ours["up"]["max"] < 1.0
    with pytest.raises(rigor.InputError, match="lat must be within"):
        rigor.precision(sensor, 1000.0, 20.0, lat=91.0)


def test_stage_chain_equals_the_cli_verbs(block_copy, tmp_path):
    import shutil

    ref = tmp_path / "ref"
    shutil.copytree(block_copy, ref)
    for verb in ["planes", "adjust"]:
        p = run_cli(verb, "--project", ref / "project.toml")
        assert p.returncode == 0, p.stderr
    project = rigor.Project.load(block_copy / "project.toml")
    planes = rigor.extract_planes(project)
    assert planes["tie_planes"] >= 2 and planes["points"] > 200_000
    adjustment = rigor.adjust(project)
    out, want = block_copy / "out", ref / "out"
    assert (out / "planes.json").read_bytes() == (want / "planes.json").read_bytes()
    cli = json.loads((want / "adjustment.json").read_text())
    assert adjustment["parameters"] == cli["parameters"]
    assert adjustment["strips"] == cli["strips"]
    for name in ["L01.laz", "L02.laz", "L03.laz"]:
        assert (out / "adjusted" / name).read_bytes() == (want / "adjusted" / name).read_bytes()


def test_a_failed_call_leaves_none_of_its_outputs(block_copy):
    project = rigor.Project.load(block_copy / "project.toml")
    out = block_copy / "out"
    with pytest.raises(rigor.InputError, match='unknown parameter "boresight_q"'):
        rigor.adjust(project, estimate=["boresight_q"])
    assert not out.exists(), "refused before any work"
    # Bad control planes fail after the strips were georeferenced: those go too.
    (block_copy / "control_planes.csv").write_text("this is not a control plane file\n")
    with pytest.raises(rigor.InputError, match="control_planes.csv"):
        rigor.extract_planes(project)
    assert not out.exists() or not any(out.iterdir())


def test_pre_analysis_predicts_sigma(tmp_path):
    cfg = tmp_path / "sim.toml"
    cfg.write_text(SMALL_BLOCK)
    out = tmp_path / "planned"
    doc = rigor.pre_analysis(cfg, output=out, estimate=["scan_angle_offset", "boresight_z"])
    names = [p["parameter"] for p in doc["parameters"]]
    assert names == ["scan_angle_offset_deg", "boresight_z_deg"]
    for p in doc["parameters"]:
        assert 0 < p["predicted_sigma"] < p["prior_sigma"]
    assert json.loads((out / "pre_analysis.json").read_text()) == doc


def test_ctrl_c_stops_a_long_call_and_leaves_none_of_its_outputs(tmp_path):
    # A block large enough that georeferencing its strips takes seconds (the demo preset).
    import signal
    import subprocess
    import sys
    import time

    sim = tmp_path / "sim"
    p = run_cli("simulate", "--preset", "demo", "-o", sim)
    assert p.returncode == 0, p.stderr
    child = subprocess.Popen(
        [sys.executable, "-c", (
            "import sys, rigor\n"
            "seen = []\n"
            "def progress(task, done, total):\n"
            "    if not seen:\n"
            "        seen.append(1); print('started', flush=True)\n"
            "rigor.extract_planes(rigor.Project.load(sys.argv[1]), progress=progress)\n"
            "print('finished', flush=True)\n"
        ), str(sim / "project.toml")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    assert child.stdout.readline().strip() == "started"
    time.sleep(0.3)
    sent = time.monotonic()
    child.send_signal(signal.SIGINT)
    out, err = child.communicate(timeout=60)
    took = time.monotonic() - sent
    assert "finished" not in out, "the call ran to its end: the test tested nothing"
    assert child.returncode != 0 and "KeyboardInterrupt" in err, err
    assert took < 2.0, f"{took:.2f} s from Ctrl-C to the end"
    leftovers = sorted(str(p.relative_to(sim)) for p in (sim / "out").rglob("*")) if (sim / "out").exists() else []
    assert leftovers == [], leftovers
