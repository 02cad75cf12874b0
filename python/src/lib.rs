//! Python stages for lidarflow: the node SDK as the `lidarflow` Python module, frames as numpy views of shared memory.
//!
//! `lidarflow._lidarflow`: the node SDK (`lidarflow-node`) as a Python extension, so a
//! Python stage is run by the same Rust loop as a Rust one: the `ready` handshake,
//! header stamps, budgets, the launcher's stats, stop requests and restarts are the SDK's
//! own, and the wire contract (`crates/node`'s docs) is kept by construction, not
//! re-implemented. The `lidarflow` Python package (`python/lidarflow/__init__.py`) holds
//! the API; this module hands it each frame's points as a buffer over the shared-memory
//! sample, which numpy views without a copy.
//!
//! Chosen over a pure-Python package on iceoryx2's Python bindings: that would re-write
//! the handshake, the header's stamps and the stats intervals (hdrhistogram encodings)
//! in Python, a second implementation of the contract to keep in step. The cost is a
//! Rust toolchain at `pip install ./python` (which a lidarflow user has).

use std::cell::Cell;
use std::ffi::c_int;
use std::process::ExitCode;
use std::sync::OnceLock;
use std::time::Duration;

use lidarflow_node::{
    self as node, BoxError, Build, ConfigError, Context, Fatal, Frame, FrameFailure, Frames,
    Output, Point, Produced,
};
use pyo3::exceptions::PyBufferError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

/// What `run` was asked to run: the stage's shape and its Python-side adapter.
struct Job {
    /// Builds the stage from its parameters (a dict): `adapter.build(params)`.
    adapter: Py<PyAny>,
}

/// Set once by [`run`] before the SDK builds the stage (the SDK's `Build::new` takes
/// no argument of ours).
static JOB: OnceLock<Job> = OnceLock::new();

/// The node's name, for log lines from Python.
static NODE: OnceLock<String> = OnceLock::new();

/// Bytes of one point (the `Point` layout the Python `POINT_DTYPE` mirrors).
const POINT_BYTES: usize = std::mem::size_of::<Point>();

/// Runs the calling Python program as a node: `shape` is `"transform"`, `"sink"` or
/// `"source"`; `adapter` has `build(params)` returning an object with `process`,
/// `consume` or `produce`, and `finish`. Returns the exit status.
#[pyfunction]
fn run(py: Python<'_>, shape: &str, adapter: Py<PyAny>) -> PyResult<u8> {
    if JOB.set(Job { adapter }).is_err() {
        return Err(pyo3::exceptions::PyRuntimeError::new_err(
            "lidarflow.run() runs once per process",
        ));
    }
    let shape = shape.to_string();
    // The SDK's loop blocks on shared-memory events: without the GIL, so other Python
    // threads run; each call into the stage takes it back.
    let code = py.detach(move || match shape.as_str() {
        "transform" => node::run::<node::AsTransform<PyStage>>(),
        "sink" => node::run::<node::AsSink<PyStage>>(),
        "source" => node::run::<node::AsSource<PyStage>>(),
        _ => {
            tracing::error!("lidarflow.run: unknown stage shape `{shape}`");
            ExitCode::from(node::EXIT_CONFIG)
        }
    });
    Ok(exit_status(code))
}

/// The number of an `ExitCode` the SDK returned (success, failure or a config error).
fn exit_status(code: ExitCode) -> u8 {
    if code == ExitCode::SUCCESS {
        0
    } else if code == ExitCode::from(node::EXIT_CONFIG) {
        node::EXIT_CONFIG
    } else {
        1
    }
}

/// Sleeps up to `seconds` (a source waiting for its next frame); false once a stop
/// request has come, so `produce` returns at once.
#[pyfunction]
fn nap(py: Python<'_>, seconds: f64) -> bool {
    let seconds = if seconds.is_finite() {
        seconds.clamp(0.0, 3600.0)
    } else {
        0.0
    };
    let duration = Duration::from_secs_f64(seconds);
    py.detach(|| !node::stop::wait(duration))
}

