//! Python bindings of the loopsieve engine: conversions and error mapping only; the logic
//! lives in the `loopsieve` crate.

mod convert;
mod errors;
mod geometry;
mod online;

use errors::to_py;
use loopsieve::graph::AnyGraph;
use loopsieve::io::{self, Format, ReadOptions};
use loopsieve::on_graph;
use loopsieve::params::{Kind, Range};
use loopsieve::pipeline::{self, Value};
use loopsieve::solve::IterationInfo;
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
    #[pyo3(signature = (dim, ids, poses, edge_from, edge_to, measurements, information, fixed, roles=None))]
    fn from_arrays(
        dim: usize,
        ids: PyReadonlyArray1<i64>,
        poses: PyReadonlyArray2<f64>,
        edge_from: PyReadonlyArray1<i64>,
        edge_to: PyReadonlyArray1<i64>,
        measurements: PyReadonlyArray2<f64>,
        information: PyReadonlyArray3<f64>,
        fixed: PyReadonlyArray1<i64>,
        roles: Option<PyReadonlyArray1<u8>>,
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
            roles.as_ref().map(|r| r.as_slice()).transpose()?,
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
        let (f, t) = convert::edge_ends(&self.inner, true);
        (f.into_pyarray(py), t.into_pyarray(py))
    }

    /// `(from, to)` of every edge as row indices of `poses()`.
    fn edge_indices<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, numpy::PyArray1<i64>>, Bound<'py, numpy::PyArray1<i64>>) {
        let (f, t) = convert::edge_ends(&self.inner, false);
        (f.into_pyarray(py), t.into_pyarray(py))
    }

    /// Every edge's role code: 0 odometry, 1 loop closure, 2 known inlier, 3 prior.
    fn roles<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<u8>> {
        convert::role_codes(&self.inner).into_pyarray(py)
    }

    /// Every edge's origin code: 0 plain, 1 pose prior, 2 position prior, 3 switchable (Vertigo),
    /// 4 max-mixture (Vertigo).
    fn origins<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<u8>> {
        convert::origin_codes(&self.inner).into_pyarray(py)
    }

    /// Vertigo's per-edge values: `(switch ids, values)`; switch id −1 when the edge has none;
    /// values columns: switch initial value, switch prior mean, switch prior information,
    /// max-mixture weight (NaN when absent).
    fn vertigo<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, numpy::PyArray1<i64>>, Bound<'py, numpy::PyArray2<f64>>) {
        let (ids, values) = convert::vertigo_arrays(&self.inner);
        (ids.into_pyarray(py), values.into_pyarray(py))
    }

    /// A copy with other role codes (one per edge).
    fn with_roles(&self, roles: PyReadonlyArray1<u8>) -> PyResult<Self> {
        Ok(PyGraph {
            inner: convert::with_roles(&self.inner, roles.as_slice()?).map_err(to_py)?,
        })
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
        pipeline::cost(&self.inner)
    }

    /// Per edge `eᵀΩe` at the current poses, in file order.
    fn edge_chi2<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f64>> {
        pipeline::edge_chi2(&self.inner).into_pyarray(py)
    }

    #[pyo3(signature = (path, format="g2o"))]
    fn write(&self, py: Python<'_>, path: PathBuf, format: &str) -> PyResult<()> {
        let fmt = Format::parse(format).map_err(to_py)?;
        py.detach(|| io::write_file(&self.inner, &path, fmt))
            .map_err(to_py)
    }

    #[pyo3(signature = (format="g2o"))]
    fn to_string(&self, format: &str) -> PyResult<String> {
        io::write_string(&self.inner, Format::parse(format).map_err(to_py)?).map_err(to_py)
    }

    /// The trajectory as TUM text (`t x y z qx qy qz qw`).
    #[pyo3(signature = (timestamps=None))]
    fn tum(&self, timestamps: Option<Vec<f64>>) -> PyResult<String> {
        io::tum_string(&self.inner, timestamps.as_deref()).map_err(to_py)
    }

    /// PCM's selection of loop closures (`loopsieve::pcm::select`) without a solve. Returns a dict:
    /// `loop_closures`, `odometry_chi2`, `odometry_consistent` (per loop closure), `kept` (edge
    /// indices), `clique_size`, `consistent_pairs`, `threshold`, `exact`, `work`, `work_budget`,
    /// `timings` (seconds: odometry, pairwise, clique, total).
    #[pyo3(signature = (confidence=0.99, time_budget=1.0))]
    fn pcm_select<'py>(
        &self,
        py: Python<'py>,
        confidence: f64,
        time_budget: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let params = loopsieve::select::pcm::PcmParams {
            confidence,
            time_budget,
        };
        let graph = &self.inner;
        let s = py
            .detach(|| on_graph!(graph, g => loopsieve::select::pcm::select(g, &params)))
            .map_err(to_py)?;
        let d = PyDict::new(py);
        d.set_item("loop_closures", s.loop_closures.into_pyarray(py))?;
        d.set_item("odometry_chi2", s.odometry_chi2.into_pyarray(py))?;
        d.set_item("odometry_consistent", s.odometry_consistent.into_pyarray(py))?;
        d.set_item("kept", s.kept.into_pyarray(py))?;
        d.set_item("clique_size", s.clique_size)?;
        d.set_item("consistent_pairs", s.consistent_pairs)?;
        d.set_item("threshold", s.threshold)?;
        d.set_item("exact", s.exact)?;
        d.set_item("work", s.work)?;
        d.set_item("work_budget", s.work_budget)?;
        let t = PyDict::new(py);
        t.set_item("odometry", s.timings.odometry)?;
        t.set_item("pairwise", s.timings.pairwise)?;
        t.set_item("clique", s.timings.clique)?;
        t.set_item("total", s.timings.total)?;
        d.set_item("timings", t)?;
        Ok(d)
    }

    /// Runs a registered method. `params` maps parameter names to bool, int, float or str (the
    /// engine checks names and values and fills in the defaults). Returns `(optimised graph,
    /// report dict)`; the report holds the per-edge `weights`, `basis` and `accepted` arrays, the
    /// `basis_kind` ("weight", "scale" or "switch") and every parameter used (`params`).
    #[pyo3(signature = (method, params, progress=None))]
    fn optimize<'py>(
        &self,
        py: Python<'py>,
        method: &str,
        params: &Bound<'py, PyDict>,
        progress: Option<Py<PyAny>>,
    ) -> PyResult<(Self, PyReport)> {
        let given = params
            .iter()
            .map(|(k, v)| Ok((k.extract::<String>()?, value_of(&v)?)))
            .collect::<PyResult<Vec<_>>>()?;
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
            pipeline::run(graph, method, &given, &mut cb)
        });
        if let Some(e) = raised {
            return Err(e);
        }
        report_of(py, out.map_err(to_py)?)
    }
}

