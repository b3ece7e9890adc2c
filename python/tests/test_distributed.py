"""rigor.distributed on a LocalCluster against the CLI on the same block: the same
adjustment.json values (within 1e-6 σ), byte-identical adjusted strips and tie planes,
with 1, 2 and 4 workers, and with a worker killed mid-block."""

import json
import os
import shutil
import signal
import threading
import time

import pytest

distributed = pytest.importorskip("distributed")
from dask.distributed import Client, LocalCluster  # noqa: E402

import rigor  # noqa: E402
import rigor.distributed  # noqa: E402

from conftest import run_cli  # noqa: E402


@pytest.fixture(scope="module")
def cli_reference(block, tmp_path_factory):
    """The block processed by the CLI verbs, one after the other."""
    ref = tmp_path_factory.mktemp("cli") / "sim"
    shutil.copytree(block, ref)
    for verb in ["planes", "adjust", "verify", "report"]:
        p = run_cli(verb, "--project", ref / "project.toml")
        assert p.returncode == 0, (verb, p.stderr)
    return ref / "out"


def cluster(n):
    return LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        host="127.0.0.1",
        dashboard_address=None,
        processes=True,
    )


def assert_same_outputs(out, ref):
    a = json.loads((out / "adjustment.json").read_text())
    b = json.loads((ref / "adjustment.json").read_text())
    assert a["parameters"].keys() == b["parameters"].keys() and a["parameters"]
    for k, v in b["parameters"].items():
        assert abs(a["parameters"][k]["value"] - v["value"]) <= 1e-6 * v["sigma"], k
        assert abs(a["parameters"][k]["sigma"] - v["sigma"]) <= 1e-6 * v["sigma"], k
    compared = 0
    for s, params in b["strips"].items():
        for k, v in params.items():
            if isinstance(v, dict) and "value" in v and v.get("sigma"):
                got = a["strips"][s][k]
                assert abs(got["value"] - v["value"]) <= 1e-6 * v["sigma"], (s, k)
                compared += 1
    assert compared >= 2, "the strips' corrections were compared"
    assert a["sigma0"] == pytest.approx(b["sigma0"], rel=1e-12)
    assert (out / "planes.json").read_bytes() == (ref / "planes.json").read_bytes()
    strips = sorted(p.name for p in (ref / "adjusted").iterdir())
    assert strips == ["L01.laz", "L02.laz", "L03.laz"]
    for name in strips:
        assert (out / "adjusted" / name).read_bytes() == (ref / "adjusted" / name).read_bytes()
    assert (out / "sensor.adjusted.toml").read_text() == (ref / "sensor.adjusted.toml").read_text()
    v = json.loads((out / "verification.json").read_text())
    w = json.loads((ref / "verification.json").read_text())
    assert v.keys() == w.keys()
    assert (out / "report.html").is_file()
    assert not (out / ".units").exists(), "the intermediate results are removed"


@pytest.mark.parametrize("workers", [1, 2, 4])
def test_process_block_equals_the_cli(block_copy, cli_reference, workers):
    with cluster(workers) as c, Client(c) as client:
        done = rigor.distributed.process_block(block_copy / "project.toml", client)
    assert done["adjust"]["converged"] is True
    assert set(done) >= {"georef-0", "planes-match", "adjusted-strip-2", "verify", "report"}
    assert partitions(done) >= 2, "the iterations ran on several partitions"
    assert_same_outputs(block_copy / "out", cli_reference)


def partitions(done):
    """How many partitions the adjust unit said it sent to the workers."""
    lines = [m for m in done["adjust"]["messages"] if "partitions of about" in m]
    assert len(lines) == 1, done["adjust"]["messages"]
    return int(lines[0].split()[0])