/// True once a stop request has come.
#[pyfunction]
fn stopping() -> bool {
    node::stop::requested()
}

/// Logs `message` at `level` (`error`, `warn`, `info`, `debug`) through the node's
/// `tracing` (so `LIDARFLOW_LOG` and JSON output apply), prefixed with the node's name.
#[pyfunction]
fn log(level: &str, message: &str) {
    let name = NODE.get().map_or("python", String::as_str);
    match level {
        "error" => tracing::error!("[{name}] {message}"),
        "warn" | "warning" => tracing::warn!("[{name}] {message}"),
        "debug" => tracing::debug!("[{name}] {message}"),
        _ => tracing::info!("[{name}] {message}"),
    }
}

/// A frame's points as a buffer: numpy views it with `POINT_DTYPE`, no copy. Valid
/// only during the call that handed it out (the sample then goes back to its topic):
/// a view made later is refused.
#[pyclass(unsendable)]
struct Points {
    address: *mut u8,
    bytes: usize,
    writable: bool,
    open: Cell<bool>,
    /// Buffers handed out and not yet released.
    exports: Cell<u32>,
}

impl Points {
    fn new(address: *mut u8, bytes: usize, writable: bool) -> Self {
        Self {
            address,
            bytes,
            writable,
            open: Cell::new(true),
            exports: Cell::new(0),
        }
    }
}

#[pymethods]
impl Points {
    /// The buffer protocol: the bytes of the points, in place in the sample.
    #[allow(unsafe_code)]
    unsafe fn __getbuffer__(
        slf: Bound<'_, Self>,
        view: *mut pyo3::ffi::Py_buffer,
        flags: c_int,
    ) -> PyResult<()> {
        let this = slf.borrow();
        if !this.open.get() {
            return Err(PyBufferError::new_err(
                "a frame's points can be viewed only during the call that handed them out; \
                 copy what you keep (numpy.array(frame.points))",
            ));
        }
        if flags & pyo3::ffi::PyBUF_WRITABLE != 0 && !this.writable {
            return Err(PyBufferError::new_err(
                "an input frame's points are read-only",
            ));
        }
        // SAFETY: `address` is valid for `bytes` while the call that made this object
        // runs (it is the loaned or received sample): `open` refuses views after it, a
        // writable view still held then ends the node before the sample is sent (see
        // `close`), and a read-only one is warned of (it reads a recycled sample, which
        // stays mapped). `PyBuffer_FillInfo` takes a reference to `slf`, released with
        // the view.
        let status = unsafe {
            pyo3::ffi::PyBuffer_FillInfo(
                view,
                slf.as_ptr(),
                this.address.cast(),
                this.bytes as pyo3::ffi::Py_ssize_t,
                c_int::from(!this.writable),
                flags,
            )
        };
        if status != 0 {
            return Err(PyErr::fetch(slf.py()));
        }
        this.exports.set(this.exports.get() + 1);
        Ok(())
    }

    /// One view released.
    #[allow(unsafe_code)]
    unsafe fn __releasebuffer__(&self, _view: *mut pyo3::ffi::Py_buffer) {
        self.exports.set(self.exports.get().saturating_sub(1));
    }
}

/// Ends a call's buffers: later views are refused. A view of an input still held (a
/// stage that kept an array past the call) is said once: it sees whatever the sample
/// holds later. A writable view of the output still held ends the node: it would write
/// into a frame already sent.
fn close(points: &Bound<'_, Points>, warned: &mut bool) -> Result<(), BoxError> {
    let p = points.borrow();
    p.open.set(false);
    if p.exports.get() == 0 {
        return Ok(());
    }
    if p.writable {
        return Err(Fatal::new(
            "the stage kept a view of its output frame after the call returned (it would \
             write into a frame already sent); keep a copy instead (numpy.array(view))",
        )
        .into());
    }
    if !*warned {
        *warned = true;
        log(
            "warn",
            "the stage kept a view of a frame's points after the call returned: it will \
             see later frames' data; keep a copy instead (numpy.array(frame.points))",
        );
    }
    Ok(())
}

