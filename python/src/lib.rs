//! `rigor._rigor`: the native module of the `rigor` Python package.
//!
//! A thin layer over the crate's stage API (`rigor::stage`) and its in-memory georeferencing
//! (`rigor::georef::arrays`): arguments in, the crate's function called with the GIL released,
//! numpy arrays and plain Python values out. Every file-writing call is one journaled run, as
//! a CLI command is: it leaves all its outputs or none. Bad input raises `rigor.InputError`
//! (a `ValueError`, the CLI's exit 2) with the CLI's message; a bug raises `RuntimeError`.

use std::path::PathBuf;

use numpy::{IntoPyArray, PyReadonlyArray1, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyTuple};

use rigor::crs::Crs;
use rigor::gpu::DeviceChoice;
use rigor::observations::Pulse;
use rigor::project::Project;
use rigor::sensor::Sensor;
use rigor::stage::{self, Reporter};
use rigor::trajectory::{Accuracy, Trajectory};

pyo3::create_exception!(
    rigor,
    InputError,
    PyValueError,
    "rigor refused an input: a file, record, field or parameter (the CLI's exit code 2)."
);

fn to_py(e: rigor::Error) -> PyErr {
    if matches!(e, rigor::Error::Interrupted) {
        return pyo3::exceptions::PyKeyboardInterrupt::new_err("interrupted");
    }
    if e.is_bad_input() {
        InputError::new_err(e.to_string())
    } else {
        PyRuntimeError::new_err(e.to_string())
    }
}

/// Ctrl-C for the long calls: the work runs without the GIL on a thread of its own while the
/// calling thread waits and checks Python's signals every 50 ms; a signal's exception (the
/// main thread only: Python runs handlers there) asks the work to stop at its next
/// [`rigor::cancel::check`] and the call ends in `Error::Interrupted` (KeyboardInterrupt),
/// its outputs rolled back by the journal. A signal seen after the work finished interrupts
/// too: the Ctrl-C is not lost.
trait Interruptible {
    fn interruptible<T: Send>(
        self,
        work: impl FnOnce() -> rigor::Result<T> + Send,
    ) -> rigor::Result<T>;
}

impl Interruptible for Python<'_> {
    fn interruptible<T: Send>(
        self,
        work: impl FnOnce() -> rigor::Result<T> + Send,
    ) -> rigor::Result<T> {
        let _scope = rigor::cancel::Scope::new();
        let mut signalled = false;
        let done = (std::sync::Mutex::new(false), std::sync::Condvar::new());
        let out = std::thread::scope(|s| {
            let handle = s.spawn(|| {
                let r = work();
                *done.0.lock().unwrap_or_else(|e| e.into_inner()) = true;
                done.1.notify_all();
                r
            });
            loop {
                let finished = self.detach(|| {
                    let g = done.0.lock().unwrap_or_else(|e| e.into_inner());
                    let wait = std::time::Duration::from_millis(50);
                    let g = done.1.wait_timeout_while(g, wait, |d| !*d);
                    g.map(|(g, _)| *g).unwrap_or(true)
                });
                if finished || handle.is_finished() {
                    break;
                }
                if !signalled && self.check_signals().is_err() {
                    signalled = true;
                    rigor::cancel::request();
                }
            }
            handle.join()
        });
        match out {
            Err(panic) => std::panic::resume_unwind(panic),
            Ok(_) if signalled => Err(rigor::Error::Interrupted),
            Ok(r) => r,
        }
    }
}

fn usage(message: String) -> PyErr {
    InputError::new_err(message)
}

/// A JSON value as Python objects (through the `json` module: exactly what `json.load` of the
/// file gives).
fn json_to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(v).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// Collects a stage's messages, for the caller to log or show, and hands its progress to an
/// optional Python callable `progress(task, done, total)` (called with the GIL taken; an
/// exception it raises is printed, not propagated: the work goes on).
#[derive(Default)]
struct Messages {
    lines: std::sync::Mutex<Vec<String>>,
    progress: Option<Py<PyAny>>,
}

impl Reporter for Messages {
    fn message(&self, text: &str) {
        self.lines
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(text.to_string());
    }

    fn progress(&self, task: &str, _unit: &str, done: u64, total: u64) {
        if let Some(callback) = &self.progress {
            Python::attach(|py| {
                if let Err(e) = callback.call1(py, (task, done, total)) {
                    e.print(py);
                }
            });
        }
    }
}

impl Messages {
    fn with(progress: Option<Py<PyAny>>) -> Messages {
        Messages {
            progress,
            ..Messages::default()
        }
    }

    fn take(self) -> Vec<String> {
        self.lines.into_inner().unwrap_or_else(|e| e.into_inner())
    }
}

fn device_choice(name: Option<&str>) -> PyResult<Option<DeviceChoice>> {
    name.map(|d| {
        d.parse::<DeviceChoice>()
            .map_err(|e| usage(format!("device {d:?}: {e}")))
    })
    .transpose()
}

/// A sensor file: calibration, stochastic model, plausibility limits.
#[pyclass(module = "rigor", name = "Sensor", frozen)]
struct PySensor {
    inner: Sensor,
    /// The TOML it was read from (its pickled form).
    toml: String,
}

#[pymethods]
impl PySensor {
    /// Reads a sensor file (FORMATS.md "Sensor file").
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        let text = rigor::io::input::read_text(&path, rigor::io::input::TEXT_CAP).map_err(to_py)?;
        let inner = Sensor::from_toml(&text).map_err(|m| to_py(rigor::Error::file(&path, m)))?;
        Ok(PySensor { inner, toml: text })
    }

    /// Parses sensor TOML text.
    #[staticmethod]
    fn from_toml(text: &str) -> PyResult<Self> {
        let inner = Sensor::from_toml(text).map_err(|m| usage(format!("sensor TOML: {m}")))?;
        Ok(PySensor {
            inner,
            toml: text.to_string(),
        })
    }

    /// The sensor as TOML (what `Sensor.from_toml` reads back).
    fn to_toml(&self) -> String {
        self.toml.clone()
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let ctor = py.get_type::<PySensor>().getattr("from_toml")?;
        (ctor, (slf.get().toml.clone(),)).into_pyobject(py)
    }

    fn __repr__(&self) -> String {
        format!(
            "Sensor(angle_factor={}, range_offset={} m)",
            self.inner.angle_factor, self.inner.range_offset
        )
    }
}