/// An outcome as `(optimised graph, report)`.
pub(crate) fn report_of(py: Python<'_>, out: pipeline::Outcome) -> PyResult<(PyGraph, PyReport)> {
    let r = &out.report;
    let t = PyDict::new(py);
    t.set_item("setup", r.timings.setup)?;
    t.set_item("linearize", r.timings.linearize)?;
    t.set_item("factorize", r.timings.factorize)?;
    t.set_item("solve", r.timings.solve)?;
    t.set_item("evaluate", r.timings.evaluate)?;
    t.set_item("reanalyze", r.timings.reanalyze)?;
    t.set_item("total", r.timings.total)?;
    let diagnostics = match out.diagnostics.as_ref().and_then(|d| d.tests()) {
        Some(diag) => Some(diagnostics_dict(py, diag)?.unbind()),
        None => None,
    };
    let calibration = match &out.calibration {
        Some(c) => Some(calibration_dict(py, c)?.unbind()),
        None => None,
    };
    let report = PyReport {
        initial_cost: r.initial_cost,
        cost: r.final_cost,
        iterations: r.iterations,
        factorizations: r.factorizations,
        rejected_steps: r.rejected_steps,
        converged: r.converged,
        termination: r.termination.clone(),
        system_dim: r.system_dim,
        hessian_nnz: r.hessian_nnz,
        factor_nnz: r.factor_nnz,
        reanalyses: r.reanalyses,
        refinement_rounds: r.refinement_rounds,
        pruned_peak: r.pruned_peak,
        factor_flops_peak: r.factor_flops_peak,
        factor_threads: r.factor_threads,
        timings: t.unbind(),
        params: params_dict(py, &out.params)?.unbind(),
        basis_kind: out.basis_kind.name(),
        weights: out.weights.into_pyarray(py).unbind(),
        basis: out.basis.into_pyarray(py).unbind(),
        accepted: out.accepted.into_pyarray(py).unbind(),
        diagnostics,
        calibration,
    };
    Ok((PyGraph { inner: out.graph }, report))
}