/// A Python stage: its object and the adapter's per-shape call.
struct PyStage {
    stage: Py<PyAny>,
    /// `lidarflow.FrameFailed`: a failed frame, counted; any other exception ends the node.
    frame_failed: Py<PyAny>,
    warned_kept_view: bool,
}

impl PyStage {
    /// A Python exception as the SDK's error: `FrameFailed` fails the frame, any other
    /// ends the node (its traceback logged).
    fn error(&self, py: Python<'_>, e: PyErr) -> BoxError {
        if e.value(py)
            .is_instance(self.frame_failed.bind(py))
            .unwrap_or(false)
        {
            return FrameFailure::new(e.value(py).to_string()).into();
        }
        log_traceback(py, &e);
        Fatal::new(describe(py, &e)).into()
    }

    /// Calls the stage's `method` through the adapter's `call`, with the frame's
    /// points and header (and the output's places and capacity), closing the buffers
    /// after; returns what it returned.
    fn call(
        &mut self,
        method: &str,
        input: Option<(&[Point], &node::FrameHeader)>,
        output: Option<&mut [Point]>,
    ) -> Result<Option<usize>, BoxError> {
        Python::attach(|py| {
            let no_points = Points::new(std::ptr::null_mut(), 0, false);
            let inbuf = match input {
                Some((points, _)) => Points::new(
                    points.as_ptr().cast_mut().cast(),
                    std::mem::size_of_val(points),
                    false,
                ),
                None => no_points,
            };
            let capacity = output.as_ref().map_or(0, |o| o.len());
            let outbuf = match output {
                Some(places) => Points::new(
                    places.as_mut_ptr().cast(),
                    std::mem::size_of_val(places),
                    true,
                ),
                None => Points::new(std::ptr::null_mut(), 0, true),
            };
            let inbuf = Bound::new(py, inbuf)?;
            let outbuf = Bound::new(py, outbuf)?;
            let header = input.map(|(_, h)| {
                (
                    h.sequence,
                    h.first_point_ns,
                    h.last_point_ns,
                    h.source_complete_ns,
                    h.flags,
                )
            });
            // The exception first: its traceback holds the stage's views until dropped.
            let result = self
                .stage
                .call_method1(py, method, (&inbuf, header, &outbuf, capacity, POINT_BYTES))
                .map_err(|e| self.error(py, e));
            close(&inbuf, &mut self.warned_kept_view)?;
            close(&outbuf, &mut self.warned_kept_view)?;
            let value = result?;
            if value.is_none(py) {
                return Ok(None);
            }
            let n: usize = value.extract(py).map_err(|e| self.error(py, e))?;
            Ok(Some(n.min(capacity)))
        })
    }
}

impl Build for PyStage {
    type Params = toml::Table;

    /// The stage class's `keys`, when it declares them: any other key of the node's
    /// table is reported at its line and column, with the closest key suggested.
    fn check(params: &toml::Table, check: &mut node::Check<'_, '_, '_, '_>) {
        let Some(job) = JOB.get() else {
            return;
        };
        let declared: Option<Vec<String>> = Python::attach(|py| {
            job.adapter
                .call_method0(py, "keys")
                .and_then(|keys| keys.extract(py))
                .ok()
                .flatten()
        });
        let Some(declared) = declared else {
            return;
        };
        let valid: Vec<&str> = declared.iter().map(String::as_str).collect();
        for key in params.keys() {
            if !valid.contains(&key.as_str()) {
                check.unknown_key(key, &valid);
            }
        }
    }

