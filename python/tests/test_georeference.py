"""Georeferencing from numpy arrays against the CLI's LAS, read back with laspy (an
independent reader): the same points to the LAS unit, σ to float32 precision."""

import pickle
import threading
import time

import laspy
import numpy as np
import pytest

import rigor

from conftest import run_cli


def strip_inputs(block, name="L01"):
    traj = rigor.Trajectory.load(block / f"{name}.out", accuracy=block / f"{name}.smrmsg")
    sensor = rigor.Sensor.load(block / "sensor.toml")
    obs = rigor.read_observations(block / f"{name}.obs")
    return traj, sensor, obs


def georeference(traj, sensor, obs, **kw):
    return rigor.georeference(
        traj,
        sensor,
        obs["time"],
        obs["range"],
        obs["scan_angle"],
        intensity=obs["intensity"],
        return_number=obs["return_number"],
        number_of_returns=obs["number_of_returns"],
        **kw,
    )


@pytest.fixture(scope="module")
def cli_las(block, tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "L01.las"
    p = run_cli(
        "georef",
        "--trajectory", block / "L01.out",
        "--accuracy", block / "L01.smrmsg",
        "--observations", block / "L01.obs",
        "--sensor", block / "sensor.toml",
        "--crs", "utm:32N",
        "-o", out,
    )
    assert p.returncode == 0, p.stderr
    return laspy.read(out)


def test_points_equal_the_cli_las_to_its_unit_and_sigma_to_1e6(block, cli_las):
    traj, sensor, obs = strip_inputs(block)
    pts = georeference(traj, sensor, obs, crs="utm:32N")
    las = cli_las
    assert pts["crs"] == "utm:32N"
    assert len(pts["x"]) == len(las.x) > 90_000
    np.testing.assert_array_equal(pts["gps_time"], np.asarray(las.gps_time))
    unit = las.header.scales
    for k, axis in enumerate("xyz"):
        d = np.abs(pts[axis] - np.asarray(getattr(las, axis)))
        # Quantisation to the grid (half a unit) plus the block fits' 5 µm at most.
        assert d.max() <= unit[k] * 0.5 + 5e-6, (axis, d.max())
    for name in ["sigma_x", "sigma_y", "sigma_z", "total_thu", "total_tvu"]:
        ref = np.asarray(las[name], dtype=np.float64)
        assert ref.min() > 1e-3, name  # a real σ, not zeros on both sides
        rel = np.abs(pts[name] - ref) / ref
        assert rel.max() <= 1e-6, (name, rel.max())
    np.testing.assert_array_equal(pts["pulse"][:3], [0, 1, 2])


def test_a_trajectory_from_arrays_gives_the_same_points(block):
    traj, sensor, obs = strip_inputs(block)
    a = traj.to_arrays()
    bare = rigor.Trajectory.from_arrays(
        a["time"], a["lat"], a["lon"], a["height"], a["roll"], a["pitch"], a["heading"]
    )
    cut = slice(0, 20_000)
    first = {k: v[cut] for k, v in obs.items()}
    with_acc = georeference(traj, sensor, first, uncertainty=False)
    from_arrays = georeference(bare, sensor, first, uncertainty=False)
    # Degrees and back: the same poses to 1e-15 relative, points within 1 µm.
    for axis in "xyz":
        assert np.abs(with_acc[axis] - from_arrays[axis]).max() < 1e-6
    assert "sigma_x" not in from_arrays


def test_sensor_trajectory_and_project_pickle(block):
    traj, sensor, obs = strip_inputs(block)
    traj2 = pickle.loads(pickle.dumps(traj))
    sensor2 = pickle.loads(pickle.dumps(sensor))
    project = rigor.Project.load(block / "project.toml")
    project2 = pickle.loads(pickle.dumps(project))
    assert len(traj2) == len(traj) > 100
    assert sensor2.to_toml() == sensor.to_toml()
    assert project2.strips == project.strips == ["L01", "L02", "L03"]
    cut = {k: v[:5000] for k, v in obs.items()}
    a = georeference(traj, sensor, cut)
    b = georeference(traj2, sensor2, cut)
    for k in ["x", "y", "z", "sigma_x", "total_tvu"]:
        np.testing.assert_array_equal(a[k], b[k])
    with pytest.raises(rigor.InputError, match="cut or corrupt"):
        type(traj)._from_state(pickle.dumps(traj)[:-20])


def test_read_las_agrees_with_laspy(block, cli_las, tmp_path):
    traj, sensor, obs = strip_inputs(block)
    path = tmp_path / "L01.laz"
    p = run_cli(
        "georef", "--trajectory", block / "L01.out", "--accuracy", block / "L01.smrmsg",
        "--observations", block / "L01.obs", "--sensor", block / "sensor.toml",
        "--crs", "utm:32N", "-o", path,
    )
    assert p.returncode == 0, p.stderr
    ours = rigor.read_las(path)
    las = laspy.read(path)
    for axis in "xyz":
        np.testing.assert_array_equal(ours[axis], np.asarray(getattr(las, axis)))
    np.testing.assert_array_equal(ours["sigma_z"], np.asarray(las["sigma_z"]))
    np.testing.assert_array_equal(ours["intensity"], np.asarray(las.intensity))
    assert ours["crs"] == "utm:32N"
    # In chunks: the same points, in order, each chunk at most `size`.
    chunks = list(rigor.iter_las(path, size=30_000))
    assert len(chunks) == -(-len(las.x) // 30_000) >= 2
    assert all(len(c["x"]) <= 30_000 for c in chunks)
    for key in ["x", "y", "z", "gps_time", "sigma_z", "intensity", "classification"]:
        np.testing.assert_array_equal(np.concatenate([c[key] for c in chunks]), ours[key])
    assert {c["crs"] for c in chunks} == {"utm:32N"}
    with pytest.raises(rigor.InputError, match="size 0"):
        rigor.iter_las(path, size=0)
    with pytest.raises(rigor.InputError, match="nothing.laz"):
        rigor.iter_las(tmp_path / "nothing.laz")


def test_bad_inputs_raise_input_error_naming_the_array_or_record(block):
    traj, sensor, obs = strip_inputs(block)
    t, r, s = obs["time"], obs["range"], obs["scan_angle"]
    with pytest.raises(rigor.InputError, match="'range' holds 9 values"):
        rigor.georeference(traj, sensor, t[:10], r[:9], s[:10])
    with pytest.raises(rigor.InputError, match="outside the trajectory"):
        rigor.georeference(traj, sensor, t[:10] + 1e6, r[:10], s[:10])
    bad = r[:10].copy()
    bad[3] = -5.0
    with pytest.raises(rigor.InputError, match=r"record 4, field 'range'"):
        rigor.georeference(traj, sensor, t[:10], bad, s[:10])
    with pytest.raises(rigor.InputError, match="look like radians"):
        rigor.georeference(traj, sensor, t[:20_000], r[:20_000], np.radians(s[:20_000]))
    with pytest.raises(rigor.InputError, match="expected integers"):
        rigor.georeference(traj, sensor, t[:10], r[:10], s[:10], intensity=np.ones(10) * 0.5)
    with pytest.raises(rigor.InputError, match="expected 0 to 255"):
        rigor.georeference(traj, sensor, t[:10], r[:10], s[:10], return_number=np.full(10, 300))
    with pytest.raises(rigor.InputError, match="no_such.out"):
        rigor.Trajectory.load(block / "no_such.out")
    with pytest.raises(rigor.InputError, match="crs"):
        rigor.georeference(traj, sensor, t[:10], r[:10], s[:10], crs="EPSG:999999")


def test_the_gil_is_released_while_georeferencing(block):
    traj, sensor, obs = strip_inputs(block)
    stamps = []
    done = threading.Event()

    def count():
        while not done.is_set():
            stamps.append(time.perf_counter())

    worker = threading.Thread(target=count)
    worker.start()
    try:
        start = time.perf_counter()
        georeference(traj, sensor, obs, uncertainty=True)
        end = time.perf_counter()
    finally:
        done.set()
        worker.join()
    # Python hands the GIL over every 5 ms; a call that held it would leave the middle of
    # the interval without a tick. Released, the counter runs all along.
    margin = 0.2 * (end - start)
    inside = [t for t in stamps if start + margin < t < end - margin]
    assert end - start > 0.02, end - start
    assert len(inside) > 1000, len(inside)


def test_georef_from_files_writes_the_cli_file(block, tmp_path):
    ours = tmp_path / "ours.laz"
    cli = tmp_path / "cli.laz"
    args = dict(trajectory=block / "L02.out", sensor=block / "sensor.toml",
                accuracy=block / "L02.smrmsg", crs="utm:32N", strip_id=2)
    done = rigor.georef(block / "L02.obs", ours, **args)
    assert done["points"] > 90_000 and done["crs"] == "utm:32N"
    p = run_cli(
        "georef", "--observations", block / "L02.obs", "--trajectory", block / "L02.out",
        "--sensor", block / "sensor.toml", "--accuracy", block / "L02.smrmsg",
        "--crs", "utm:32N", "--strip-id", 2, "-o", cli,
    )
    assert p.returncode == 0, p.stderr
    assert ours.read_bytes() == cli.read_bytes()
    with pytest.raises(rigor.InputError, match="must end in .las or .laz"):
        rigor.georef(block / "L02.obs", tmp_path / "x.txt", **args)
    odd = tmp_path / "obs.laz"  # observations under a point cloud's name
    odd.write_bytes((block / "L02.obs").read_bytes())
    with pytest.raises(rigor.InputError, match="--observations"):
        rigor.georef(odd, odd, **args)
    assert odd.read_bytes() == (block / "L02.obs").read_bytes(), "an input is never overwritten"


def test_progress_reaches_python_and_a_failing_callback_does_not_stop_the_work(block, tmp_path):
    calls = []
    done = rigor.georef(
        block / "L01.obs", tmp_path / "a.las", trajectory=block / "L01.out",
        sensor=block / "sensor.toml", crs="utm:32N",
        progress=lambda task, n, total: calls.append((task, n, total)),
    )
    assert len(calls) >= 2, calls
    assert all(t == "georef" for t, _, _ in calls)
    counts = [n for _, n, _ in calls]
    assert counts == sorted(counts) and counts[-1] == calls[-1][2] == done["pulses"]

    def broken(task, n, total):
        raise RuntimeError("a broken progress callback")

    again = rigor.georef(
        block / "L01.obs", tmp_path / "b.las", trajectory=block / "L01.out",
        sensor=block / "sensor.toml", crs="utm:32N", progress=broken,
    )
    assert again["points"] == done["points"]


def test_trajectory_arrays_are_checked_like_a_file(block):
    a = rigor.Trajectory.load(block / "L01.out").to_arrays()
    cols = [a[k] for k in ["time", "lat", "lon", "height", "roll", "pitch", "heading"]]
    bad = [c.copy() for c in cols]
    bad[1][3] = np.nan
    with pytest.raises(rigor.InputError, match=r"record 4, field 'latitude': NaN is not a finite"):
        rigor.Trajectory.from_arrays(*bad)
    bad = [c.copy() for c in cols]
    bad[0] = bad[0][::-1].copy()
    with pytest.raises(rigor.InputError, match=r"record 2, field 'time'.*strictly increasing"):
        rigor.Trajectory.from_arrays(*bad)
    with pytest.raises(rigor.InputError, match="needs at least 2"):
        rigor.Trajectory.from_arrays(*[c[:1] for c in cols])
    bad = [c.copy() for c in cols]
    bad[1] = np.full_like(bad[1], 95.0)
    with pytest.raises(rigor.InputError, match=r"field 'latitude'.*outside ±90°"):
        rigor.Trajectory.from_arrays(*bad)
    # Degrees given as radians: a latitude of 47 rad.
    with pytest.raises(rigor.InputError, match=r"record 1, field 'latitude'.*angle units"):
        rigor.Trajectory.from_arrays(*cols, degrees=False)
    # Radians of a plausible latitude but degrees of attitude read as radians: the
    # plausibility checks refuse the roll when the trajectory is used.
    mixed = [c.copy() for c in cols]
    mixed[1], mixed[2] = np.radians(mixed[1]), np.radians(mixed[2])
    rad = rigor.Trajectory.from_arrays(*mixed, degrees=False)
    traj, sensor, obs = strip_inputs(block)
    with pytest.raises(rigor.InputError, match="field 'roll'|field 'pitch'|field 'heading'"):
        georeference(rad, sensor, {k: v[:1000] for k, v in obs.items()})


def test_chunks_of_a_file_give_the_whole_file_and_the_same_points(block):
    traj, sensor, obs = strip_inputs(block)
    chunks = list(rigor.iter_observations(block / "L01.obs", size=30_000))
    assert [len(c["time"]) for c in chunks] == [30_000, 30_000, 30_000, len(obs["time"]) - 90_000]
    for k, v in obs.items():
        np.testing.assert_array_equal(np.concatenate([c[k] for c in chunks]), v)
    parts = [georeference(traj, sensor, c) for c in chunks]
    whole = georeference(traj, sensor, obs)
    for axis in "xyz":
        # Other chunk boundaries, other local projection fits: within 5 µm.
        d = np.abs(np.concatenate([p[axis] for p in parts]) - whole[axis])
        assert d.max() < 5e-6, d.max()
    with pytest.raises(rigor.InputError, match="records per chunk"):
        rigor.iter_observations(block / "L01.obs", size=0)