/// What a method's run reports (Python's `loopsieve.Result` is built from it).
#[pyclass(module = "loopsieve._core", name = "Report", frozen, get_all)]
pub(crate) struct PyReport {
    initial_cost: f64,
    cost: f64,
    iterations: usize,
    /// Numeric factorisations (steps near the optimum may reuse one).
    factorizations: usize,
    rejected_steps: usize,
    converged: bool,
    termination: String,
    system_dim: usize,
    hessian_nnz: usize,
    factor_nnz: usize,
    /// Structure analyses after the first (pruned loop closures leaving or re-entering it).
    reanalyses: usize,
    /// Conjugate-gradient rounds of the steps taken with loop closures out of the structure.
    refinement_rounds: usize,
    /// Most loop closures out of the factor's structure at once (0 without pruning).
    pruned_peak: usize,
    /// The largest estimated operation count of one numeric factorisation, and the most threads
    /// one used.
    factor_flops_peak: f64,
    factor_threads: usize,
    /// Seconds: setup, linearize, factorize, solve, evaluate, reanalyze, total.
    timings: Py<PyDict>,
    /// Every parameter used, defaults filled in.
    params: Py<PyDict>,
    basis_kind: &'static str,
    weights: Py<numpy::PyArray1<f64>>,
    basis: Py<numpy::PyArray1<f64>>,
    accepted: Py<numpy::PyArray1<bool>>,
    /// cps / ofcc: per-loop-closure tests, clusters, threshold, stage times.
    diagnostics: Option<Py<PyDict>>,
    /// A back-end method's information calibration: `variance_factors`, `scale`.
    calibration: Option<Py<PyDict>>,
}