    /// `adapter.build(params)`: an exception here is the node's configuration error
    /// (exit status 2, the graph stops), as a mistyped key is.
    fn new(params: toml::Table, ctx: &mut Context) -> Result<Self, BoxError> {
        let _ = NODE.set(ctx.name().to_string());
        let job = JOB.get().ok_or("lidarflow.run() was not called")?;
        Python::attach(|py| {
            let params = toml_to_py(py, &toml::Value::Table(params))?;
            let stage =
                job.adapter
                    .call_method1(py, "build", (params,))
                    .map_err(|e| -> BoxError {
                        // A refused value (ValueError, KeyError, TypeError, lf.ConfigError)
                        // stops the graph with exit 2; anything else (a model server down)
                        // is a failure to start, restarted as the node's `restart` says.
                        let refused = e.is_instance_of::<pyo3::exceptions::PyValueError>(py)
                            || e.is_instance_of::<pyo3::exceptions::PyKeyError>(py)
                            || e.is_instance_of::<pyo3::exceptions::PyTypeError>(py);
                        if refused {
                            ConfigError::new(describe(py, &e)).into()
                        } else {
                            log_traceback(py, &e);
                            describe(py, &e).into()
                        }
                    })?;
            let frame_failed = job.adapter.getattr(py, "FrameFailed")?;
            Ok(Self {
                stage,
                frame_failed,
                warned_kept_view: false,
            })
        })
    }
}

impl node::Transform for PyStage {
    fn process(
        &mut self,
        _ctx: &mut Context,
        input: &Frame,
        output: &mut Output<'_>,
    ) -> Result<(), BoxError> {
        let header = *input.header();
        let written = self.call(
            "process",
            Some((input.points(), &header)),
            Some(output.spare_mut()),
        )?;
        output.commit(written.unwrap_or(0));
        Ok(())
    }

    fn finish(&mut self, _ctx: &mut Context) {
        self.finish_stage();
    }
}

impl node::Sink for PyStage {
    fn consume(&mut self, _ctx: &mut Context, input: &Frame) -> Result<(), BoxError> {
        let header = *input.header();
        self.call("consume", Some((input.points(), &header)), None)?;
        Ok(())
    }

    fn finish(&mut self, _ctx: &mut Context) {
        self.finish_stage();
    }
}

impl node::Source for PyStage {
    /// `produce(out)` writes the frame's points and returns how many to send it now;
    /// `None` sends nothing yet (the frame stays open), a negative number ends the source.
    fn produce(
        &mut self,
        ctx: &mut Context,
        frames: &mut Frames<'_>,
    ) -> Result<Produced, BoxError> {
        if frames.spare_mut().is_empty() && frames.max_points() > 0 {
            // No free sample (counted by the SDK): try again shortly with a new loan.
            frames.discard();
            ctx.nap(Duration::from_millis(10));
            return Ok(Produced::Continue);
        }
        match self.produce_frame(frames) {
            Err(e) if e.is::<FrameFailure>() => {
                ctx.frame_failed(&e);
                frames.discard();
                Ok(Produced::Continue)
            }
            produced => produced,
        }
    }

    fn finish(&mut self, _ctx: &mut Context) {
        self.finish_stage();
    }
}

impl PyStage {
    /// One call of the stage's `produce(out)` on the frame being filled.
    fn produce_frame(&mut self, frames: &mut Frames<'_>) -> Result<Produced, BoxError> {
        let sequence = frames.header_mut().sequence;
        let header = node::FrameHeader {
            sequence,
            ..node::FrameHeader::default()
        };
        let places = frames.spare_mut();
        let capacity = places.len();
        let written = Python::attach(|py| -> Result<Option<i64>, BoxError> {
            let outbuf = Bound::new(
                py,
                Points::new(
                    places.as_mut_ptr().cast(),
                    std::mem::size_of_val(places),
                    true,
                ),
            )?;
            let header = (header.sequence, 0u64, 0u64, 0u64, 0u32);
            let result = self
                .stage
                .call_method1(py, "produce", (&outbuf, header, places.len(), POINT_BYTES))
                .map_err(|e| self.error(py, e));
            close(&outbuf, &mut self.warned_kept_view)?;
            let value = result?;
            if value.is_none(py) {
                return Ok(None);
            }
            Ok(Some(value.extract(py).map_err(|e| self.error(py, e))?))
        })?;
        match written {
            None => Ok(Produced::Continue),
            Some(n) if n < 0 => Ok(Produced::End),
            Some(n) => {
                frames.commit((n as usize).min(capacity));
                let now = node::clock::realtime_ns();
                let header = frames.header_mut();
                header.first_point_ns = now;
                header.last_point_ns = now;
                Ok(Produced::Frame)
            }
        }
    }