/// A GNSS/IMU trajectory: time, position and attitude per epoch, and optionally its σ.
#[pyclass(module = "rigor", name = "Trajectory", frozen)]
struct PyTrajectory {
    inner: Trajectory,
    /// Names it in messages: its file, or "<arrays>".
    name: PathBuf,
}

/// A 1-D float64 array's values, copied into the trajectory's own column.
fn values(a: &PyReadonlyArray1<'_, f64>) -> Vec<f64> {
    match a.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => a.as_array().iter().copied().collect(),
    }
}

#[pymethods]
impl PyTrajectory {
    /// Reads an SBET (angles in radians) or a CSV trajectory (degrees), with an optional
    /// smrmsg accuracy file.
    #[staticmethod]
    #[pyo3(signature = (path, accuracy=None))]
    fn load(py: Python<'_>, path: PathBuf, accuracy: Option<PathBuf>) -> PyResult<Self> {
        let inner = py
            .interruptible(|| Trajectory::load(&path, accuracy.as_deref(), None))
            .map_err(to_py)?;
        Ok(PyTrajectory { inner, name: path })
    }

    /// A trajectory from arrays: GPS time (s), latitude, longitude, ellipsoidal height (m),
    /// roll, pitch, true heading; angles in degrees unless `degrees=False` (radians).
    #[staticmethod]
    #[pyo3(signature = (time, lat, lon, height, roll, pitch, heading, *, degrees=true))]
    #[allow(clippy::too_many_arguments)]
    fn from_arrays(
        time: PyReadonlyArray1<'_, f64>,
        lat: PyReadonlyArray1<'_, f64>,
        lon: PyReadonlyArray1<'_, f64>,
        height: PyReadonlyArray1<'_, f64>,
        roll: PyReadonlyArray1<'_, f64>,
        pitch: PyReadonlyArray1<'_, f64>,
        heading: PyReadonlyArray1<'_, f64>,
        degrees: bool,
    ) -> PyResult<Self> {
        let n = time.len();
        let named = [
            ("lat", &lat),
            ("lon", &lon),
            ("height", &height),
            ("roll", &roll),
            ("pitch", &pitch),
            ("heading", &heading),
        ];
        for (name, a) in named {
            if a.len() != n {
                return Err(usage(format!(
                    "trajectory array '{name}' holds {} values, 'time' {n}: one per epoch",
                    a.len()
                )));
            }
        }
        let angle = |a: &PyReadonlyArray1<'_, f64>| {
            let v = values(a);
            if degrees {
                v.into_iter().map(f64::to_radians).collect()
            } else {
                v
            }
        };
        let inner = Trajectory {
            time: values(&time),
            lat: angle(&lat),
            lon: angle(&lon),
            height: values(&height),
            roll: angle(&roll),
            pitch: angle(&pitch),
            heading: angle(&heading),
            accuracy: None,
        };
        let name = PathBuf::from("<trajectory arrays>");
        inner.check_epochs(&name).map_err(to_py)?;
        Ok(PyTrajectory { inner, name })
    }

    fn __len__(&self) -> usize {
        self.inner.time.len()
    }

    /// The epochs as arrays (angles in degrees unless `degrees=False`).
    #[pyo3(signature = (*, degrees=true))]
    fn to_arrays<'py>(&self, py: Python<'py>, degrees: bool) -> PyResult<Bound<'py, PyDict>> {
        let t = &self.inner;
        let d = PyDict::new(py);
        let angle = |v: &[f64]| -> Vec<f64> {
            if degrees {
                v.iter().map(|x| x.to_degrees()).collect()
            } else {
                v.to_vec()
            }
        };
        d.set_item("time", t.time.clone().into_pyarray(py))?;
        d.set_item("lat", angle(&t.lat).into_pyarray(py))?;
        d.set_item("lon", angle(&t.lon).into_pyarray(py))?;
        d.set_item("height", t.height.clone().into_pyarray(py))?;
        d.set_item("roll", angle(&t.roll).into_pyarray(py))?;
        d.set_item("pitch", angle(&t.pitch).into_pyarray(py))?;
        d.set_item("heading", angle(&t.heading).into_pyarray(py))?;
        Ok(d)
    }

    /// Its pickled form: every array as little-endian f64 bytes.
    fn __getstate__<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &encode_trajectory(&self.inner, &self.name))
    }

    #[staticmethod]
    fn _from_state(state: &[u8]) -> PyResult<Self> {
        let (inner, name) = decode_trajectory(state)
            .ok_or_else(|| usage("a pickled rigor.Trajectory that is cut or corrupt".into()))?;
        Ok(PyTrajectory { inner, name })
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let ctor = py.get_type::<PyTrajectory>().getattr("_from_state")?;
        (ctor, (slf.get().__getstate__(py),)).into_pyobject(py)
    }

    fn __repr__(&self) -> String {
        let (a, b) = if self.inner.time.is_empty() {
            (f64::NAN, f64::NAN)
        } else {
            self.inner.span()
        };
        format!(
            "Trajectory({} epochs, {a:.3} s to {b:.3} s, {})",
            self.inner.time.len(),
            self.name.display()
        )
    }
}