/// CPS's and OFCC's diagnostics as a dict of numpy arrays and lists (edge and vertex indices are
/// 0-based positions in the graph).
fn diagnostics_dict<'py>(py: Python<'py>, g: &pipeline::TestDiagnostics) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let col = |f: &dyn Fn(&pipeline::LcDiagnostics) -> f64| g.lcs.iter().map(f).collect::<Vec<f64>>();
    let edges: Vec<u64> = g.lcs.iter().map(|l| l.edge as u64).collect();
    let clusters: Vec<i64> = g.lcs.iter().map(|l| l.cluster.map_or(-1, |c| c as i64)).collect();
    let tests: Vec<u64> = g.lcs.iter().map(|l| l.test as u64).collect();
    let passed: Vec<bool> = g.lcs.iter().map(|l| l.passed).collect();
    let classes: Vec<&str> = g
        .lcs
        .iter()
        .map(|l| match (l.cluster, l.class) {
            (None, _) => "",
            (Some(_), Some(c)) => c.name(),
            (Some(_), None) => "rejected",
        })
        .collect();
    d.set_item("lc_edge", edges.into_pyarray(py))?;
    d.set_item("lc_cluster", clusters.into_pyarray(py))?;
    d.set_item("lc_class", classes)?;
    d.set_item("lc_test", tests.into_pyarray(py))?;
    d.set_item("lc_ofc", col(&|l| l.ofc).into_pyarray(py))?;
    d.set_item("lc_score", col(&|l| l.score).into_pyarray(py))?;
    d.set_item("lc_passed", passed.into_pyarray(py))?;
    d.set_item(
        "lc_switch",
        col(&|l| l.switch.unwrap_or(f64::NAN)).into_pyarray(py),
    )?;
    let cl = pyo3::types::PyList::empty(py);
    for c in &g.clusters {
        let e = PyDict::new(py);
        let members: Vec<u64> = c.members.iter().map(|&k| k as u64).collect();
        e.set_item("members", members.into_pyarray(py))?;
        e.set_item("class", c.class.name())?;
        e.set_item("survivors", c.survivors)?;
        e.set_item("a_low", c.a_low)?;
        e.set_item("a_high", c.a_high)?;
        e.set_item("b_low", c.b_low)?;
        e.set_item("b_high", c.b_high)?;
        cl.append(e)?;
    }
    d.set_item("clusters", cl)?;
    d.set_item("threshold", g.threshold)?;
    let st = PyDict::new(py);
    for (name, s) in &g.stage_seconds {
        st.set_item(*name, *s)?;
    }
    d.set_item("stage_seconds", st)?;
    d.set_item("test_steps", g.test_steps)?;
    d.set_item("test_factorizations", g.test_factorizations)?;
    d.set_item("test_folds", g.test_folds)?;
    d.set_item("test_rechecks", g.test_rechecks)?;
    d.set_item("cluster_factors", g.cluster_factors)?;
    if let Some((fill, off)) = g.start_off {
        d.set_item("start_off_fill", fill)?;
        d.set_item("start_off", off)?;
    }
    if let Some(v) = &g.verification {
        let e = PyDict::new(py);
        e.set_item("threshold", v.threshold)?;
        e.set_item("chosen", v.answers[v.chosen].name)?;
        let answers = pyo3::types::PyList::empty(py);
        for a in &v.answers {
            let r = PyDict::new(py);
            r.set_item("name", a.name)?;
            r.set_item("truncated_cost", a.cost)?;
            r.set_item("accepted", a.accepted)?;
            r.set_item("differs", a.differs)?;
            r.set_item("admitted", a.admitted)?;
            r.set_item("demoted", a.demoted)?;
            r.set_item("solves", a.solves)?;
            r.set_item("converged", a.converged)?;
            answers.append(r)?;
        }
        e.set_item("answers", answers)?;
        if let Some(ds) = &v.descent {
            let r = PyDict::new(py);
            r.set_item("truncated_cost_before", ds.cost_before)?;
            r.set_item("removed", ds.removed.clone())?;
            r.set_item("tried", ds.tried)?;
            r.set_item("solves", ds.solves)?;
            e.set_item("descent", r)?;
        }
        d.set_item("verification", e)?;
    }
    if let Some(c) = &g.calibration {
        d.set_item("calibration", calibration_dict(py, c)?)?;
    }
    Ok(d)
}

/// An information calibration as `{variance_factors, scale}`.
fn calibration_dict<'py>(py: Python<'py>, c: &pipeline::Calibration) -> PyResult<Bound<'py, PyDict>> {
    let e = PyDict::new(py);
    e.set_item("variance_factors", c.variance_factors.clone())?;
    e.set_item("scale", c.scale)?;
    Ok(e)
}

