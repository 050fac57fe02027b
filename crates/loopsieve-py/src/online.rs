//! `loopsieve._core.Online` (an online session) and `replay`: conversions only; the logic is
//! `loopsieve::online`.

use crate::errors::to_py;
use crate::{report_of, value_of, PyGraph, PyReport};
use loopsieve::online::{self, Online, ReplayStep};
use loopsieve::pipeline::Value;
use numpy::{IntoPyArray, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;

fn given(params: &Bound<'_, PyDict>) -> PyResult<Vec<(String, Value)>> {
    params
        .iter()
        .map(|(k, v)| Ok((k.extract::<String>()?, value_of(&v)?)))
        .collect()
}

/// A D×D array row by row (logical order, whatever the memory layout).
fn flat2(a: &PyReadonlyArray2<'_, f64>) -> Vec<f64> {
    a.as_array().iter().copied().collect()
}

/// What `Online.update` returns: solved, seconds, iterations, judged and flipped edge indices.
type UpdateTuple = (bool, f64, usize, Vec<usize>, Vec<usize>, bool);

#[pyclass(module = "loopsieve._core", name = "Online")]
pub struct PyOnline {
    inner: Online,
}

#[pymethods]
impl PyOnline {
    #[new]
    #[pyo3(signature = (dim, method, params, update_iterations=Online::UPDATE_ITERATIONS))]
    fn new(dim: usize, method: &str, params: &Bound<'_, PyDict>, update_iterations: usize) -> PyResult<Self> {
        let mut inner = Online::new(dim, method, &given(params)?).map_err(to_py)?;
        inner.set_update_iterations(update_iterations);
        Ok(PyOnline { inner })
    }

    fn add_pose(&mut self, id: i64, pose: Vec<f64>) -> PyResult<usize> {
        self.inner.add_pose(id, &pose).map_err(to_py)
    }

    fn fix(&mut self, id: i64) -> PyResult<()> {
        self.inner.fix(id).map_err(to_py)
    }

    fn add_odometry(
        &mut self,
        from: i64,
        to: i64,
        measurement: Vec<f64>,
        information: PyReadonlyArray2<'_, f64>,
    ) -> PyResult<usize> {
        self.inner
            .add_odometry(from, to, &measurement, &flat2(&information))
            .map_err(to_py)
    }

    #[pyo3(signature = (from, to, measurement, information, known_inlier=false))]
    fn add_loop_closure(
        &mut self,
        from: i64,
        to: i64,
        measurement: Vec<f64>,
        information: PyReadonlyArray2<'_, f64>,
        known_inlier: bool,
    ) -> PyResult<usize> {
        self.inner
            .add_loop_closure(from, to, &measurement, &flat2(&information), known_inlier)
            .map_err(to_py)
    }

    fn add_loop_closures(
        &mut self,
        from: PyReadonlyArray1<'_, i64>,
        to: PyReadonlyArray1<'_, i64>,
        measurements: PyReadonlyArray2<'_, f64>,
        information: PyReadonlyArray3<'_, f64>,
    ) -> PyResult<usize> {
        let f: Vec<i64> = from.as_array().iter().copied().collect();
        let t: Vec<i64> = to.as_array().iter().copied().collect();
        let z: Vec<f64> = measurements.as_array().iter().copied().collect();
        let i: Vec<f64> = information.as_array().iter().copied().collect();
        self.inner.add_loop_closures(&f, &t, &z, &i).map_err(to_py)
    }

    fn add_prior(
        &mut self,
        id: i64,
        measurement: Vec<f64>,
        information: PyReadonlyArray2<'_, f64>,
    ) -> PyResult<usize> {
        self.inner
            .add_prior(id, &measurement, &flat2(&information))
            .map_err(to_py)
    }

    /// `(solved, seconds, iterations, judged edge indices, flipped edge indices, converged)`.
    fn update(&mut self, py: Python<'_>) -> PyResult<UpdateTuple> {
        let inner = &mut self.inner;
        let u = py.detach(|| inner.update()).map_err(to_py)?;
        Ok((
            u.solved,
            u.seconds,
            u.iterations,
            u.judged,
            u.flipped,
            u.converged,
        ))
    }

    /// `(graph, report)` of everything so far, as `Graph.optimize` gives.
    fn result(&mut self, py: Python<'_>) -> PyResult<(PyGraph, PyReport)> {
        let inner = &mut self.inner;
        let out = py.detach(|| inner.result()).map_err(to_py)?;
        report_of(py, out)
    }

    fn graph(&self) -> PyGraph {
        PyGraph {
            inner: self.inner.graph().clone(),
        }
    }

    /// Per edge: 1 accepted, 0 rejected, −1 not judged (yet, or never: odometry, priors).
    fn verdicts<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<i8>> {
        let v: Vec<i8> = self
            .inner
            .verdicts()
            .iter()
            .map(|v| match v {
                None => -1,
                Some(true) => 1,
                Some(false) => 0,
            })
            .collect();
        v.into_pyarray(py)
    }

    #[getter]
    fn num_poses(&self) -> usize {
        self.inner.graph().num_poses()
    }

    #[getter]
    fn num_edges(&self) -> usize {
        self.inner.graph().num_edges()
    }

    #[getter]
    fn updates(&self) -> usize {
        self.inner.updates
    }

    #[getter]
    fn solves(&self) -> usize {
        self.inner.solves
    }

    #[getter]
    fn basin_restarts(&self) -> usize {
        self.inner.basin_restarts
    }

    #[getter]
    fn fresh_wins(&self) -> usize {
        self.inner.fresh_wins
    }

    #[getter]
    fn method(&self) -> String {
        self.inner.method().to_string()
    }
}

/// What [`replay`] returns: the final graph and report, the per-update arrays, the final check's
/// seconds, and the session's solves, basin restarts and fresh-start wins.
type ReplayOut<'py> = (PyGraph, PyReport, Bound<'py, PyDict>, f64, usize, usize, usize);

