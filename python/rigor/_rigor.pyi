"""Typed stubs of rigor's native module (rigor._rigor); see the rigor package's docstrings."""

from os import PathLike
from typing import Any, Callable, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, PathLike[str]]
# progress(task, done, total): called as work advances (with the GIL; exceptions are printed).
_Progress = Optional[Callable[[str, int, int], Any]]

__version__: str

class InputError(ValueError):
    """rigor refused an input: a file, record, field or parameter (the CLI's exit code 2)."""

class Sensor:
    """A sensor file: calibration, stochastic model, plausibility limits. Pickles as its TOML."""
    @staticmethod
    def load(path: _Path) -> "Sensor": ...
    @staticmethod
    def from_toml(text: str) -> "Sensor": ...
    def to_toml(self) -> str: ...

class Trajectory:
    """A GNSS/IMU trajectory. Pickles with every epoch and its accuracy."""
    @staticmethod
    def load(path: _Path, accuracy: Optional[_Path] = None) -> "Trajectory": ...
    @staticmethod
    def from_arrays(
        time: npt.NDArray[np.float64],
        lat: npt.NDArray[np.float64],
        lon: npt.NDArray[np.float64],
        height: npt.NDArray[np.float64],
        roll: npt.NDArray[np.float64],
        pitch: npt.NDArray[np.float64],
        heading: npt.NDArray[np.float64],
        *,
        degrees: bool = True,
    ) -> "Trajectory": ...
    def to_arrays(self, *, degrees: bool = True) -> dict[str, npt.NDArray[np.float64]]: ...
    def __len__(self) -> int: ...

class Project:
    """A block's project file. Pickles as its path."""
    @staticmethod
    def load(path: _Path) -> "Project": ...
    @property
    def path(self) -> str: ...
    @property
    def output_dir(self) -> str: ...
    @property
    def crs(self) -> str: ...
    @property
    def strips(self) -> list[str]: ...

def georeference(
    trajectory: Trajectory,
    sensor: Sensor,
    time: npt.NDArray[np.float64],
    range: npt.NDArray[np.float64],
    scan_angle: npt.NDArray[np.float64],
    along_track: Optional[npt.NDArray[np.float64]],
    intensity: Optional[npt.NDArray[np.uint16]],
    return_number: Optional[npt.NDArray[np.uint8]],
    number_of_returns: Optional[npt.NDArray[np.uint8]],
    crs: str,
    uncertainty: bool,
) -> dict[str, Any]: ...
def georef(
    observations: _Path,
    output: _Path,
    *,
    trajectory: Optional[_Path] = None,
    sensor: Optional[_Path] = None,
    accuracy: Optional[_Path] = None,
    crs: str = "utm",
    uncertainty: bool = True,
    strip_id: int = 1,
    precision_map: Optional[_Path] = None,
    device: Optional[str] = None,
    progress: _Progress = None,
) -> dict[str, Any]: ...
def read_observations(path: _Path) -> dict[str, npt.NDArray[Any]]: ...
class ObservationChunks:
    """An observation file in chunks: iterate for dicts of arrays."""
    def __iter__(self) -> "ObservationChunks": ...
    def __next__(self) -> dict[str, npt.NDArray[Any]]: ...

def iter_observations(path: _Path, size: int = 1_048_576) -> ObservationChunks: ...
def read_las(path: _Path) -> dict[str, Any]: ...

class LasChunks:
    """A LAS/LAZ file in chunks: iterate for dicts of arrays as read_las gives."""
    def __iter__(self) -> "LasChunks": ...
    def __next__(self) -> dict[str, Any]: ...

def iter_las(path: _Path, size: int = 1_048_576) -> LasChunks: ...
def simulate(
    output: _Path,
    preset: Optional[str] = None,
    config: Optional[_Path] = None,
    *,
    progress: _Progress = None,
) -> dict[str, Any]: ...
def georef_strip(
    project: Project,
    index: int,
    output_dir: Optional[_Path] = None,
    extension: str = "laz",
    device: Optional[str] = None,
    *,
    progress: _Progress = None,
) -> dict[str, Any]: ...
def extract_planes(
    project: Project,
    output: Optional[_Path] = None,
    las: Optional[_Path] = None,
    cell: Optional[float] = None,
    write_las: Optional[_Path] = None,
    device: Optional[str] = None,
    *,
    progress: _Progress = None,
) -> dict[str, Any]: ...
def adjust(
    project: Project,
    *,
    planes: Optional[_Path] = None,
    write_strips: bool = True,
    max_iterations: int = 12,
    snooping: float = 3.5,
    trajectory_correlation: Optional[float] = None,
    strip_corrections: Optional[str] = None,
    knot_spacing: Optional[float] = None,
    covariance_trajectory_error: Optional[str] = None,
    estimate: Optional[Sequence[str]] = None,
    device: Optional[str] = None,
    progress: _Progress = None,
) -> dict[str, Any]: ...
def pre_analysis(
    config: _Path,
    *,
    output: Optional[_Path] = None,
    estimate: Optional[Sequence[str]] = None,
    trajectory_correlation: Optional[float] = None,
    strip_corrections: Optional[str] = None,
    knot_spacing: Optional[float] = None,
    covariance_trajectory_error: Optional[str] = None,
) -> dict[str, Any]: ...
def precision(
    sensor: Sensor,
    agl: float,
    half_fov: float,
    *,
    heading: float = 0.0,
    lat: float = 45.0,
    lon: float = 0.0,
    samples: int = 201,
) -> dict[str, Any]: ...
def verify(
    project: Project,
    *,
    control_points: Optional[_Path] = None,
    cell: Optional[float] = None,
    radius: float = 3.0,
) -> dict[str, Any]: ...
def report(project: Project, output: Optional[_Path] = None) -> str: ...
def plan(project: Project) -> list[list[dict[str, Any]]]: ...
def run_unit(unit: dict[str, Any], partitions: Optional[Any] = None) -> dict[str, Any]: ...

class Partition:
    """One partition of a block adjustment, kept in a worker's memory (rigor.distributed)."""

    @staticmethod
    def load(path: Union[str, PathLike[str]]) -> Partition: ...
    @property
    def applied(self) -> int: ...
    def replay(self, history: list[bytes]) -> None: ...
    def handle(self, request: bytes) -> bytes: ...

def merge_replies(a: bytes, b: bytes) -> bytes: ...
def request_changes_state(request: bytes) -> bool: ...