/// A Python parameter value (bool before int: a Python bool is an int).
pub(crate) fn value_of(v: &Bound<'_, PyAny>) -> PyResult<Value> {
    if let Ok(b) = v.cast::<pyo3::types::PyBool>() {
        return Ok(Value::Bool(b.is_true()));
    }
    if let Ok(i) = v.cast::<pyo3::types::PyInt>() {
        return Ok(match i.extract::<i64>() {
            Ok(i) => Value::Int(i),
            Err(_) => Value::Str(i.to_string()),
        });
    }
    if let Ok(x) = v.extract::<f64>() {
        return Ok(Value::Float(x));
    }
    if let Ok(s) = v.extract::<String>() {
        return Ok(Value::Str(s));
    }
    Err(to_py(loopsieve::Error::Parameter(format!(
        "a parameter value must be a bool, int, float or str, got {}",
        v.get_type().name()?
    ))))
}

/// A synthetic Manhattan-world graph (`loopsieve::generate`): `(graph, truth)` with the true
/// poses as an (N, 3) or (N, 7) array in vertex order.
#[pyfunction]
#[pyo3(signature = (world, poses, dim, seed, step, sigma_xy, sigma_theta_deg, loop_probability, min_separation))]
#[allow(clippy::too_many_arguments)]
fn generate<'py>(
    py: Python<'py>,
    world: &str,
    poses: usize,
    dim: usize,
    seed: u64,
    step: f64,
    sigma_xy: f64,
    sigma_theta_deg: f64,
    loop_probability: f64,
    min_separation: usize,
) -> PyResult<(PyGraph, Bound<'py, numpy::PyArray2<f64>>)> {
    let params = loopsieve::generate::GenerateParams {
        world: loopsieve::generate::World::parse(world).map_err(to_py)?,
        poses,
        dim,
        seed,
        step,
        sigma_xy,
        sigma_theta_deg,
        loop_probability,
        min_separation,
    };
    let g = py
        .detach(|| loopsieve::generate::generate(&params))
        .map_err(to_py)?;
    let width = if dim == 2 { 3 } else { 7 };
    let mut a = numpy::ndarray::Array2::<f64>::zeros((g.truth.len(), width));
    for (k, row) in g.truth.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            a[[k, j]] = *v;
        }
    }
    Ok((PyGraph { inner: g.graph }, a.into_pyarray(py)))
}

/// A TUM trajectory file as an (N, 8) array `t x y z qx qy qz qw` (unit quaternions, w ≥ 0, as
/// the reader normalises them).
#[pyfunction]
fn read_tum<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
    let rows = py.detach(|| io::read_tum_file(&path)).map_err(to_py)?;
    let mut a = numpy::ndarray::Array2::<f64>::zeros((rows.len(), 8));
    for (k, (t, p)) in rows.iter().enumerate() {
        a[[k, 0]] = *t;
        for (j, v) in p.to_xyz_quat().iter().enumerate() {
            a[[k, j + 1]] = *v;
        }
    }
    Ok(a.into_pyarray(py))
}

/// The inverse of every pose row (N, 3) or (N, 7).
#[pyfunction]
fn invert_poses<'py>(
    py: Python<'py>,
    rows: PyReadonlyArray2<f64>,
) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
    Ok(geometry::invert(rows.as_array()).map_err(to_py)?.into_pyarray(py))
}

/// `a[k] ∘ b[k]` for pose rows (N, 3) or (N, 7); a single row on either side is used for all.
#[pyfunction]
fn compose_poses<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<f64>,
    b: PyReadonlyArray2<f64>,
) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
    Ok(geometry::compose(a.as_array(), b.as_array())
        .map_err(to_py)?
        .into_pyarray(py))
}

/// The `p`-quantile of the χ² distribution with `dof` degrees of freedom (the engine's
/// `stats::chi2_quantile`, as gnc, pcm and cps use it); a `ParameterError` outside
/// `0 < p < 1`, `dof > 0`.
#[pyfunction]
fn chi2_quantile(p: f64, dof: f64) -> PyResult<f64> {
    loopsieve::stats::chi2_quantile(p, dof).ok_or_else(|| {
        to_py(loopsieve::Error::Parameter(format!(
            "a χ² quantile needs 0 < p < 1 and dof > 0, got p = {p}, dof = {dof}"
        )))
    })
}