/// Replays `graph` into an online session (`loopsieve::online::replay`). `progress(poses, total)`
/// is called after every update (False stops). Returns `(graph, report, steps, final_seconds,
/// solves, basin_restarts, fresh_wins)`; `steps` maps `pose`, `poses`, `edges`, `loop_closures`,
/// `solved`, `seconds`, `iterations`, `judged`, `flips` to arrays (one entry per update) and
/// `flipped_step`, `flipped_edge` to the flips (update index, file edge index).
#[pyfunction]
#[pyo3(signature = (graph, method, params, every=1, progress=None, update_iterations=Online::UPDATE_ITERATIONS))]
pub fn replay<'py>(
    py: Python<'py>,
    graph: &PyGraph,
    method: &str,
    params: &Bound<'py, PyDict>,
    every: usize,
    progress: Option<Py<PyAny>>,
    update_iterations: usize,
) -> PyResult<ReplayOut<'py>> {
    let given = given(params)?;
    let total = graph.inner.num_poses();
    let mut raised: Option<PyErr> = None;
    let g = &graph.inner;
    let out = py.detach(|| {
        let mut cb = |s: &ReplayStep| -> bool {
            Python::attach(|py| {
                if let Err(e) = py.check_signals() {
                    raised = Some(e);
                    return false;
                }
                let Some(f) = &progress else { return true };
                match f.call1(py, (s.poses, total)) {
                    Ok(v) => !v.bind(py).is(pyo3::types::PyBool::new(py, false)),
                    Err(e) => {
                        raised = Some(e);
                        false
                    }
                }
            })
        };
        online::replay(g, method, &given, every, update_iterations, &mut cb)
    });
    if let Some(e) = raised {
        return Err(e);
    }
    let r = out.map_err(to_py)?;
    let d = PyDict::new(py);
    let col = |f: &dyn Fn(&ReplayStep) -> f64| r.steps.iter().map(f).collect::<Vec<f64>>();
    let icol = |f: &dyn Fn(&ReplayStep) -> i64| r.steps.iter().map(f).collect::<Vec<i64>>();
    d.set_item("pose", icol(&|s| s.pose).into_pyarray(py))?;
    d.set_item("poses", icol(&|s| s.poses as i64).into_pyarray(py))?;
    d.set_item("edges", icol(&|s| s.edges as i64).into_pyarray(py))?;
    d.set_item(
        "loop_closures",
        icol(&|s| s.loop_closures as i64).into_pyarray(py),
    )?;
    let bcol = |f: &dyn Fn(&ReplayStep) -> bool| r.steps.iter().map(f).collect::<Vec<bool>>();
    d.set_item("solved", bcol(&|s| s.solved).into_pyarray(py))?;
    d.set_item("converged", bcol(&|s| s.converged).into_pyarray(py))?;
    d.set_item("seconds", col(&|s| s.seconds).into_pyarray(py))?;
    d.set_item("iterations", icol(&|s| s.iterations as i64).into_pyarray(py))?;
    d.set_item("judged", icol(&|s| s.judged as i64).into_pyarray(py))?;
    d.set_item("flips", icol(&|s| s.flipped.len() as i64).into_pyarray(py))?;
    let (mut fs, mut fe) = (Vec::new(), Vec::new());
    for (i, s) in r.steps.iter().enumerate() {
        for &k in &s.flipped {
            fs.push(i as i64);
            fe.push(k as i64);
        }
    }
    d.set_item("flipped_step", fs.into_pyarray(py))?;
    d.set_item("flipped_edge", fe.into_pyarray(py))?;
    let (final_seconds, solves, restarts, wins) = (r.final_seconds, r.solves, r.basin_restarts, r.fresh_wins);
    let (g, rep) = report_of(py, r.outcome)?;
    Ok((g, rep, d, final_seconds, solves, restarts, wins))
}