    /// The stage's `finish()`; an exception is logged.
    fn finish_stage(&mut self) {
        Python::attach(|py| {
            if let Err(e) = self.stage.call_method0(py, "finish") {
                log("error", &describe(py, &e));
            }
        });
    }
}

/// An exception as one line: its type and text, and where it was raised
/// (`ValueError: ... (at stage.py:27, in __init__)`).
fn describe(py: Python<'_>, e: &PyErr) -> String {
    let text = e.to_string();
    match raised_at(py, e) {
        Some(at) => format!("{text} (at {at})"),
        None => text,
    }
}

/// `file:line, in function` of the traceback's innermost frame.
fn raised_at(py: Python<'_>, e: &PyErr) -> Option<String> {
    let mut frame = e.traceback(py)?.into_any();
    while let Ok(next) = frame.getattr("tb_next") {
        if next.is_none() {
            break;
        }
        frame = next;
    }
    let line: u32 = frame.getattr("tb_lineno").ok()?.extract().ok()?;
    let code = frame.getattr("tb_frame").ok()?.getattr("f_code").ok()?;
    let file: String = code.getattr("co_filename").ok()?.extract().ok()?;
    let function: String = code.getattr("co_name").ok()?.extract().ok()?;
    let file = std::path::Path::new(&file)
        .file_name()
        .map_or(file.clone(), |f| f.to_string_lossy().into_owned());
    Some(format!("{file}:{line}, in {function}"))
}

/// Logs an exception's whole traceback, one line each (a stage that ends the node).
fn log_traceback(py: Python<'_>, e: &PyErr) {
    let Some(traceback) = e.traceback(py).and_then(|t| t.format().ok()) else {
        return;
    };
    for line in traceback.lines() {
        log("error", line);
    }
}

/// A TOML value as the Python value a stage expects (a table as a dict).
fn toml_to_py(py: Python<'_>, value: &toml::Value) -> PyResult<Py<PyAny>> {
    Ok(match value {
        toml::Value::String(s) => s.into_pyobject(py)?.into_any().unbind(),
        toml::Value::Integer(i) => i.into_pyobject(py)?.into_any().unbind(),
        toml::Value::Float(f) => f.into_pyobject(py)?.into_any().unbind(),
        toml::Value::Boolean(b) => b.into_pyobject(py)?.to_owned().into_any().unbind(),
        toml::Value::Datetime(d) => d.to_string().into_pyobject(py)?.into_any().unbind(),
        toml::Value::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(toml_to_py(py, item)?)?;
            }
            list.into_any().unbind()
        }
        toml::Value::Table(table) => {
            let dict = PyDict::new(py);
            for (key, item) in table {
                dict.set_item(key, toml_to_py(py, item)?)?;
            }
            dict.into_any().unbind()
        }
    })
}

/// The extension module.
#[pymodule]
fn _lidarflow(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(nap, m)?)?;
    m.add_function(wrap_pyfunction!(stopping, m)?)?;
    m.add_function(wrap_pyfunction!(log, m)?)?;
    m.add("POINT_BYTES", POINT_BYTES)?;
    // The wire contract's point layout (`lidarflow_node::contract`), which the Python
    // side checks its `POINT_DTYPE` against at import.
    m.add("POINT_LAYOUT", node::contract::POINT_LAYOUT.to_vec())?;
    m.add("LABEL_GROUND", node::label::GROUND)?;
    m.add("LABEL_NOT_GROUND", node::label::NOT_GROUND)?;
    Ok(())
}
