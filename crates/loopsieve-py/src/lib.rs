//! Python bindings of the loopsieve engine: conversions and error mapping only; the logic
//! lives in the `loopsieve` crate.

mod convert;
mod errors;

use errors::to_py;
use loopsieve::graph::AnyGraph;
use loopsieve::io::{self, Format, ReadOptions};
use loopsieve::methods;
use loopsieve::solve::{Algorithm, IterationInfo, Options};
use numpy::{IntoPyArray, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

fn format_of(name: Option<&str>) -> PyResult<Option<Format>> {
    name.map(|n| Format::parse(n).map_err(to_py)).transpose()
}

/// A pose graph held by the engine. Python wraps it in `loopsieve.PoseGraph`.
#[pyclass(module = "loopsieve._core", name = "Graph", frozen)]
struct PyGraph {
    inner: AnyGraph,
}

#[pymethods]
impl PyGraph {
    /// Reads a g2o or TORO file. Returns `(graph, warnings, initialized)`.
    #[staticmethod]
    #[pyo3(signature = (path, format=None, skip_unknown=false, repair_information=false))]
    fn read(
        py: Python<'_>,
        path: PathBuf,
        format: Option<&str>,
        skip_unknown: bool,
        repair_information: bool,
    ) -> PyResult<(Self, Vec<String>, bool)> {
        let fmt = format_of(format)?;
        let opts = ReadOptions {
            skip_unknown,
            repair_information,
        };
        let r = py.detach(|| io::read_file(&path, fmt, &opts)).map_err(to_py)?;
        Ok((PyGraph { inner: r.graph }, r.warnings, r.initialized))
    }

    /// Builds a graph from arrays; edges name vertices by id.
    #[staticmethod]
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (dim, ids, poses, edge_from, edge_to, measurements, information, fixed))]
    fn from_arrays(
        dim: usize,
        ids: PyReadonlyArray1<i64>,
        poses: PyReadonlyArray2<f64>,
        edge_from: PyReadonlyArray1<i64>,
        edge_to: PyReadonlyArray1<i64>,
        measurements: PyReadonlyArray2<f64>,
        information: PyReadonlyArray3<f64>,
        fixed: PyReadonlyArray1<i64>,
    ) -> PyResult<Self> {
        let g = convert::from_arrays(
            dim,
            ids.as_slice()?,
            poses.as_array(),
            edge_from.as_slice()?,
            edge_to.as_slice()?,
            measurements.as_array(),
            information.as_array(),
            fixed.as_slice()?,
        )
        .map_err(to_py)?;
        Ok(PyGraph { inner: g })
    }

    #[getter]
    fn dim(&self) -> usize {
        self.inner.dimension()
    }
    #[getter]
    fn num_poses(&self) -> usize {
        self.inner.num_poses()
    }
    #[getter]
    fn num_edges(&self) -> usize {
        self.inner.num_edges()
    }
    fn ids<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<i64>> {
        convert::ids_of(&self.inner).to_vec().into_pyarray(py)
    }
    fn fixed<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<i64>> {
        convert::fixed_of(&self.inner).into_pyarray(py)
    }
    fn poses<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray2<f64>> {
        convert::poses_array(&self.inner).into_pyarray(py)
    }
    fn measurements<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray2<f64>> {
        convert::measurements_array(&self.inner).into_pyarray(py)
    }
    fn information<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray3<f64>> {
        convert::information_array(&self.inner).into_pyarray(py)
    }
    /// `(from ids, to ids)`.
    fn edges<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, numpy::PyArray1<i64>>, Bound<'py, numpy::PyArray1<i64>>) {
        let (f, t) = convert::edge_ids(&self.inner);
        (f.into_pyarray(py), t.into_pyarray(py))
    }

    /// A copy with other poses (rows as in `poses()`).
    fn with_poses(&self, poses: PyReadonlyArray2<f64>) -> PyResult<Self> {
        Ok(PyGraph {
            inner: convert::with_poses(&self.inner, poses.as_array()).map_err(to_py)?,
        })
    }

    /// A copy whose poses are recomputed by the spanning-tree initialisation.
    /// Returns `(graph, loop_closures_used, segments)`.
    fn initialized(&self) -> PyResult<(Self, usize, usize)> {
        let mut g = self.inner.clone();
        let r = match &mut g {
            AnyGraph::Planar(g) => loopsieve::init::spanning_tree(g),
            AnyGraph::Spatial(g) => loopsieve::init::spanning_tree(g),
        }
        .map_err(to_py)?;
        Ok((PyGraph { inner: g }, r.loop_closures_used, r.segments))
    }

    /// χ² cost (g2o convention, Σ eᵀΩe) at the current poses.
    fn cost(&self) -> f64 {
        methods::cost(&self.inner)
    }

    #[pyo3(signature = (path, format="g2o"))]
    fn write(&self, py: Python<'_>, path: PathBuf, format: &str) -> PyResult<()> {
        let fmt = Format::parse(format).map_err(to_py)?;
        py.detach(|| io::write_file(&self.inner, &path, fmt))
            .map_err(to_py)
    }

    #[pyo3(signature = (format="g2o"))]
    fn to_string(&self, format: &str) -> PyResult<String> {
        Ok(io::write_string(
            &self.inner,
            Format::parse(format).map_err(to_py)?,
        ))
    }

    /// The trajectory as TUM text (`t x y z qx qy qz qw`).
    #[pyo3(signature = (timestamps=None))]
    fn tum(&self, timestamps: Option<Vec<f64>>) -> PyResult<String> {
        io::tum_string(&self.inner, timestamps.as_deref()).map_err(to_py)
    }

    /// Plain least squares. Returns `(optimised graph, report dict, weights)`.
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (solver="auto", max_iterations=100, relative_cost_tolerance=1e-10, step_tolerance=1e-10,
                        initial_lambda=1e-5, fixed_iterations=false, gn_grace_iterations=5, progress=None))]
    fn optimize_l2<'py>(
        &self,
        py: Python<'py>,
        solver: &str,
        max_iterations: usize,
        relative_cost_tolerance: f64,
        step_tolerance: f64,
        initial_lambda: f64,
        fixed_iterations: bool,
        gn_grace_iterations: usize,
        progress: Option<Py<PyAny>>,
    ) -> PyResult<(Self, Bound<'py, PyDict>, Bound<'py, numpy::PyArray1<f64>>)> {
        let opts = Options {
            algorithm: Algorithm::parse(solver).map_err(to_py)?,
            max_iterations,
            relative_cost_tolerance,
            step_tolerance,
            initial_lambda,
            fixed_iterations,
            gn_grace_iterations,
        };
        let graph = &self.inner;
        // An exception in the callback (or a Ctrl-C, checked every iteration) stops the solve
        // and is raised again here.
        let mut raised: Option<PyErr> = None;
        let out = py.detach(|| {
            let mut cb = |info: &IterationInfo| -> bool {
                Python::attach(|py| {
                    if let Err(e) = py.check_signals() {
                        raised = Some(e);
                        return false;
                    }
                    let Some(f) = &progress else { return true };
                    match f.call1(py, (info.iteration, info.cost, info.lambda, info.step_norm)) {
                        Ok(v) => !v.bind(py).is(pyo3::types::PyBool::new(py, false)),
                        Err(e) => {
                            raised = Some(e);
                            false
                        }
                    }
                })
            };
            methods::least_squares(graph, &opts, &mut cb)
        });
        if let Some(e) = raised {
            return Err(e);
        }
        let out = out.map_err(to_py)?;
        let r = &out.report;
        let d = PyDict::new(py);
        d.set_item("initial_cost", r.initial_cost)?;
        d.set_item("cost", r.final_cost)?;
        d.set_item("iterations", r.iterations)?;
        d.set_item("rejected_steps", r.rejected_steps)?;
        d.set_item("converged", r.converged)?;
        d.set_item("termination", &r.termination)?;
        d.set_item("system_dim", r.system_dim)?;
        d.set_item("hessian_nnz", r.hessian_nnz)?;
        d.set_item("factor_nnz", r.factor_nnz)?;
        let t = PyDict::new(py);
        t.set_item("setup", r.timings.setup)?;
        t.set_item("linearize", r.timings.linearize)?;
        t.set_item("factorize", r.timings.factorize)?;
        t.set_item("solve", r.timings.solve)?;
        t.set_item("evaluate", r.timings.evaluate)?;
        t.set_item("total", r.timings.total)?;
        d.set_item("timings", t)?;
        Ok((PyGraph { inner: out.graph }, d, out.weights.into_pyarray(py)))
    }
}

/// Documentation of every registered method: a list of dicts.
#[pyfunction]
fn method_docs(py: Python<'_>) -> PyResult<Vec<Bound<'_, PyDict>>> {
    methods::registry()
        .into_iter()
        .map(|m| {
            let d = PyDict::new(py);
            d.set_item("name", m.name)?;
            d.set_item("summary", m.summary)?;
            d.set_item("reference", m.reference)?;
            let params = m
                .params
                .iter()
                .map(|p| {
                    let e = PyDict::new(py);
                    e.set_item("name", p.name)?;
                    e.set_item("unit", p.unit)?;
                    e.set_item("default", p.default)?;
                    e.set_item("help", p.help)?;
                    Ok(e)
                })
                .collect::<PyResult<Vec<_>>>()?;
            d.set_item("params", params)?;
            Ok(d)
        })
        .collect()
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyGraph>()?;
    m.add_function(wrap_pyfunction!(method_docs, m)?)?;
    errors::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