/// The CDF of the χ² distribution with `dof` degrees of freedom at `x`.
#[pyfunction]
fn chi2_cdf(x: f64, dof: f64) -> f64 {
    loopsieve::stats::chi2_cdf(x, dof)
}

/// The rotation matrices (N, 2, 2) or (N, 3, 3) of pose rows.
#[pyfunction]
fn rotation_matrices<'py>(
    py: Python<'py>,
    rows: PyReadonlyArray2<f64>,
) -> PyResult<Bound<'py, numpy::PyArray3<f64>>> {
    Ok(geometry::rotations(rows.as_array())
        .map_err(to_py)?
        .into_pyarray(py))
}

/// The yaw of every pose row.
#[pyfunction]
fn yaw_of<'py>(py: Python<'py>, rows: PyReadonlyArray2<f64>) -> PyResult<Bound<'py, numpy::PyArray1<f64>>> {
    Ok(geometry::yaw(rows.as_array()).map_err(to_py)?.into_pyarray(py))
}

/// Quaternions (N, 4) `qx qy qz qw` of rows `roll pitch yaw`.
/// `qx qy qz qw` (w ≥ 0) of (N, 3, 3) rotation matrices (checked to be rotations by the caller).
#[pyfunction]
fn quaternions_from_matrices<'py>(
    py: Python<'py>,
    matrices: numpy::PyReadonlyArray3<f64>,
) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
    Ok(geometry::quaternions_from_matrices(matrices.as_array())
        .map_err(to_py)?
        .into_pyarray(py))
}

#[pyfunction]
fn quaternions_from_rpy<'py>(
    py: Python<'py>,
    rows: PyReadonlyArray2<f64>,
) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
    Ok(geometry::quaternions_from_rpy(rows.as_array())
        .map_err(to_py)?
        .into_pyarray(py))
}

/// Writes `data` to `path` atomically (a temporary file beside it, flushed, renamed over it):
/// a kill at any moment leaves the old file or the new one.
#[pyfunction]
fn write_atomic(py: Python<'_>, path: PathBuf, data: &[u8]) -> PyResult<()> {
    py.detach(|| io::write_atomic(&path, data)).map_err(to_py)
}

/// Writes every `(path, data)` so that no target changes unless all could be written (each to a
/// flushed temporary file first, then all renamed); see `io::write_all_atomic`.
#[pyfunction]
fn write_all_atomic(py: Python<'_>, files: Vec<(PathBuf, Vec<u8>)>) -> PyResult<()> {
    py.detach(|| {
        let refs: Vec<(&std::path::Path, &[u8])> =
            files.iter().map(|(p, t)| (p.as_path(), t.as_slice())).collect();
        io::write_all_atomic(&refs)
    })
    .map_err(to_py)
}

/// Angles wrapped to (−π, π] (the engine's rule).
#[pyfunction]
fn wrap_angles<'py>(
    py: Python<'py>,
    angles: PyReadonlyArray1<f64>,
) -> PyResult<Bound<'py, numpy::PyArray1<f64>>> {
    let a = angles.as_slice()?;
    Ok(a.iter()
        .map(|&x| loopsieve::geometry::wrap_angle(x))
        .collect::<Vec<f64>>()
        .into_pyarray(py))
}

/// Resolved parameter values as a dict (registry order).
fn params_dict<'py>(py: Python<'py>, params: &pipeline::Params) -> PyResult<Bound<'py, PyDict>> {
    let p = PyDict::new(py);
    for (name, v) in &params.values {
        match v {
            Value::Bool(b) => p.set_item(name, *b)?,
            Value::Int(i) => p.set_item(name, *i)?,
            Value::Float(x) => p.set_item(name, *x)?,
            Value::Str(s) => p.set_item(name, s)?,
        }
    }
    Ok(p)
}

