"""rigor on many machines: a block's units of work as Dask tasks.

:func:`process_block` submits the block's plan (:func:`rigor.plan`, the same units
``rigor run-unit`` runs from a job array) to any ``dask.distributed.Client``. Each unit is one
task; a wave's units run in parallel, each wave after the one before. Tasks carry only the
unit (a small dict naming the project file) and what it did: point clouds, patches and
corrections stay on the storage all workers share, and each unit writes its files
atomically and gives the same files when run again, so a task whose worker died is run again
without changing the result. The outputs are exactly the CLI's, in the project's output
folder.

The adjustment's iterations run on the workers too: the ``adjust`` unit (the driver, itself
a task) writes the tie planes with their points as partitions of about ``partition_points``
plane points each (``[adjust]`` in the project file), and each worker keeps its partitions
in memory across the iterations. Per iteration only the state, the update and each
partition's share of the reduced normal equations travel, merged pairwise in a fixed tree
over the partitions in order, so the result is the same for any number of workers. A
partition lost with its worker is rebuilt on another from its file by replaying the requests
that changed it.

Example::

    from dask.distributed import Client, LocalCluster
    import rigor.distributed

    with LocalCluster(n_workers=4, threads_per_worker=1) as cluster, Client(cluster) as client:
        done = rigor.distributed.process_block("block/project.toml", client)
    done["adjust"]["sigma0"]

On a cluster: one worker per node with one thread (rigor uses every core of the node
itself), e.g. ``dask-jobqueue``'s ``SLURMCluster(cores=1, processes=1, job_cpu=32)``.
"""

import os
import threading
import time
import uuid
from pathlib import Path

from . import _rigor

# On each worker: the adjustment partitions it holds, by (run, index), with when each was
# last used. A run whose driver died never says "forget", so partitions unused for
# _IDLE_S are dropped; one still needed is rebuilt by replay, so dropping is always safe.
_PARTITIONS = {}
_LOCK = threading.Lock()
_IDLE_S = 900.0


def _run(unit, retries=2):
    """One unit, on a worker; the adjustment with its partitions on all workers."""
    if unit["unit"] != "adjust":
        return _rigor.run_unit(unit)
    from distributed import worker_client

    # worker_client: this task waits for the partitions' tasks without holding a thread.
    with worker_client() as client:
        partitions = _DaskPartitions(client, retries)
        try:
            return _rigor.run_unit(unit, partitions=partitions)
        finally:
            partitions.close()


def _partition_task(run, index, path, history, request):
    """A request to partition ``index``: from this worker's memory, else loaded and brought
    to where the driver's other requests left it."""
    key = (run, index)
    now = time.monotonic()
    with _LOCK:
        for k in [k for k, (_, used) in _PARTITIONS.items() if now - used > _IDLE_S]:
            del _PARTITIONS[k]
        part = _PARTITIONS.get(key, (None, now))[0]
    if part is None or part.applied != len(history):
        part = _rigor.Partition.load(path)
        part.replay(history)
    reply = part.handle(request)
    with _LOCK:
        _PARTITIONS[key] = (part, time.monotonic())
    return reply


def _merge(a, b):
    return _rigor.merge_replies(a, b)


def _forget(run):
    with _LOCK:
        for key in [k for k in _PARTITIONS if k[0] == run]:
            del _PARTITIONS[key]


class _DaskPartitions:
    """The adjustment's partitions on a client's workers (what ``_rigor.run_unit`` asks)."""

    def __init__(self, client, retries):
        self.client = client
        self.retries = retries
        self.run = uuid.uuid4().hex
        self.files = []
        self.home = []
        self.history = []
        self.calls = 0

    def _workers(self):
        """Every worker's address (older clients list at most 5 unless asked for all)."""
        try:
            info = self.client.scheduler_info(n_workers=-1)
        except TypeError:
            info = self.client.scheduler_info()
        return sorted(info["workers"])

    def start(self, files):
        self.files = list(files)
        workers = self._workers()
        self.home = [workers[k % len(workers)] for k in range(len(self.files))]

    def _homes(self):
        """Each partition's worker; one whose worker left moves to one still there."""
        alive = self._workers()
        for k, w in enumerate(self.home):
            if alive and w not in alive:
                self.home[k] = alive[k % len(alive)]
        return self.home

    def request(self, request):
        call = self.calls
        self.calls += 1
        tag = f"rigor-partition-{self.run}-{call}"
        history = list(self.history)
        level = [
            self.client.submit(
                _partition_task, self.run, k, path, history, request,
                key=f"{tag}-{k}", workers=[home], allow_other_workers=True,
                retries=self.retries, pure=False,
            )
            for k, (path, home) in enumerate(zip(self.files, self._homes()))
        ]
        # The fixed tree: (0, 1), (2, 3), ... level by level, an odd last one going up.
        depth = 0
        while len(level) > 1:
            merged = [
                self.client.submit(
                    _merge, level[i], level[i + 1], key=f"{tag}-merge-{depth}-{i // 2}",
                    retries=self.retries, pure=False,
                )
                for i in range(0, len(level) - 1, 2)
            ]
            if len(level) % 2:
                merged.append(level[-1])
            level = merged
            depth += 1
        reply = level[0].result()
        if _rigor.request_changes_state(request):
            self.history.append(request)
        return reply

    def close(self):
        try:
            self.client.run(_forget, self.run)
        except Exception:  # a worker that left holds nothing to forget
            pass


def process_block(project_path, client, *, retries=2):
    """Runs the whole block (georeferencing, planes, adjustment, adjusted strips,
    verification, report) on ``client``'s workers.

    Args:
        project_path: the project file; workers must see it, and its files, at this path.
        client: a ``dask.distributed.Client``.
        retries: how often a unit that raised is run again (a worker that died has its
            units run again by the scheduler in any case).

    Returns:
        dict: each unit's name to what it did (files written, counts, seconds).
    """
    path = Path(os.path.abspath(project_path))
    project = _rigor.Project.load(path)
    # A key per block and unit: the same block submitted twice shares nothing stale.
    tag = f"rigor-{os.getpid()}-{id(project):x}"
    done = {}
    for wave in _rigor.plan(project):
        futures = [
            client.submit(
                _run, unit, retries, key=f"{tag}-{_unit_name(unit)}", retries=retries,
                pure=False,
            )
            for unit in wave
        ]
        # A wave starts when the one before has finished.
        for result in client.gather(futures):
            done[result["unit"]] = result
    return done


def _unit_name(unit):
    """A task key part unique within the plan: the unit's name and its numbers (set, strip)."""
    numbers = [str(unit[k]) for k in sorted(unit) if k not in ("unit", "project")]
    return "-".join([unit["unit"].replace("_", "-"), *numbers])
