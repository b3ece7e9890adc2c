"""rigor on many machines: a block's units of work as Dask tasks.

:func:`process_block` submits the block's plan (:func:`rigor.plan`, the same units
``rigor run-unit`` runs from a job array) to any ``dask.distributed.Client``. Each unit is one
task; a wave's units run in parallel, each wave after the one before. Tasks carry only the
unit (a small dict naming the project file) and what it did: point clouds, patches and
corrections stay on the storage all workers share, and each unit writes its files
atomically and gives the same files when run again, so a task whose worker died is run again
without changing the result. The outputs are exactly the CLI's, in the project's output
folder.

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
from pathlib import Path

from . import _rigor


def _run(unit):
    """One unit, on a worker."""
    return _rigor.run_unit(unit)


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
            client.submit(_run, unit, key=f"{tag}-{_unit_name(unit)}", retries=retries, pure=False)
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