def doomed(keys, target):
    """Whether a worker processing ``keys`` is the one to kill."""
    keys = list(map(str, keys))
    if target == "driver":
        # The adjustment's driver or a verification unit.
        return any(("-adjust" in k or "-verify" in k) for k in keys)
    # A worker that holds partitions mid-iterations (the 4th request on) but not the driver.
    mid = any(k.startswith("rigor-partition-") and int(k.split("-")[3]) >= 3 for k in keys)
    return mid and not any("-adjust" in k for k in keys)


@pytest.mark.parametrize("target", ["driver", "partitions"])
def test_a_killed_worker_changes_nothing(block_copy, cli_reference, target):
    with cluster(2) as c, Client(c) as client:
        pids = client.run(os.getpid)
        killed = []

        def kill_one():
            # The first worker seen running what `target` names dies.
            deadline = time.time() + 120
            while time.time() < deadline and not killed:
                for addr, keys in client.processing().items():
                    if doomed(keys, target):
                        os.kill(pids[addr], signal.SIGKILL)
                        killed.append(addr)
                        return
                time.sleep(0.002)

        watcher = threading.Thread(target=kill_one)
        watcher.start()
        done = rigor.distributed.process_block(block_copy / "project.toml", client)
        watcher.join()
    assert killed, "no worker was killed: the test did not test anything"
    assert done["verify"]["written"]
    assert_same_outputs(block_copy / "out", cli_reference)


def test_run_unit_refuses_a_bad_unit(block):
    with pytest.raises(rigor.InputError, match="not a unit of work"):
        rigor.run_unit({"unit": "georef", "project": str(block / "project.toml"), "strp": 0})
    with pytest.raises(rigor.InputError, match="has 3 strips"):
        rigor.run_unit({"unit": "georef", "project": str(block / "project.toml"), "strip": 7})


def test_every_unit_of_a_plan_has_its_own_task_key(block):
    # Dask runs one task per key: two units with one key would silently run once.
    waves = rigor.plan(rigor.Project.load(block / "project.toml"))
    units = [u for wave in waves for u in wave]
    keys = {rigor.distributed._unit_name(u) for u in units}
    assert len(keys) == len(units) == 3 + 1 + 1 + 2 + 1 + 1 + 3 + 6 + 1 + 1 + 1


def test_partitions_rebuilt_by_replay_on_every_request_change_nothing(block_copy, cli_reference, monkeypatch):
    # Every cached partition counts as idle at once: each request loads its partition from
    # the file again and replays the history first. The adjustment must not change a bit.
    from rigor import _rigor

    monkeypatch.setattr(rigor.distributed, "_IDLE_S", -1.0)
    p = run_cli("planes", "--project", block_copy / "project.toml")
    assert p.returncode == 0, p.stderr

    class InProcess:
        def __init__(self):
            self.files, self.history, self.loads = [], [], 0

        def start(self, files):
            self.files = list(files)

        def request(self, req):
            replies = []
            for k, f in enumerate(self.files):
                before = rigor.distributed._PARTITIONS.get(("replay", k))
                replies.append(rigor.distributed._partition_task("replay", k, f, list(self.history), req))
                self.loads += before is None or rigor.distributed._PARTITIONS[("replay", k)][0] is not before[0]
            while len(replies) > 1:
                merged = [_rigor.merge_replies(replies[i], replies[i + 1]) for i in range(0, len(replies) - 1, 2)]
                replies = merged + ([replies[-1]] if len(replies) % 2 else [])
            if _rigor.request_changes_state(req):
                self.history.append(req)
            return replies[0]

    parts = InProcess()
    done = _rigor.run_unit({"unit": "adjust", "project": str(block_copy / "project.toml")}, partitions=parts)
    assert len(parts.files) >= 2
    assert parts.loads >= 3 * len(parts.files) * done["iterations"], "every request rebuilt its partition"
    a = json.loads((block_copy / "out" / "adjustment.json").read_text())
    b = json.loads((cli_reference / "adjustment.json").read_text())
    assert a["parameters"] == b["parameters"]
    assert a["strips"] == b["strips"]
    assert a["sigma0"] == b["sigma0"]