/// The pickled form: the name's length (u64) and bytes, the array count (7, or 10 with the
/// accuracy), then each array as its length (u64) and little-endian f64 values.
fn encode_trajectory(t: &Trajectory, name: &std::path::Path) -> Vec<u8> {
    let name = name.to_string_lossy();
    let mut arrays: Vec<Vec<f64>> = [
        &t.time, &t.lat, &t.lon, &t.height, &t.roll, &t.pitch, &t.heading,
    ]
    .iter()
    .map(|v| v.to_vec())
    .collect();
    if let Some(a) = &t.accuracy {
        arrays.push(a.time.clone());
        arrays.push(a.position.iter().flatten().copied().collect());
        arrays.push(a.attitude.iter().flatten().copied().collect());
    }
    let mut out = Vec::new();
    out.extend((name.len() as u64).to_le_bytes());
    out.extend(name.as_bytes());
    out.extend((arrays.len() as u64).to_le_bytes());
    for v in &arrays {
        out.extend((v.len() as u64).to_le_bytes());
        for x in v {
            out.extend(x.to_le_bytes());
        }
    }
    out
}

fn decode_trajectory(b: &[u8]) -> Option<(Trajectory, PathBuf)> {
    let mut at = 0usize;
    let mut take = |n: usize| -> Option<&[u8]> {
        let end = at.checked_add(n).filter(|&e| e <= b.len())?;
        let s = &b[at..end];
        at = end;
        Some(s)
    };
    let len = |s: &[u8]| u64::from_le_bytes(s.try_into().expect("8 bytes")) as usize;
    let name_len = len(take(8)?);
    let name = String::from_utf8_lossy(take(name_len)?).into_owned();
    let arrays_len = len(take(8)?);
    if arrays_len != 7 && arrays_len != 10 {
        return None;
    }
    let mut arrays = Vec::with_capacity(arrays_len);
    for _ in 0..arrays_len {
        let n = len(take(8)?);
        let bytes = take(n.checked_mul(8)?)?;
        arrays.push(
            bytes
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
                .collect::<Vec<f64>>(),
        );
    }
    let triples =
        |v: &[f64]| -> Vec<[f64; 3]> { v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect() };
    let accuracy = (arrays_len == 10).then(|| Accuracy {
        time: arrays[7].clone(),
        position: triples(&arrays[8]),
        attitude: triples(&arrays[9]),
    });
    arrays.truncate(7);
    let [time, lat, lon, height, roll, pitch, heading]: [Vec<f64>; 7] = arrays.try_into().ok()?;
    let t = Trajectory {
        time,
        lat,
        lon,
        height,
        roll,
        pitch,
        heading,
        accuracy,
    };
    Some((t, PathBuf::from(name)))
}

/// Georeferences pulses held in arrays: the CLI's checks, kernel and projection, in memory.
/// Returns a dict of arrays (see `rigor.georeference`).
#[pyfunction]
#[pyo3(signature = (trajectory, sensor, time, range, scan_angle, along_track, intensity, return_number, number_of_returns, crs, uncertainty))]
#[allow(clippy::too_many_arguments)]
fn georeference<'py>(
    py: Python<'py>,
    trajectory: &PyTrajectory,
    sensor: &PySensor,
    time: PyReadonlyArray1<'py, f64>,
    range: PyReadonlyArray1<'py, f64>,
    scan_angle: PyReadonlyArray1<'py, f64>,
    along_track: Option<PyReadonlyArray1<'py, f64>>,
    intensity: Option<PyReadonlyArray1<'py, u16>>,
    return_number: Option<PyReadonlyArray1<'py, u8>>,
    number_of_returns: Option<PyReadonlyArray1<'py, u8>>,
    crs: &str,
    uncertainty: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let crs: Crs = crs
        .parse()
        .map_err(|e| usage(format!("crs {crs:?}: {e}")))?;
    let n = time.len();
    let check = |name: &str, len: usize| {
        if len == n {
            Ok(())
        } else {
            Err(usage(format!(
                "observation array '{name}' holds {len} values, 'time' {n}: one per pulse"
            )))
        }
    };
    check("range", range.len())?;
    check("scan_angle", scan_angle.len())?;
    if let Some(a) = &along_track {
        check("along_track", a.len())?;
    }
    if let Some(a) = &intensity {
        check("intensity", a.len())?;
    }
    if let Some(a) = &return_number {
        check("return_number", a.len())?;
    }
    if let Some(a) = &number_of_returns {
        check("number_of_returns", a.len())?;
    }
    let (t, r, s) = (time.as_array(), range.as_array(), scan_angle.as_array());
    let pulses: Vec<Pulse> = (0..n)
        .map(|i| Pulse {
            time: t[i],
            range: r[i],
            scan_angle_deg: s[i],
            along_track_deg: along_track.as_ref().map_or(0.0, |a| a.as_array()[i]),
            return_number: return_number.as_ref().map_or(1, |a| a.as_array()[i]),
            number_of_returns: number_of_returns.as_ref().map_or(1, |a| a.as_array()[i]),
            intensity: intensity.as_ref().map_or(0, |a| a.as_array()[i]),
        })
        .collect();
    let job = rigor::georef::arrays::InMemoryJob {
        trajectory: &trajectory.inner,
        trajectory_name: trajectory.name.clone(),
        sensor: &sensor.inner,
        pulses: &pulses,
        pulses_name: PathBuf::from("<observation arrays>"),
        crs,
        uncertainty,
    };
    let out = py
        .interruptible(|| rigor::georef::arrays::georeference_pulses(&job))
        .map_err(to_py)?;
    let d = PyDict::new(py);
    let column = |k: usize| -> Vec<f64> { out.xyz.iter().map(|p| p[k]).collect() };
    d.set_item("x", column(0).into_pyarray(py))?;
    d.set_item("y", column(1).into_pyarray(py))?;
    d.set_item("z", column(2).into_pyarray(py))?;
    let times: Vec<f64> = out.pulse.iter().map(|&i| pulses[i as usize].time).collect();
    d.set_item("gps_time", times.into_pyarray(py))?;
    d.set_item("pulse", out.pulse.clone().into_pyarray(py))?;
    d.set_item("beam_angle", out.beam_angle_deg.clone().into_pyarray(py))?;
    if uncertainty {
        for (k, name) in ["sigma_x", "sigma_y", "sigma_z", "total_thu", "total_tvu"]
            .iter()
            .enumerate()
        {
            let v: Vec<f64> = out.sigma.iter().map(|s| s[k]).collect();
            d.set_item(*name, v.into_pyarray(py))?;
        }
    }
    d.set_item("crs", out.crs.map(|c| c.to_string()))?;
    Ok(d)
}