/// Every parameter of `method` with `given` (values or text, as from a command line) parsed
/// and checked against the registry and the defaults filled in: a dict in registry order.
#[pyfunction]
fn resolve_params<'py>(
    py: Python<'py>,
    method: &str,
    given: &Bound<'py, PyDict>,
) -> PyResult<Bound<'py, PyDict>> {
    let given = given
        .iter()
        .map(|(k, v)| Ok((k.extract::<String>()?, value_of(&v)?)))
        .collect::<PyResult<Vec<_>>>()?;
    let params = pipeline::params(method, &given).map_err(to_py)?;
    params_dict(py, &params)
}

/// Documentation of every registered method: a list of dicts.
#[pyfunction]
fn method_docs(py: Python<'_>) -> PyResult<Vec<Bound<'_, PyDict>>> {
    pipeline::registry()
        .into_iter()
        .map(|m| {
            let d = PyDict::new(py);
            d.set_item("name", m.name)?;
            d.set_item("summary", m.summary)?;
            d.set_item("reference", m.reference)?;
            d.set_item("verdict", m.verdict)?;
            let params = m
                .params
                .iter()
                .map(|p| {
                    let e = PyDict::new(py);
                    e.set_item("name", p.name)?;
                    e.set_item("unit", p.unit)?;
                    e.set_item("default", p.default)?;
                    e.set_item("help", p.help)?;
                    let kind = match p.kind {
                        Kind::Bool => "bool",
                        Kind::Count => "count",
                        Kind::Float => "float",
                        Kind::Choice(_) => "choice",
                    };
                    e.set_item("kind", kind)?;
                    if let Kind::Choice(names) = p.kind {
                        e.set_item("choices", names.to_vec())?;
                    }
                    if p.range != Range::Any {
                        e.set_item("range", p.range.describe())?;
                    }
                    Ok(e)
                })
                .collect::<PyResult<Vec<_>>>()?;
            d.set_item("params", params)?;
            Ok(d)
        })
        .collect()
}

/// Sets the threads of the large numeric factorisations (0: automatic).
#[pyfunction]
fn set_threads(n: usize) {
    loopsieve::solve::linear::set_threads(n)
}

/// The threads the large numeric factorisations use.
#[pyfunction]
fn threads() -> usize {
    loopsieve::solve::linear::threads()
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyGraph>()?;
    m.add_class::<PyReport>()?;
    m.add_class::<online::PyOnline>()?;
    m.add_function(wrap_pyfunction!(online::replay, m)?)?;
    m.add_function(wrap_pyfunction!(method_docs, m)?)?;
    m.add_function(wrap_pyfunction!(resolve_params, m)?)?;
    m.add_function(wrap_pyfunction!(read_tum, m)?)?;
    m.add_function(wrap_pyfunction!(write_atomic, m)?)?;
    m.add_function(wrap_pyfunction!(write_all_atomic, m)?)?;
    m.add_function(wrap_pyfunction!(generate, m)?)?;
    m.add_function(wrap_pyfunction!(set_threads, m)?)?;
    m.add_function(wrap_pyfunction!(threads, m)?)?;
    m.add_function(wrap_pyfunction!(invert_poses, m)?)?;
    m.add_function(wrap_pyfunction!(compose_poses, m)?)?;
    m.add_function(wrap_pyfunction!(chi2_quantile, m)?)?;
    m.add_function(wrap_pyfunction!(chi2_cdf, m)?)?;
    m.add_function(wrap_pyfunction!(wrap_angles, m)?)?;
    m.add_function(wrap_pyfunction!(rotation_matrices, m)?)?;
    m.add_function(wrap_pyfunction!(yaw_of, m)?)?;
    m.add_function(wrap_pyfunction!(quaternions_from_rpy, m)?)?;
    m.add_function(wrap_pyfunction!(quaternions_from_matrices, m)?)?;
    errors::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("UPDATE_ITERATIONS", loopsieve::online::Online::UPDATE_ITERATIONS)?;
    Ok(())
}
