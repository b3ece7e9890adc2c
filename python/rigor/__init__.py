"""rigor: rigorous georeferencing of airborne laser scanning, with per-point uncertainty.

The Python face of the rigor crate. Every function calls the same library code as the
``rigor`` command line, with the GIL released; files it writes are committed together or
not at all (a failed call leaves none of its outputs). Bad input raises
:class:`rigor.InputError` (a ``ValueError``) naming the file, record and field.

Example::

    import rigor
    traj = rigor.Trajectory.load("L01.out", accuracy="L01.smrmsg")
    sensor = rigor.Sensor.load("sensor.toml")
    obs = rigor.read_observations("L01.obs")
    pts = rigor.georeference(traj, sensor, obs["time"], obs["range"], obs["scan_angle"])
    pts["x"], pts["sigma_z"], pts["crs"]

From files to a LAS/LAZ file, as ``rigor georef`` does::

    rigor.georef("L01.obs", "L01.laz", trajectory="L01.out", sensor="sensor.toml",
                 accuracy="L01.smrmsg", crs="EPSG:32632")

A whole block, stage by stage (what ``rigor demo`` does)::

    block = rigor.simulate("sim", preset="demo")
    project = rigor.Project.load(block["project"])
    for i in range(len(project.strips)):
        rigor.georef_strip(project, i)
    rigor.extract_planes(project)
    adjustment = rigor.adjust(project)     # adjustment.json as a dict
    verification = rigor.verify(project)

``rigor.distributed`` runs the same stages on a Dask cluster.
"""

import numpy as np

from . import _rigor
from ._rigor import (
    InputError,
    Project,
    Sensor,
    Trajectory,
    __version__,
    adjust,
    extract_planes,
    georef,
    georef_strip,
    iter_las,
    iter_observations,
    plan,
    pre_analysis,
    precision,
    read_las,
    read_observations,
    report,
    run_unit,
    simulate,
    verify,
)

__all__ = [
    "InputError",
    "Project",
    "Sensor",
    "Trajectory",
    "__version__",
    "adjust",
    "extract_planes",
    "georef",
    "georef_strip",
    "georeference",
    "iter_las",
    "iter_observations",
    "plan",
    "pre_analysis",
    "precision",
    "read_las",
    "read_observations",
    "report",
    "run_unit",
    "simulate",
    "verify",
]


def _column(a, dtype, name):
    if a is None:
        return None
    a = np.asarray(a)
    if a.ndim != 1:
        raise InputError(f"observation array '{name}' has {a.ndim} dimensions: expected one value per pulse")
    if dtype is not np.float64 and a.size and np.issubdtype(a.dtype, np.integer):
        info = np.iinfo(dtype)
        if a.min() < info.min or a.max() > info.max:
            raise InputError(
                f"observation array '{name}' holds values from {a.min()} to {a.max()}: "
                f"expected {info.min} to {info.max}"
            )
    elif dtype is not np.float64 and a.size and not np.issubdtype(a.dtype, np.integer):
        raise InputError(f"observation array '{name}' is {a.dtype}: expected integers")
    # No copy when the array is already contiguous of this type.
    return np.ascontiguousarray(a, dtype=dtype)


def georeference(
    trajectory,
    sensor,
    time,
    range,
    scan_angle,
    *,
    along_track=None,
    intensity=None,
    return_number=None,
    number_of_returns=None,
    crs="utm",
    uncertainty=True,
):
    """Georeference pulses held in arrays, with their σ.

    The same checks, kernel and projection as ``rigor georef``: coordinates equal the CLI's
    LAS to its 1 mm grid, σ to float32 precision.

    Args:
        trajectory: a :class:`Trajectory` (``Trajectory.load`` or ``Trajectory.from_arrays``).
        sensor: a :class:`Sensor`.
        time: GPS time of each pulse (s), the trajectory's time base.
        range: measured range (m).
        scan_angle: recorded scan angle (°), as the encoder reports it.
        along_track: along-track deflection ψ (°), default 0.
        intensity, return_number, number_of_returns: carried through (default 0, 1, 1).
        crs: ``"utm"`` (the zone of the trajectory), ``"ecef"``, ``"EPSG:32632"``, any CRS
            PROJ knows.
        uncertainty: propagate each point's covariance.

    Returns:
        dict of numpy arrays, one value per point (pulses outside the trajectory give none):
        ``x, y, z`` (CRS units), ``gps_time``, ``pulse`` (the pulse's index), ``beam_angle``
        (°), and with uncertainty ``sigma_x, sigma_y, sigma_z, total_thu, total_tvu`` (m,
        THU/TVU at 95 %); ``"crs"`` is the CRS (a resolved UTM zone) as text.

    Example::

        >>> pts = rigor.georeference(traj, sensor, t, r, theta, crs="EPSG:32632")
        >>> float(pts["total_tvu"].max())
        0.071
    """
    f64 = np.float64
    return _rigor.georeference(
        trajectory,
        sensor,
        _column(time, f64, "time"),
        _column(range, f64, "range"),
        _column(scan_angle, f64, "scan_angle"),
        _column(along_track, f64, "along_track"),
        _column(intensity, np.uint16, "intensity"),
        _column(return_number, np.uint8, "return_number"),
        _column(number_of_returns, np.uint8, "number_of_returns"),
        str(crs),
        bool(uncertainty),
    )