/// An observation file (rigor binary, CSV or Optech CSD), every record checked, as arrays.
#[pyfunction]
fn read_observations<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let pulses = py
        .interruptible(|| -> rigor::Result<Vec<Pulse>> {
            let mut reader = rigor::observations::ObservationReader::open(&path)?;
            let mut all = Vec::new();
            let mut chunk = Vec::new();
            loop {
                chunk.clear();
                if reader.read_chunk(&mut chunk, 1 << 16)? == 0 {
                    return Ok(all);
                }
                all.extend_from_slice(&chunk);
            }
        })
        .map_err(to_py)?;
    pulses_to_dict(py, &pulses)
}

/// An observation file in chunks of at most `size` records (bounded memory for files larger
/// than it): iterate for dicts of arrays as `read_observations` gives.
#[pyclass(module = "rigor", name = "ObservationChunks")]
struct ObservationChunks {
    reader: rigor::observations::ObservationReader,
    size: usize,
}

#[pymethods]
impl ObservationChunks {
    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__<'py>(
        mut slf: PyRefMut<'py, Self>,
        py: Python<'py>,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        let size = slf.size;
        let reader = &mut slf.reader;
        let chunk = py
            .interruptible(|| -> rigor::Result<Vec<Pulse>> {
                let mut chunk = Vec::with_capacity(size.min(1 << 20));
                reader.read_chunk(&mut chunk, size)?;
                Ok(chunk)
            })
            .map_err(to_py)?;
        if chunk.is_empty() {
            return Ok(None);
        }
        pulses_to_dict(py, &chunk).map(Some)
    }
}

/// A chunk of 1 to 2²⁶ records or points: bounded memory per chunk.
fn check_chunk_size(size: u64, what: &str) -> PyResult<()> {
    if (1..=1 << 26).contains(&size) {
        Ok(())
    } else {
        Err(usage(format!(
            "size {size}: expected 1 to 67 108 864 {what} per chunk"
        )))
    }
}

/// Opens an observation file for reading in chunks of `size` records.
#[pyfunction]
#[pyo3(signature = (path, size=1_048_576))]
fn iter_observations(path: PathBuf, size: usize) -> PyResult<ObservationChunks> {
    check_chunk_size(size as u64, "records")?;
    let reader = rigor::observations::ObservationReader::open(&path).map_err(to_py)?;
    Ok(ObservationChunks { reader, size })
}

fn pulses_to_dict<'py>(py: Python<'py>, pulses: &[Pulse]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let f = |g: fn(&Pulse) -> f64| pulses.iter().map(g).collect::<Vec<f64>>();
    d.set_item("time", f(|p| p.time).into_pyarray(py))?;
    d.set_item("range", f(|p| p.range).into_pyarray(py))?;
    d.set_item("scan_angle", f(|p| p.scan_angle_deg).into_pyarray(py))?;
    d.set_item("along_track", f(|p| p.along_track_deg).into_pyarray(py))?;
    let u8s = |g: fn(&Pulse) -> u8| pulses.iter().map(g).collect::<Vec<u8>>();
    d.set_item("return_number", u8s(|p| p.return_number).into_pyarray(py))?;
    d.set_item(
        "number_of_returns",
        u8s(|p| p.number_of_returns).into_pyarray(py),
    )?;
    let i: Vec<u16> = pulses.iter().map(|p| p.intensity).collect();
    d.set_item("intensity", i.into_pyarray(py))?;
    Ok(d)
}

/// A LAS/LAZ file rigor wrote (or any LAS 1.2-1.4), as arrays: coordinates, the fields rigor
/// writes, and every typed extra dimension by its name (`sigma_x`, `total_thu`, ...).
#[pyfunction]
fn read_las<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let (info, points, extras) = py
        .interruptible(|| -> rigor::Result<_> {
            let info = rigor::io::las::read_info(&path)?;
            let (points, extras) = rigor::io::las::read_points(&path)?;
            Ok((info, points, extras))
        })
        .map_err(to_py)?;
    las_dict(py, &info, &points, |i, k| extras[i].get(k).copied())
}

/// Points as `read_las`'s dict; `extra(i, k)`: point i's extra dimension k
/// (`info.extra_dims` order).
fn las_dict<'py>(
    py: Python<'py>,
    info: &rigor::io::las::LasInfo,
    points: &[rigor::io::las::LasPoint],
    extra: impl Fn(usize, usize) -> Option<f32>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let f = |g: fn(&rigor::io::las::LasPoint) -> f64| points.iter().map(g).collect::<Vec<f64>>();
    d.set_item("x", f(|p| p.x).into_pyarray(py))?;
    d.set_item("y", f(|p| p.y).into_pyarray(py))?;
    d.set_item("z", f(|p| p.z).into_pyarray(py))?;
    d.set_item("gps_time", f(|p| p.gps_time).into_pyarray(py))?;
    d.set_item(
        "scan_angle",
        f(|p| f64::from(p.scan_angle_deg)).into_pyarray(py),
    )?;
    let i: Vec<u16> = points.iter().map(|p| p.intensity).collect();
    d.set_item("intensity", i.into_pyarray(py))?;
    let r: Vec<u8> = points.iter().map(|p| p.return_number).collect();
    d.set_item("return_number", r.into_pyarray(py))?;
    let r: Vec<u8> = points.iter().map(|p| p.number_of_returns).collect();
    d.set_item("number_of_returns", r.into_pyarray(py))?;
    let s: Vec<u16> = points.iter().map(|p| p.point_source_id).collect();
    d.set_item("point_source_id", s.into_pyarray(py))?;
    let c: Vec<u8> = points.iter().map(|p| p.classification).collect();
    d.set_item("classification", c.into_pyarray(py))?;
    for (k, name) in info.extra_dims.iter().enumerate() {
        let v: Vec<f32> = (0..points.len())
            .map(|i| extra(i, k).unwrap_or(f32::NAN))
            .collect();
        d.set_item(name.as_str(), v.into_pyarray(py))?;
    }
    d.set_item("crs", info.crs.as_ref().map(|c| c.to_string()))?;
    Ok(d)
}

/// A LAS/LAZ file in chunks of at most `size` points (bounded memory): iterate for dicts of
/// arrays as `read_las` gives. A thread of its own reads one chunk ahead (the `las` reader
/// cannot move between threads; memory is two chunks).
#[pyclass(module = "rigor", name = "LasChunks")]
struct LasChunks {
    info: rigor::io::las::LasInfo,
    chunks: std::sync::Mutex<std::sync::mpsc::Receiver<rigor::Result<LasChunk>>>,
}

type LasChunk = (Vec<rigor::io::las::LasPoint>, Vec<f32>);

#[pymethods]
impl LasChunks {
    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__<'py>(
        slf: PyRef<'py, Self>,
        py: Python<'py>,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        let chunks = &slf.chunks;
        let next = py
            .interruptible(|| {
                let rx = chunks.lock().unwrap_or_else(|e| e.into_inner());
                // The reader thread ends (hangs up) after the last chunk or an error.
                rx.recv().map_or(Ok(None), |c| c.map(Some))
            })
            .map_err(to_py)?;
        match next {
            Some((points, extras)) => {
                let dims = slf.info.extra_dims.len();
                las_dict(py, &slf.info, &points, |i, k| {
                    extras.get(i * dims + k).copied()
                })
                .map(Some)
            }
            None => Ok(None),
        }
    }
}

/// Opens a LAS/LAZ file for reading in chunks of `size` points.
#[pyfunction]
#[pyo3(signature = (path, size=1_048_576))]
fn iter_las(path: PathBuf, size: u64) -> PyResult<LasChunks> {
    check_chunk_size(size, "points")?;
    let info = rigor::io::las::read_info(&path).map_err(to_py)?;
    let (tx, rx) = std::sync::mpsc::sync_channel(1);
    // The reader is opened on its thread (it cannot move between threads), which says
    // first whether it could: a bad file fails this call, not the first chunk.
    let (opened_tx, opened_rx) = std::sync::mpsc::sync_channel(1);
    std::thread::Builder::new()
        .name("rigor-iter-las".into())
        .spawn(move || {
            let mut chunks = match rigor::io::las::PointChunks::open(&path) {
                Ok(c) => {
                    let _ = opened_tx.send(Ok(()));
                    c
                }
                Err(e) => {
                    let _ = opened_tx.send(Err(e));
                    return;
                }
            };
            loop {
                let (mut p, mut e) = (Vec::new(), Vec::new());
                match chunks.next_chunk(size, &mut p, &mut e) {
                    Ok(0) => return,
                    Ok(_) => {
                        if tx.send(Ok((p, e))).is_err() {
                            return; // the iterator was dropped
                        }
                    }
                    Err(err) => {
                        let _ = tx.send(Err(err));
                        return;
                    }
                }
            }
        })
        .map_err(|e| PyRuntimeError::new_err(format!("starting a reader thread: {e}")))?;
    match opened_rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err(to_py(e)),
        Err(_) => {
            return Err(PyRuntimeError::new_err(
                "the reader thread ended at its start",
            ));
        }
    }
    Ok(LasChunks {
        info,
        chunks: std::sync::Mutex::new(rx),
    })
}

/// A block's project file (FORMATS.md "Project file"). Pickles as its path: workers on
/// shared storage read the same file.
#[pyclass(module = "rigor", name = "Project", frozen)]
struct PyProject {
    inner: Project,
}

#[pymethods]
impl PyProject {
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        Ok(PyProject {
            inner: Project::load(&path).map_err(to_py)?,
        })
    }

    #[getter]
    fn path(&self) -> PathBuf {
        self.inner.path.clone()
    }

    #[getter]
    fn output_dir(&self) -> PathBuf {
        self.inner.output_dir.clone()
    }

    #[getter]
    fn crs(&self) -> String {
        self.inner.crs.to_string()
    }

    /// The strips' names, in block order.
    #[getter]
    fn strips(&self) -> Vec<String> {
        self.inner.strips.iter().map(|s| s.name.clone()).collect()
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let ctor = py.get_type::<PyProject>().getattr("load")?;
        (ctor, (slf.get().inner.path.clone(),)).into_pyobject(py)
    }

    fn __repr__(&self) -> String {
        format!(
            "Project({}, {} strips, {})",
            self.inner.path.display(),
            self.inner.strips.len(),
            self.inner.crs
        )
    }
}

/// Georeferences one strip from its files into a LAS/LAZ 1.4 file (`rigor georef`).
#[pyfunction]
#[pyo3(signature = (observations, output, *, trajectory=None, sensor=None, accuracy=None, crs="utm", uncertainty=true, strip_id=1, precision_map=None, device=None, progress=None))]
#[allow(clippy::too_many_arguments)]
fn georef<'py>(
    py: Python<'py>,
    observations: PathBuf,
    output: PathBuf,
    trajectory: Option<PathBuf>,
    sensor: Option<PathBuf>,
    accuracy: Option<PathBuf>,
    crs: &str,
    uncertainty: bool,
    strip_id: u16,
    precision_map: Option<PathBuf>,
    device: Option<&str>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let crs: Crs = crs
        .parse()
        .map_err(|e| usage(format!("crs {crs:?}: {e}")))?;
    let job = rigor::georef::GeorefJob {
        trajectory,
        accuracy,
        observations,
        sensor,
        crs,
        output,
        strip_id,
        uncertainty,
        precision_map,
        device: DeviceChoice::resolve(device_choice(device)?).map_err(to_py)?,
        adjustment: None,
        scale: None,
    };
    let messages = Messages::with(progress);
    let report = py
        .interruptible(|| stage::journaled(|| stage::georef::georef_strip(&job, &messages)))
        .map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item("output", job.output.clone())?;
    d.set_item("pulses", report.pulses)?;
    d.set_item("points", report.points_written)?;
    d.set_item("outside_trajectory", report.outside_trajectory)?;
    d.set_item("in_trajectory_gaps", report.in_trajectory_gaps)?;
    d.set_item("crs", report.crs.to_string())?;
    d.set_item("seconds", report.seconds)?;
    d.set_item("messages", messages.take())?;
    Ok(d)
}

/// Simulates a block with known truth into `output` (a preset or a sim.toml).
#[pyfunction]
#[pyo3(signature = (output, preset=None, config=None, *, progress=None))]
fn simulate<'py>(
    py: Python<'py>,
    output: PathBuf,
    preset: Option<String>,
    config: Option<PathBuf>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let messages = Messages::with(progress);
    let s = py
        .interruptible(|| {
            stage::journaled(|| {
                stage::simulate::check_block_output(config.as_deref(), &output)?;
                let cfg = stage::simulate::config(preset.as_deref(), config.as_deref())?;
                stage::simulate::simulate(cfg, &output, &messages)
            })
        })
        .map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item("dir", s.dir.clone())?;
    d.set_item("project", s.dir.join("project.toml"))?;
    d.set_item("crs", s.crs.to_string())?;
    d.set_item("pulses", s.pulses())?;
    d.set_item(
        "strips",
        s.strips.iter().map(|x| x.name.clone()).collect::<Vec<_>>(),
    )?;
    d.set_item("planes", s.planes)?;
    d.set_item("seconds", s.seconds)?;
    Ok(d)
}

/// Georeferences strip `index` of the project (raw observations) into `output_dir`
/// (default: the project's output folder) as `<strip>.<extension>` with σ.
#[pyfunction]
#[pyo3(signature = (project, index, output_dir=None, extension="laz", device=None, *, progress=None))]
fn georef_strip<'py>(
    py: Python<'py>,
    project: &PyProject,
    index: usize,
    output_dir: Option<PathBuf>,
    extension: &str,
    device: Option<&str>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let p = &project.inner;
    if !matches!(extension, "las" | "laz") {
        return Err(usage(format!(
            "extension {extension:?}: expected las or laz"
        )));
    }
    let device = DeviceChoice::resolve(device_choice(device)?).map_err(to_py)?;
    let dir = output_dir.unwrap_or_else(|| p.output_dir.clone());
    let messages = Messages::with(progress);
    let written = py
        .interruptible(|| {
            stage::journaled(|| {
                stage::georef::georef_project_strip(p, index, &dir, extension, device, &messages)
            })
        })
        .map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item("output", written.output)?;
    if let Some(r) = written.report {
        d.set_item("pulses", r.pulses)?;
        d.set_item("points", r.points_written)?;
        d.set_item("outside_trajectory", r.outside_trajectory)?;
        d.set_item("crs", r.crs.to_string())?;
        d.set_item("seconds", r.seconds)?;
    }
    d.set_item("messages", messages.take())?;
    Ok(d)
}

/// Extracts and matches the block's tie planes (`rigor planes`).
#[pyfunction]
#[pyo3(signature = (project, output=None, las=None, cell=None, write_las=None, device=None, *, progress=None))]
#[allow(clippy::too_many_arguments)]
fn extract_planes<'py>(
    py: Python<'py>,
    project: &PyProject,
    output: Option<PathBuf>,
    las: Option<PathBuf>,
    cell: Option<f64>,
    write_las: Option<PathBuf>,
    device: Option<&str>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let params = stage::planes::PlanesParams {
        output,
        las,
        device: device_choice(device)?,
        write_las,
        cell,
    };
    let messages = Messages::with(progress);
    let o = py
        .interruptible(|| {
            stage::journaled(|| stage::planes::extract_planes(&project.inner, &params, &messages))
        })
        .map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item("planes_file", o.planes_file)?;
    d.set_item("strip_files", o.strip_files)?;
    d.set_item("tie_planes", o.tie_planes)?;
    d.set_item("control_patches", o.control_patches)?;
    d.set_item("patches", o.patches)?;
    d.set_item("points", o.points)?;
    d.set_item("cell_m", o.cell_m)?;
    d.set_item("report", o.report)?;
    d.set_item("seconds", o.seconds)?;
    d.set_item("messages", messages.take())?;
    Ok(d)
}

#[allow(clippy::too_many_arguments)]
fn adjust_params(
    planes: Option<PathBuf>,
    write_strips: bool,
    max_iterations: usize,
    snooping: f64,
    trajectory_correlation: Option<f64>,
    strip_corrections: Option<&str>,
    knot_spacing: Option<f64>,
    covariance_trajectory_error: Option<&str>,
    estimate: Option<Vec<String>>,
    device: Option<&str>,
) -> PyResult<stage::adjust::AdjustParams> {
    let covariance_trajectory_error = covariance_trajectory_error
        .map(|c| {
            rigor::adjust::timeline::ErrorCounted::parse(c).map_err(|_| {
                usage(format!(
                    "covariance_trajectory_error {c:?}: expected process or knot-residual"
                ))
            })
        })
        .transpose()?;
    let strip_corrections = strip_corrections
        .map(|m| {
            rigor::adjust::timeline::CorrectionModel::parse(m).map_err(|_| {
                usage(format!(
                    "strip_corrections {m:?}: expected constant, linear or gauss-markov"
                ))
            })
        })
        .transpose()?;
    Ok(stage::adjust::AdjustParams {
        planes,
        device: device_choice(device)?,
        write_strips,
        max_iterations,
        snooping,
        trajectory_correlation,
        strip_corrections,
        knot_spacing,
        covariance_trajectory_error,
        estimate,
        // The project's `partition_points` (what `rigor.distributed` uses too).
        partition_points: None,
    })
}

/// Adjusts the block (`rigor adjust`); returns adjustment.json's content.
#[pyfunction]
#[pyo3(signature = (project, *, planes=None, write_strips=true, max_iterations=12, snooping=3.5, trajectory_correlation=None, strip_corrections=None, knot_spacing=None, covariance_trajectory_error=None, estimate=None, device=None, progress=None))]
#[allow(clippy::too_many_arguments)]
fn adjust<'py>(
    py: Python<'py>,
    project: &PyProject,
    planes: Option<PathBuf>,
    write_strips: bool,
    max_iterations: usize,
    snooping: f64,
    trajectory_correlation: Option<f64>,
    strip_corrections: Option<&str>,
    knot_spacing: Option<f64>,
    covariance_trajectory_error: Option<&str>,
    estimate: Option<Vec<String>>,
    device: Option<&str>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let params = adjust_params(
        planes,
        write_strips,
        max_iterations,
        snooping,
        trajectory_correlation,
        strip_corrections,
        knot_spacing,
        covariance_trajectory_error,
        estimate,
        device,
    )?;
    let messages = Messages::with(progress);
    let doc = py
        .interruptible(|| {
            stage::journaled(|| {
                stage::adjust::adjust_project(&project.inner, &params, &messages).map(|o| o.json)
            })
        })
        .map_err(to_py)?;
    json_to_py(py, &doc)
}

/// Predicts a planned block's parameter σ (`rigor adjust --pre-analysis`).
#[pyfunction]
#[pyo3(signature = (config, *, output=None, estimate=None, trajectory_correlation=None, strip_corrections=None, knot_spacing=None, covariance_trajectory_error=None))]
#[allow(clippy::too_many_arguments)]
fn pre_analysis<'py>(
    py: Python<'py>,
    config: PathBuf,
    output: Option<PathBuf>,
    estimate: Option<Vec<String>>,
    trajectory_correlation: Option<f64>,
    strip_corrections: Option<&str>,
    knot_spacing: Option<f64>,
    covariance_trajectory_error: Option<&str>,
) -> PyResult<Bound<'py, PyAny>> {
    let adjust = adjust_params(
        None,
        false,
        1,
        3.5,
        trajectory_correlation,
        strip_corrections,
        knot_spacing,
        covariance_trajectory_error,
        estimate,
        None,
    )?;
    let p = stage::adjust::PreAnalysisParams {
        config,
        output,
        adjust,
    };
    let messages = Messages::default();
    let (_, doc) = py
        .interruptible(|| stage::journaled(|| stage::adjust::pre_analysis(&p, &messages)))
        .map_err(to_py)?;
    json_to_py(py, &doc)
}

/// The predicted 1σ point accuracy across a planned swath (`rigor precision`).
#[pyfunction]
#[pyo3(signature = (sensor, agl, half_fov, *, heading=0.0, lat=45.0, lon=0.0, samples=201))]
#[allow(clippy::too_many_arguments)]
fn precision<'py>(
    py: Python<'py>,
    sensor: &PySensor,
    agl: f64,
    half_fov: f64,
    heading: f64,
    lat: f64,
    lon: f64,
    samples: usize,
) -> PyResult<Bound<'py, PyAny>> {
    if !(-90.0..=90.0).contains(&lat) {
        return Err(usage(format!("lat must be within ±90°, got {lat}")));
    }
    let plan = rigor::uncertainty::precision::Plan {
        agl,
        half_fov: half_fov.to_radians(),
        heading: heading.to_radians(),
        lat: lat.to_radians(),
        lon: lon.to_radians(),
        samples,
    };
    let p = rigor::uncertainty::precision::pre_analysis(&sensor.inner, &plan).map_err(to_py)?;
    let v = serde_json::to_value(&p).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    json_to_py(py, &v)
}

/// Verifies the block before and after (`rigor verify`); returns verification.json's content.
#[pyfunction]
#[pyo3(signature = (project, *, control_points=None, cell=None, radius=3.0))]
fn verify<'py>(
    py: Python<'py>,
    project: &PyProject,
    control_points: Option<PathBuf>,
    cell: Option<f64>,
    radius: f64,
) -> PyResult<Bound<'py, PyAny>> {
    if let Some(c) = cell
        && !(0.2..=50.0).contains(&c)
    {
        return Err(usage(format!("cell {c}: expected 0.2 to 50 m")));
    }
    if !(0.5..=50.0).contains(&radius) {
        return Err(usage(format!("radius {radius}: expected 0.5 to 50 m")));
    }
    let mut opts = rigor::verify::VerifyOptions {
        control_points,
        cell_m: cell,
        ..Default::default()
    };
    opts.control.radius_m = radius;
    opts.control.max_edge_m = radius;
    let messages = Messages::default();
    let doc = py
        .interruptible(|| {
            stage::journaled(|| {
                stage::verify::verify_block(&project.inner, &opts, &messages)
                    .map(|v| v.to_json(&project.inner))
            })
        })
        .map_err(to_py)?;
    json_to_py(py, &doc)
}

/// Writes the block's HTML report; returns its path.
#[pyfunction]
#[pyo3(signature = (project, output=None))]
fn report(py: Python<'_>, project: &PyProject, output: Option<PathBuf>) -> PyResult<PathBuf> {
    py.interruptible(|| {
        stage::journaled(|| stage::report::write_report(&project.inner, output.as_deref()))
    })
    .map_err(to_py)
}

/// The block's units of work in waves (`rigor run-unit --plan`), as lists of dicts.
#[pyfunction]
fn plan<'py>(py: Python<'py>, project: &PyProject) -> PyResult<Bound<'py, PyAny>> {
    let waves = stage::units::plan(&project.inner);
    let v = serde_json::to_value(&waves).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    json_to_py(py, &v)
}

/// Runs one unit of work (a dict from `plan`) as one journaled run; returns what it did.
/// `partitions`: for the `adjust` unit, an object with `start(files)` and `request(bytes) ->
/// bytes` that holds the adjustment's partitions elsewhere (`rigor.distributed`); None: in
/// this process.
#[pyfunction]
#[pyo3(signature = (unit, partitions=None))]
fn run_unit<'py>(
    py: Python<'py>,
    unit: &Bound<'py, PyAny>,
    partitions: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let text: String = py
        .import("json")?
        .call_method1("dumps", (unit,))?
        .extract()?;
    let unit =
        stage::units::Unit::from_json(&text, std::path::Path::new("<unit>")).map_err(to_py)?;
    let messages = Messages::default();
    let mut remote = partitions.map(|object| PyRemote { object });
    let mut done = py
        .interruptible(|| {
            stage::journaled(|| {
                let remote = remote
                    .as_mut()
                    .map(|r| r as &mut dyn rigor::adjust::partition::Remote);
                stage::units::run_unit_on(&unit, &messages, remote)
            })
        })
        .map_err(to_py)?;
    done["messages"] = serde_json::json!(messages.take());
    json_to_py(py, &done)
}

/// The adjustment's partitions held by a Python object (`rigor.distributed`): the driver's
/// requests go to its `request`, with the GIL taken for the call only.
struct PyRemote {
    object: Py<PyAny>,
}

fn remote_error(e: PyErr) -> rigor::Error {
    rigor::Error::Internal(format!("the adjustment's partitions: {e}"))
}

impl rigor::adjust::partition::Partitions for PyRemote {
    fn request(
        &mut self,
        request: &rigor::adjust::partition::Request,
    ) -> rigor::Result<rigor::adjust::partition::Reply> {
        let bytes = request.to_bytes()?;
        let reply: Vec<u8> = Python::attach(|py| {
            self.object
                .call_method1(py, "request", (PyBytes::new(py, &bytes),))
                .and_then(|r| r.extract(py))
        })
        .map_err(remote_error)?;
        rigor::adjust::partition::Reply::from_bytes(&reply)
    }
}

impl rigor::adjust::partition::Remote for PyRemote {
    fn start(&mut self, files: &[PathBuf]) -> rigor::Result<()> {
        let files: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
        Python::attach(|py| self.object.call_method1(py, "start", (files,)).map(|_| ()))
            .map_err(remote_error)
    }
}

/// One partition of a block adjustment (planes with their points), kept in a worker's memory
/// across the iterations; the driver's requests and the replies travel as bytes.
#[pyclass(name = "Partition", module = "rigor._rigor")]
struct PyPartition {
    leaf: rigor::adjust::partition::Leaf,
}

#[pymethods]
impl PyPartition {
    /// A partition file that the `adjust` unit wrote for the workers.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<PyPartition> {
        let leaf = py
            .detach(|| rigor::adjust::partition::Leaf::load(&path))
            .map_err(to_py)?;
        Ok(PyPartition { leaf })
    }

    /// Requests that changed its state so far.
    #[getter]
    fn applied(&self) -> usize {
        self.leaf.applied()
    }

    /// Replays the state-changing requests another copy of it answered (a lost worker's).
    fn replay(&mut self, py: Python<'_>, history: Vec<Vec<u8>>) -> PyResult<()> {
        let leaf = &mut self.leaf;
        py.detach(|| {
            let requests = history
                .iter()
                .map(|b| rigor::adjust::partition::Request::from_bytes(b))
                .collect::<rigor::Result<Vec<_>>>()?;
            leaf.replay(&requests)
        })
        .map_err(to_py)
    }

    /// Answers one request (bytes) with its reply (bytes).
    fn handle<'py>(&mut self, py: Python<'py>, request: Vec<u8>) -> PyResult<Bound<'py, PyBytes>> {
        let leaf = &mut self.leaf;
        let reply = py
            .detach(|| {
                let r = rigor::adjust::partition::Request::from_bytes(&request)?;
                leaf.handle(&r, &mut rigor::adjust::CpuAccumulator)?
                    .to_bytes()
            })
            .map_err(to_py)?;
        Ok(PyBytes::new(py, &reply))
    }
}

/// Two replies of one request merged, `a` the earlier partitions' (the tree's pairs).
#[pyfunction]
fn merge_replies<'py>(py: Python<'py>, a: Vec<u8>, b: Vec<u8>) -> PyResult<Bound<'py, PyBytes>> {
    let merged = py
        .detach(|| {
            let a = rigor::adjust::partition::Reply::from_bytes(&a)?;
            let b = rigor::adjust::partition::Reply::from_bytes(&b)?;
            a.merge(b)?.to_bytes()
        })
        .map_err(to_py)?;
    Ok(PyBytes::new(py, &merged))
}

/// Whether a request changes a partition's state (a rebuilt partition replays those).
#[pyfunction]
fn request_changes_state(request: Vec<u8>) -> PyResult<bool> {
    Ok(rigor::adjust::partition::Request::from_bytes(&request)
        .map_err(to_py)?
        .changes_state())
}

#[pymodule]
fn _rigor(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("InputError", m.py().get_type::<InputError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<PySensor>()?;
    m.add_class::<PyTrajectory>()?;
    m.add_class::<PyProject>()?;
    m.add_class::<ObservationChunks>()?;
    m.add_class::<LasChunks>()?;
    m.add_class::<PyPartition>()?;
    for f in [
        wrap_pyfunction!(georeference, m)?,
        wrap_pyfunction!(georef, m)?,
        wrap_pyfunction!(read_observations, m)?,
        wrap_pyfunction!(iter_observations, m)?,
        wrap_pyfunction!(read_las, m)?,
        wrap_pyfunction!(iter_las, m)?,
        wrap_pyfunction!(simulate, m)?,
        wrap_pyfunction!(georef_strip, m)?,
        wrap_pyfunction!(extract_planes, m)?,
        wrap_pyfunction!(adjust, m)?,
        wrap_pyfunction!(pre_analysis, m)?,
        wrap_pyfunction!(precision, m)?,
        wrap_pyfunction!(verify, m)?,
        wrap_pyfunction!(report, m)?,
        wrap_pyfunction!(plan, m)?,
        wrap_pyfunction!(run_unit, m)?,
        wrap_pyfunction!(merge_replies, m)?,
        wrap_pyfunction!(request_changes_state, m)?,
    ] {
        m.add_function(f)?;
    }
    Ok(())
}
