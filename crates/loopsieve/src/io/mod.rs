//! File formats: g2o (2D/3D), TORO (2D/3D), TUM trajectories.
//!
//! Reading goes through one line-oriented parser shared by all formats: every line is split
//! with [`str::split_ascii_whitespace`] after removing a `#…` comment; the first token is the
//! tag, and the format module ([`g2o`] or [`toro`]) turns the remaining tokens into a
//! record. The records are assembled into a [`crate::PoseGraph`] with the checks listed on
//! [`read_str`]. Every failure is an [`Error::Parse`] naming the file and the 1-based line
//! (line 0 for the file as a whole); nothing in a file makes the reader panic.
//!
//! Writing uses Rust's shortest round-trip representation of `f64` (`{}`), so that reading
//! a written g2o file (or a 2D TORO file) gives back the same graph bit for bit.

pub mod g2o;
pub mod toro;
pub mod tum;

use crate::geometry::{Matrix, Pose, SE2, SE3};
use crate::graph::{AnyGraph, Edge, PoseGraph};
use crate::{Error, Result};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use std::collections::HashMap;
use std::path::Path;

/// A pose-graph file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// g2o: `VERTEX_SE2`/`EDGE_SE2`, `VERTEX_SE3:QUAT`/`EDGE_SE3:QUAT`, `FIX`.
    G2o,
    /// TORO: `VERTEX2`/`EDGE2` (also `VERTEX`/`EDGE`), `VERTEX3`/`EDGE3`.
    Toro,
}

impl Format {
    /// The format a file name suggests: `.graph` is TORO, anything else g2o.
    pub fn from_path(path: &Path) -> Format {
        match path.extension().and_then(|e| e.to_str()) {
            Some(ext) if ext.eq_ignore_ascii_case("graph") => Format::Toro,
            _ => Format::G2o,
        }
    }

    /// `"g2o"` or `"toro"` (case-insensitive).
    pub fn parse(name: &str) -> Result<Format> {
        let n = name.trim();
        if n.eq_ignore_ascii_case("g2o") {
            Ok(Format::G2o)
        } else if n.eq_ignore_ascii_case("toro") {
            Ok(Format::Toro)
        } else {
            Err(Error::Parameter(format!(
                "unknown file format `{name}`; expected `g2o` or `toro`"
            )))
        }
    }

    /// `"g2o"` or `"toro"` (what [`Format::parse`] accepts).
    pub fn name(self) -> &'static str {
        match self {
            Format::G2o => "g2o",
            Format::Toro => "toro",
        }
    }

    /// `"g2o"` or `"TORO"`, for messages.
    fn title(self) -> &'static str {
        match self {
            Format::G2o => "g2o",
            Format::Toro => "TORO",
        }
    }
}

/// Options of [`read_file`] and [`read_str`].
#[derive(Clone, Debug, Default)]
pub struct ReadOptions {
    /// Skip lines with an unknown (or known but unsupported) tag with a warning instead of
    /// failing. Default `false`: such a line is an error.
    pub skip_unknown: bool,
    /// Replace an information matrix that is not symmetric positive definite by its
    /// diagonal (when the diagonal is positive) with a warning, instead of failing.
    /// Default `false`. The bundled `cubicle` graph needs it: in 5021 of its edges the
    /// planar cross terms sit in the (z, roll) and (z, pitch) slots.
    pub repair_information: bool,
}

/// The result of reading a file.
#[derive(Clone, Debug)]
pub struct ReadReport {
    pub graph: AnyGraph,
    /// Non-fatal findings, each `path:line: …` (e.g. `path:12: skipped unknown tag FOO`).
    pub warnings: Vec<String>,
    /// True when the file had no vertex lines and the poses were initialised with
    /// [`crate::init::spanning_tree`] (from identity) instead of read.
    pub initialized: bool,
}

/// Reads a pose-graph file. `format: None` decides by the tags in the file (see
/// [`read_str`]) and falls back to the extension ([`Format::from_path`]).
pub fn read_file(path: &Path, format: Option<Format>, opts: &ReadOptions) -> Result<ReadReport> {
    let label = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| Error::Io {
        path: label.clone(),
        message: format!("cannot read the file: {e}"),
    })?;
    let text = match String::from_utf8(bytes) {
        Ok(t) => t,
        Err(e) => {
            let upto = e.utf8_error().valid_up_to();
            let bytes = e.as_bytes();
            let line = 1 + bytes[..upto].iter().filter(|&&b| b == b'\n').count();
            return Err(Error::Parse {
                path: label,
                line,
                message: format!(
                    "invalid UTF-8 (byte {} of the file); expected a plain-text pose-graph file",
                    upto + 1
                ),
            });
        }
    };
    read_str(&text, &label, format, opts)
}

/// Reads a pose graph from text; `label` is the path used in messages (and, when `format`
/// is `None` and no tag decides the format, its extension chooses it).
///
/// Format detection by content: the first line whose tag is one of `VERTEX_SE2`,
/// `EDGE_SE2`, `VERTEX_SE3:QUAT`, `EDGE_SE3:QUAT` (or a Vertigo extension tag) makes the
/// file g2o; `VERTEX2`, `EDGE2`, `VERTEX3`, `EDGE3`, `VERTEX`, `EDGE` make it TORO.
///
/// The graph: vertices may come in any order and are stored sorted by id, edges keep the
/// file's order, `FIX id…` lines fill [`PoseGraph::fixed`]. A file without any vertex line
/// gets a vertex (identity) for every id its edges use, and the poses are then initialised
/// along a spanning tree ([`ReadReport::initialized`]).
///
/// Errors (each with file and line): unknown tag (unless [`ReadOptions::skip_unknown`]),
/// Vertigo robust-extension tags (not supported), wrong field count, a field that is not a
/// number or not finite, an id that is not an integer (or beyond ±2⁵³), a duplicate vertex
/// id, an edge to a vertex no vertex line defines (when the file has vertex lines), a
/// self-loop edge, an information matrix that is not symmetric positive definite, a zero
/// quaternion, 2D and 3D lines in one file, `FIX` of an unknown vertex, and a file with no
/// vertices or edges (line 0).
pub fn read_str(text: &str, label: &str, format: Option<Format>, opts: &ReadOptions) -> Result<ReadReport> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let format =
        format.unwrap_or_else(|| detect_format(text).unwrap_or_else(|| Format::from_path(Path::new(label))));
    let mut reader = Reader::new(label, format, opts);
    for (k, raw) in text.lines().enumerate() {
        reader.line(k + 1, raw)?;
    }
    reader.finish()
}

/// The whole graph in `format`: vertices (by id), `FIX` lines, then the edges in order.
pub fn write_string(graph: &AnyGraph, format: Format) -> String {
    let mut out = String::with_capacity(64 + 120 * graph.num_poses() + 260 * graph.num_edges());
    match format {
        Format::G2o => g2o::write(graph, &mut out),
        Format::Toro => toro::write(graph, &mut out),
    }
    out
}

/// Writes [`write_string`] to `path`.
pub fn write_file(graph: &AnyGraph, path: &Path, format: Format) -> Result<()> {
    std::fs::write(path, write_string(graph, format)).map_err(|e| Error::Io {
        path: path.display().to_string(),
        message: format!("cannot write the file: {e}"),
    })
}

/// The poses as a TUM trajectory, one `t x y z qx qy qz qw` line per pose in id order. `t`
/// is the vertex id unless `timestamps` (one per pose, finite) is given; 2D poses become
/// `z = 0` with a yaw quaternion.
pub fn tum_string(graph: &AnyGraph, timestamps: Option<&[f64]>) -> Result<String> {
    tum::tum_string(graph, timestamps)
}

/// Reads a TUM trajectory (`t x y z qx qy qz qw` per line; `#` comments); `label` names the
/// source in messages.
pub fn read_tum(text: &str, label: &str) -> Result<Vec<(f64, SE3)>> {
    tum::read_tum(text, label)
}

/// One warning summarising the information matrices replaced by their diagonals.
fn note_repairs(warnings: &mut Vec<String>, path: &str, lines: Vec<usize>) {
    if lines.is_empty() {
        return;
    }
    let shown: Vec<String> = lines.iter().take(5).map(|l| l.to_string()).collect();
    warnings.push(format!(
        "{path}: replaced {} information matrices that were not positive definite by their diagonals \
         (lines {}{})",
        lines.len(),
        shown.join(", "),
        if lines.len() > 5 { ", …" } else { "" }
    ));
}

// ---------------------------------------------------------------------------------------
// Shared parsing machinery
// ---------------------------------------------------------------------------------------

/// Ids beyond this magnitude are refused: they could not be written exactly as TUM
/// timestamps (and overflow-prone arithmetic on ids, such as `id + 1`, stays safe).
pub const MAX_ID: i64 = 1 << 53;

/// Tags of Vertigo's robust extensions: known, deliberately unsupported.
const VERTIGO_TAGS: [&str; 5] = [
    "VERTEX_SWITCH",
    "EDGE_SWITCH_PRIOR",
    "EDGE_SE2_SWITCHABLE",
    "EDGE_SE3_SWITCHABLE",
    "EDGE_SE2_MAXMIX",
];

/// The line without its `#…` comment.
#[inline]
pub(crate) fn strip_comment(line: &str) -> &str {
    match line.find('#') {
        Some(k) => &line[..k],
        None => line,
    }
}

fn detect_format(text: &str) -> Option<Format> {
    for line in text.lines() {
        let Some(tag) = strip_comment(line).split_ascii_whitespace().next() else {
            continue;
        };
        if g2o::is_tag(tag) || VERTIGO_TAGS.contains(&tag) {
            return Some(Format::G2o);
        }
        if toro::is_tag(tag) {
            return Some(Format::Toro);
        }
    }
    None
}

/// Where a line comes from, for messages.
#[derive(Clone, Copy)]
pub(crate) struct Ctx<'a> {
    pub path: &'a str,
    pub line: usize,
}

impl Ctx<'_> {
    pub fn err(&self, message: impl Into<String>) -> Error {
        Error::Parse {
            path: self.path.to_string(),
            line: self.line,
            message: message.into(),
        }
    }
}

/// The value tokens of one line (after the tag), with typed accessors that report the
/// field by number and name.
pub(crate) struct Fields<'a> {
    pub ctx: Ctx<'a>,
    pub tag: &'a str,
    /// The first (at most 40) value tokens.
    pub toks: &'a [&'a str],
    /// The number of value tokens on the line.
    pub count: usize,
}

impl Fields<'_> {
    /// Fails unless there are exactly `layout.len()` fields; `layout` names them.
    pub fn expect(&self, layout: &[&str]) -> Result<()> {
        if self.count == layout.len() {
            return Ok(());
        }
        Err(self.ctx.err(format!(
            "expected {} fields for {}, got {} ({} {})",
            layout.len(),
            self.tag,
            self.count,
            self.tag,
            layout.join(" ")
        )))
    }

    fn what(&self, k: usize, name: &str) -> String {
        if self.tag.is_empty() {
            format!("field {} ({name})", k + 1)
        } else {
            format!("field {} ({name}) of {}", k + 1, self.tag)
        }
    }

    /// Field `k` (0-based, after the tag) as a finite number.
    pub fn num(&self, k: usize, name: &str) -> Result<f64> {
        let tok = self.toks[k];
        match tok.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(_) => Err(self.ctx.err(format!(
                "{} is `{tok}`, which is not finite; expected a finite number",
                self.what(k, name)
            ))),
            Err(_) => Err(self.ctx.err(format!(
                "{} is `{tok}`, which is not a number; expected a decimal number",
                self.what(k, name)
            ))),
        }
    }

    /// Fields `start..start+N` as numbers named by `names`.
    pub fn nums<const N: usize>(&self, start: usize, names: &[&str; N]) -> Result<[f64; N]> {
        let mut out = [0.0; N];
        for (j, name) in names.iter().enumerate() {
            out[j] = self.num(start + j, name)?;
        }
        Ok(out)
    }

    /// Field `k` as a vertex id: an integer of magnitude at most 2⁵³.
    pub fn id(&self, k: usize, name: &str) -> Result<i64> {
        self.id_token(k, self.toks[k], name)
    }

    /// Token `tok`, field `k`, as a vertex id.
    fn id_token(&self, k: usize, tok: &str, name: &str) -> Result<i64> {
        match tok.parse::<i64>() {
            Ok(v) if (-MAX_ID..=MAX_ID).contains(&v) => Ok(v),
            Ok(_) => Err(self.ctx.err(format!(
                "{} is `{tok}`, which is too large; expected a vertex id of magnitude at most 2^53",
                self.what(k, name)
            ))),
            Err(_) => Err(self.ctx.err(format!(
                "{} is `{tok}`, which is not an integer; expected an integer vertex id",
                self.what(k, name)
            ))),
        }
    }

    /// Fields `start..start+T` as the upper triangle of a symmetric `D×D` matrix whose
    /// entry `(r, c)` (r ≤ c) is the field `start + order(r, c)`; `names` gives the field
    /// names in file order.
    pub fn symmetric<const D: usize>(
        &self,
        start: usize,
        names: &[&str],
        slot: impl Fn(usize, usize) -> usize,
    ) -> Result<Matrix<D>> {
        let mut m = Matrix::<D>::zeros();
        for r in 0..D {
            for c in r..D {
                let j = slot(r, c);
                let v = self.num(start + j, names[j])?;
                m[(r, c)] = v;
                m[(c, r)] = v;
            }
        }
        Ok(m)
    }

    /// A unit quaternion from the fields `qx qy qz qw` at `start..start+4` (see
    /// [`unit_quaternion`]).
    pub fn quaternion(&self, start: usize, names: &[&str; 4]) -> Result<UnitQuaternion<f64>> {
        let q = self.nums(start, names)?;
        unit_quaternion(q).map_err(|norm| {
            self.ctx.err(format!(
                "quaternion ({}) of {} = ({} {} {} {}) has norm {norm:e}, which is (nearly) zero; \
                 expected a unit quaternion qx qy qz qw",
                names.join(" "),
                if self.tag.is_empty() { "the pose" } else { self.tag },
                q[0],
                q[1],
                q[2],
                q[3]
            ))
        })
    }
}

/// Name tables for the upper triangle of an information matrix, row by row.
pub(crate) const INFO3_NAMES: [&str; 6] = ["I11", "I12", "I13", "I22", "I23", "I33"];
pub(crate) const INFO6_NAMES: [&str; 21] = [
    "I11", "I12", "I13", "I14", "I15", "I16", "I22", "I23", "I24", "I25", "I26", "I33", "I34", "I35", "I36",
    "I44", "I45", "I46", "I55", "I56", "I66",
];

/// Position of entry `(r, c)`, `r ≤ c`, in the row-by-row upper triangle of a `d×d` matrix.
#[inline]
pub(crate) fn upper_index(d: usize, r: usize, c: usize) -> usize {
    r * d - r * (r + 1) / 2 + c
}

/// Normalises `(qx, qy, qz, qw)`. A quaternion already unit to within 1e-14 in squared norm
/// is kept bit for bit (so that writing and re-reading a graph is exact); any other is
/// scaled by its largest component first (no overflow) and normalised through
/// [`SE3::from_xyz_quat`]. Fails with the norm when it is below 1e-9.
pub fn unit_quaternion(q: [f64; 4]) -> std::result::Result<UnitQuaternion<f64>, f64> {
    let n2 = q.iter().map(|v| v * v).sum::<f64>();
    if (n2 - 1.0).abs() <= 1e-14 {
        return Ok(UnitQuaternion::new_unchecked(Quaternion::new(
            q[3], q[0], q[1], q[2],
        )));
    }
    let m = q.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let s = if m > 0.0 { q.map(|v| v / m) } else { q };
    let norm = m * s.iter().map(|v| v * v).sum::<f64>().sqrt();
    if norm.is_nan() || norm < 1e-9 {
        return Err(norm);
    }
    Ok(SE3::from_xyz_quat([0.0, 0.0, 0.0, s[0], s[1], s[2], s[3]]).rot)
}

/// True when `m` is symmetric and its Cholesky factorisation (of `m` scaled by its largest
/// entry, so that no product overflows) has only positive finite pivots.
pub fn is_spd<const D: usize>(m: &Matrix<D>) -> bool {
    let scale = m.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    if !(scale > 0.0 && scale.is_finite()) {
        return false;
    }
    let mut l = [[0.0f64; D]; D];
    for i in 0..D {
        for j in 0..=i {
            if m[(i, j)] != m[(j, i)] {
                return false;
            }
            let s = m[(i, j)] / scale - l[i][..j].iter().zip(&l[j][..j]).map(|(a, b)| a * b).sum::<f64>();
            if i == j {
                if !(s > 0.0 && s.is_finite()) {
                    return false;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    true
}

/// One parsed line. (It lives only while its line is handled, so the size of the 3D edge
/// variant does not matter.)
#[allow(clippy::large_enum_variant)]
pub(crate) enum Record {
    Vertex2 {
        id: i64,
        pose: SE2,
    },
    Vertex3 {
        id: i64,
        pose: SE3,
    },
    Edge2 {
        from: i64,
        to: i64,
        z: SE2,
        info: Matrix<3>,
    },
    Edge3 {
        from: i64,
        to: i64,
        z: SE3,
        info: Matrix<6>,
    },
}

/// Vertices and edges of one dimension, as read (ids, not yet indices).
struct Builder<P, const D: usize> {
    vertices: Vec<(i64, P)>,
    /// First line of every vertex id (duplicate detection).
    vertex_line: HashMap<i64, usize>,
    edges: Vec<(i64, i64, P, Matrix<D>)>,
    edge_lines: Vec<usize>,
    vertex_tag: &'static str,
    repair: bool,
    /// Lines whose information matrix was replaced by its diagonal.
    repaired: Vec<usize>,
}

impl<P: Pose<D>, const D: usize> Builder<P, D> {
    fn new(vertex_tag: &'static str, repair: bool) -> Self {
        Builder {
            vertices: Vec::new(),
            vertex_line: HashMap::new(),
            edges: Vec::new(),
            edge_lines: Vec::new(),
            vertex_tag,
            repair,
            repaired: Vec::new(),
        }
    }

    fn vertex(&mut self, ctx: Ctx, id: i64, pose: P) -> Result<()> {
        if let Some(&first) = self.vertex_line.get(&id) {
            return Err(ctx.err(format!(
                "duplicate vertex id {id}: it was first defined on line {first}; expected every vertex id once"
            )));
        }
        self.vertex_line.insert(id, ctx.line);
        self.vertices.push((id, pose));
        Ok(())
    }

    fn edge(&mut self, ctx: Ctx, tag: &str, from: i64, to: i64, z: P, mut info: Matrix<D>) -> Result<()> {
        if from == to {
            return Err(ctx.err(format!(
                "self-loop edge {from} → {to} ({tag}); expected an edge between two different vertices"
            )));
        }
        if !is_spd(&info) {
            let diagonal = Matrix::<D>::from_diagonal(&info.diagonal());
            if self.repair && is_spd(&diagonal) {
                info = diagonal;
                self.repaired.push(ctx.line);
            } else {
                return Err(ctx.err(format!(
                    "information matrix of edge {from} → {to} ({tag}) is not symmetric positive definite \
                     (its Cholesky factorisation fails); expected an SPD information matrix{}",
                    if self.repair {
                        ""
                    } else {
                        " (the repair_information option, CLI --repair-information, replaces such a \
                         matrix by its diagonal)"
                    }
                )));
            }
        }
        self.edges.push((from, to, z, info));
        self.edge_lines.push(ctx.line);
        Ok(())
    }

    /// The graph, and whether its poses were initialised (no vertex lines).
    fn finish(self, path: &str, fixes: &[(i64, usize)]) -> Result<(PoseGraph<P, D>, bool)> {
        let Builder {
            mut vertices,
            edges,
            edge_lines,
            vertex_tag,
            ..
        } = self;
        let initialize = vertices.is_empty();
        let mut graph = PoseGraph::<P, D>::new();
        if initialize {
            let mut ids: Vec<i64> = edges.iter().flat_map(|e| [e.0, e.1]).collect();
            ids.sort_unstable();
            ids.dedup();
            graph.poses = vec![P::identity(); ids.len()];
            graph.ids = ids;
        } else {
            vertices.sort_unstable_by_key(|v| v.0);
            graph.ids = vertices.iter().map(|v| v.0).collect();
            graph.poses = vertices.into_iter().map(|v| v.1).collect();
        }
        graph.edges.reserve_exact(edges.len());
        for ((from, to, z, info), line) in edges.into_iter().zip(edge_lines) {
            let index = |id: i64| {
                graph.ids.binary_search(&id).map_err(|_| {
                    Ctx { path, line }.err(format!(
                        "edge {from} → {to} refers to vertex {id}, which no {vertex_tag} line defines; \
                         expected every edge endpoint to be a vertex of the file"
                    ))
                })
            };
            let (f, t) = (index(from)?, index(to)?);
            graph.edges.push(Edge::new(f, t, z, info));
        }
        for &(id, line) in fixes {
            let k = graph.ids.binary_search(&id).map_err(|_| {
                Ctx { path, line }.err(format!(
                    "FIX {id}: there is no vertex with id {id}; expected the id of a vertex of the file"
                ))
            })?;
            if !graph.fixed.contains(&k) {
                graph.fixed.push(k);
            }
        }
        if initialize {
            let ctx = Ctx { path, line: 0 };
            crate::init::spanning_tree(&mut graph).map_err(|e| {
                ctx.err(format!(
                    "the file has no vertex lines and its poses cannot be initialised: {e}"
                ))
            })?;
            if let Some(k) = graph
                .poses
                .iter()
                .position(|p| p.position().iter().any(|v| !v.is_finite()))
            {
                return Err(ctx.err(format!(
                    "the file has no vertex lines and initialising its poses from the edges gives a \
                     non-finite pose for vertex {}; expected measurements of a sane magnitude",
                    graph.ids[k]
                )));
            }
        }
        Ok((graph, initialize))
    }
}

enum Body {
    Empty,
    Planar(Builder<SE2, 3>),
    Spatial(Builder<SE3, 6>),
}

/// Warnings printed individually per skipped tag before they are only counted.
const WARNINGS_PER_TAG: usize = 10;

struct Reader<'a> {
    path: &'a str,
    format: Format,
    opts: &'a ReadOptions,
    body: Body,
    /// Line and tag of the first vertex/edge line (it fixed the dimension).
    first: (usize, String),
    fixes: Vec<(i64, usize)>,
    warnings: Vec<String>,
    /// Skipped lines per tag, in order of first appearance.
    skipped: Vec<(String, usize)>,
}

impl<'a> Reader<'a> {
    fn new(path: &'a str, format: Format, opts: &'a ReadOptions) -> Self {
        Reader {
            path,
            format,
            opts,
            body: Body::Empty,
            first: (0, String::new()),
            fixes: Vec::new(),
            warnings: Vec::new(),
            skipped: Vec::new(),
        }
    }

    fn line(&mut self, line: usize, raw: &str) -> Result<()> {
        let ctx = Ctx {
            path: self.path,
            line,
        };
        let mut toks = strip_comment(raw).split_ascii_whitespace();
        let Some(tag) = toks.next() else { return Ok(()) };
        // The longest line (EDGE_SE3:QUAT / EDGE3) has 30 values; collect a few more so that
        // the field count in a message is right, without allocating per line.
        let mut buf = [""; 40];
        let mut n = 0;
        for t in toks {
            if n < buf.len() {
                buf[n] = t;
            }
            n += 1;
        }
        let fields = Fields {
            ctx,
            tag,
            toks: &buf[..n.min(buf.len())],
            count: n,
        };
        if tag == "FIX" {
            if n == 0 {
                return Err(ctx.err("expected at least 1 field for FIX, got 0 (FIX id…)"));
            }
            for (k, tok) in strip_comment(raw).split_ascii_whitespace().skip(1).enumerate() {
                let id = fields.id_token(k, tok, "vertex id")?;
                self.fixes.push((id, line));
            }
            return Ok(());
        }
        let record = match self.format {
            Format::G2o => g2o::parse(&fields)?,
            Format::Toro => toro::parse(&fields)?,
        };
        let Some(record) = record else {
            return self.unknown(ctx, tag);
        };
        self.add(ctx, tag, record)
    }

    fn unknown(&mut self, ctx: Ctx, tag: &str) -> Result<()> {
        let vertigo = VERTIGO_TAGS.contains(&tag);
        let (other, other_is_tag) = match self.format {
            Format::G2o => (Format::Toro, toro::is_tag(tag)),
            Format::Toro => (Format::G2o, g2o::is_tag(tag)),
        };
        if !self.opts.skip_unknown {
            let message = if vertigo {
                format!(
                    "{tag} is a tag of Vertigo's robust extensions (switchable constraints / max-mixtures), \
                     which this reader does not support; expected plain pose-graph lines (remove the \
                     robust-extension lines or read with skip_unknown)"
                )
            } else if other_is_tag {
                format!(
                    "unknown tag {tag} for a {} file ({tag} is a {} tag; mixing formats in one file is not \
                     supported); expected one of {} or FIX",
                    self.format.title(),
                    other.title(),
                    self.expected_tags()
                )
            } else {
                format!(
                    "unknown tag {tag}; expected one of {} or FIX (or read with skip_unknown to skip such lines)",
                    self.expected_tags()
                )
            };
            return Err(ctx.err(message));
        }
        let count = match self.skipped.iter_mut().find(|(t, _)| t == tag) {
            Some((_, c)) => {
                *c += 1;
                *c
            }
            None => {
                self.skipped.push((tag.to_string(), 1));
                1
            }
        };
        if count <= WARNINGS_PER_TAG {
            let what = if vertigo {
                format!("skipped {tag} (Vertigo robust extension, not supported; the line is ignored)")
            } else {
                format!("skipped unknown tag {tag}")
            };
            self.warnings.push(format!("{}:{}: {what}", ctx.path, ctx.line));
        }
        Ok(())
    }

    fn expected_tags(&self) -> &'static str {
        match self.format {
            Format::G2o => "VERTEX_SE2, EDGE_SE2, VERTEX_SE3:QUAT, EDGE_SE3:QUAT",
            Format::Toro => "VERTEX2, EDGE2, VERTEX, EDGE, VERTEX3, EDGE3",
        }
    }

    fn add(&mut self, ctx: Ctx, tag: &str, record: Record) -> Result<()> {
        let planar = matches!(record, Record::Vertex2 { .. } | Record::Edge2 { .. });
        if let Body::Empty = self.body {
            let repair = self.opts.repair_information;
            self.first = (ctx.line, tag.to_string());
            self.body = match (self.format, planar) {
                (Format::G2o, true) => Body::Planar(Builder::new("VERTEX_SE2", repair)),
                (Format::G2o, false) => Body::Spatial(Builder::new("VERTEX_SE3:QUAT", repair)),
                (Format::Toro, true) => Body::Planar(Builder::new("VERTEX2", repair)),
                (Format::Toro, false) => Body::Spatial(Builder::new("VERTEX3", repair)),
            };
        }
        match (&mut self.body, record) {
            (Body::Planar(b), Record::Vertex2 { id, pose }) => b.vertex(ctx, id, pose),
            (Body::Planar(b), Record::Edge2 { from, to, z, info }) => b.edge(ctx, tag, from, to, z, info),
            (Body::Spatial(b), Record::Vertex3 { id, pose }) => b.vertex(ctx, id, pose),
            (Body::Spatial(b), Record::Edge3 { from, to, z, info }) => b.edge(ctx, tag, from, to, z, info),
            _ => {
                let (this, that) = if planar { ("2D", "3D") } else { ("3D", "2D") };
                Err(ctx.err(format!(
                    "mixed 2D and 3D lines: {tag} is {this}, but line {} ({}) made the file {that}; \
                     expected all vertex and edge lines of one dimension",
                    self.first.0, self.first.1
                )))
            }
        }
    }

    fn finish(self) -> Result<ReadReport> {
        let Reader {
            path,
            body,
            fixes,
            mut warnings,
            skipped,
            ..
        } = self;
        for (tag, count) in &skipped {
            if *count > WARNINGS_PER_TAG {
                warnings.push(format!(
                    "{path}: skipped {} more lines with tag {tag} (only the first {WARNINGS_PER_TAG} are listed)",
                    count - WARNINGS_PER_TAG
                ));
            }
        }
        let (graph, initialized) = match body {
            Body::Empty => {
                let skipped_lines: usize = skipped.iter().map(|s| s.1).sum();
                let note = if skipped_lines > 0 {
                    format!(" ({skipped_lines} lines with unsupported tags were skipped)")
                } else {
                    String::new()
                };
                return Err(Ctx { path, line: 0 }.err(format!(
                    "no vertices or edges{note}; expected a pose-graph file with vertex and/or edge lines"
                )));
            }
            Body::Planar(mut b) => {
                note_repairs(&mut warnings, path, std::mem::take(&mut b.repaired));
                let (g, init) = b.finish(path, &fixes)?;
                (AnyGraph::Planar(g), init)
            }
            Body::Spatial(mut b) => {
                note_repairs(&mut warnings, path, std::mem::take(&mut b.repaired));
                let (g, init) = b.finish(path, &fixes)?;
                (AnyGraph::Spatial(g), init)
            }
        };
        Ok(ReadReport {
            graph,
            warnings,
            initialized,
        })
    }
}

// ---------------------------------------------------------------------------------------
// Shared writing helpers
// ---------------------------------------------------------------------------------------

/// Appends ` v` for each value (shortest round-trip representation).
pub(crate) fn push_values(out: &mut String, values: &[f64]) {
    use std::fmt::Write;
    for v in values {
        let _ = write!(out, " {v}");
    }
}

/// A 3D pose's yaw quaternion for a planar angle.
pub(crate) fn yaw_quaternion(theta: f64) -> UnitQuaternion<f64> {
    let (s, c) = (0.5 * theta).sin_cos();
    UnitQuaternion::new_unchecked(Quaternion::new(c, 0.0, 0.0, s))
}

/// The `FIX` lines of a graph (one id per line).
pub(crate) fn push_fixed(out: &mut String, ids: &[i64], fixed: &[usize]) {
    use std::fmt::Write;
    for &k in fixed {
        let _ = writeln!(out, "FIX {}", ids[k]);
    }
}

/// The translation of a 3D pose as an array.
#[inline]
pub(crate) fn xyz(t: &Vector3<f64>) -> [f64; 3] {
    [t[0], t[1], t[2]]
}

#[cfg(test)]
pub(crate) mod testutil {
    //! Random graphs for the round-trip tests.
    use crate::geometry::testutil::Rng;
    use crate::geometry::{Matrix, SE2, SE3};
    use crate::graph::{Edge, Graph2, Graph3, PoseGraph};
    use nalgebra::{Quaternion, UnitQuaternion, Vector3};
    use std::f64::consts::PI;

    /// A random SPD matrix with non-zero off-diagonal entries of assorted magnitudes.
    pub fn random_spd<const D: usize>(rng: &mut Rng) -> Matrix<D> {
        let a = Matrix::<D>::from_fn(|_, _| rng.uniform(-2.0, 2.0));
        let scale = 10f64.powf(rng.uniform(-3.0, 5.0));
        (a * a.transpose() + Matrix::<D>::identity() * 0.1) * scale
    }

    pub fn random_quaternion(rng: &mut Rng) -> UnitQuaternion<f64> {
        loop {
            let q = Quaternion::new(
                rng.uniform(-1.0, 1.0),
                rng.uniform(-1.0, 1.0),
                rng.uniform(-1.0, 1.0),
                rng.uniform(-1.0, 1.0),
            );
            if q.norm() > 0.2 {
                return UnitQuaternion::new_normalize(q);
            }
        }
    }

    /// Ids `start, start + step, …` with odometry between neighbours and `loops` random
    /// loop closures, a random `FIX`.
    fn skeleton<P: Copy, const D: usize>(
        rng: &mut Rng,
        n: usize,
        loops: usize,
        pose: &mut dyn FnMut(&mut Rng) -> P,
    ) -> PoseGraph<P, D> {
        let start = rng.uniform(-50.0, 50.0) as i64;
        let step = 1 + (rng.next_u64() % 3) as i64;
        let ids: Vec<i64> = (0..n as i64).map(|k| start + k * step).collect();
        let poses = (0..n).map(|_| pose(rng)).collect();
        let mut edges = Vec::new();
        for k in 0..n - 1 {
            edges.push(Edge::new(k, k + 1, pose(rng), random_spd(rng)));
        }
        for _ in 0..loops {
            let a = (rng.next_u64() % n as u64) as usize;
            let b = (a + 1 + (rng.next_u64() % (n as u64 - 1)) as usize) % n;
            edges.push(Edge::new(a, b, pose(rng), random_spd(rng)));
        }
        let fixed = vec![(rng.next_u64() % n as u64) as usize];
        PoseGraph {
            ids,
            poses,
            edges,
            fixed,
        }
    }

    pub fn random_graph2(rng: &mut Rng, n: usize, loops: usize) -> Graph2 {
        skeleton(rng, n, loops, &mut |r: &mut Rng| {
            SE2::new(
                r.uniform(-100.0, 100.0),
                r.uniform(-100.0, 100.0),
                r.uniform(-PI, PI),
            )
        })
    }

    pub fn random_graph3(rng: &mut Rng, n: usize, loops: usize) -> Graph3 {
        skeleton(rng, n, loops, &mut |r: &mut Rng| {
            let t = Vector3::new(
                r.uniform(-100.0, 100.0),
                r.uniform(-100.0, 100.0),
                r.uniform(-1.0, 1.0),
            );
            SE3::new(t, random_quaternion(r))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Pose;
    use std::path::PathBuf;

    fn opts() -> ReadOptions {
        ReadOptions::default()
    }

    fn read(text: &str) -> Result<ReadReport> {
        read_str(text, "t.g2o", None, &opts())
    }

    /// The error of reading `text` as `t.g2o` (format by content), as `path:line: message`.
    fn fails(text: &str) -> String {
        match read(text) {
            Ok(r) => panic!("expected an error, got a graph of {} poses", r.graph.num_poses()),
            Err(e) => e.to_string(),
        }
    }

    fn assert_has(msg: &str, parts: &[&str]) {
        for p in parts {
            assert!(msg.contains(p), "message `{msg}` lacks `{p}`");
        }
    }

    const INFO: &str = "1 0 0 1 0 1";

    fn planar(r: &ReadReport) -> &crate::Graph2 {
        match &r.graph {
            AnyGraph::Planar(g) => g,
            AnyGraph::Spatial(_) => panic!("expected a 2D graph"),
        }
    }

    // ---- formats and detection ----------------------------------------------------------

    #[test]
    fn format_names_and_extensions() {
        assert_eq!(Format::parse("g2o").unwrap(), Format::G2o);
        assert_eq!(Format::parse("TORO").unwrap(), Format::Toro);
        let e = Format::parse("csv").unwrap_err().to_string();
        assert_has(&e, &["csv", "g2o", "toro"]);
        assert_eq!(Format::from_path(Path::new("a/b.graph")), Format::Toro);
        assert_eq!(Format::from_path(Path::new("a/b.GRAPH")), Format::Toro);
        assert_eq!(Format::from_path(Path::new("a/b.g2o")), Format::G2o);
        assert_eq!(Format::from_path(Path::new("noext")), Format::G2o);
    }

    #[test]
    fn detects_format_by_content_then_extension() {
        let toro = "# TORO\nVERTEX2 0 0 0 0\nVERTEX2 1 1 0 0\nEDGE2 0 1 1 0 0 1 0 1 1 0 0\n";
        // a .g2o name but TORO content: content wins
        let r = read_str(toro, "x.g2o", None, &opts()).unwrap();
        assert_eq!(r.graph.num_edges(), 1);
        // explicit format overrides: TORO tags are unknown to g2o, with a hint
        let e = read_str(toro, "x.g2o", Some(Format::G2o), &opts())
            .unwrap_err()
            .to_string();
        assert_has(&e, &["x.g2o:2:", "unknown tag VERTEX2", "TORO tag"]);
        // only FIX lines decide nothing: the extension does (and then FIX is of nothing)
        let e = read_str("FIX 0\n", "x.graph", None, &opts())
            .unwrap_err()
            .to_string();
        assert_has(&e, &["no vertices or edges"]);
    }

    #[test]
    fn comments_blank_lines_crlf_and_order() {
        let text =
            "\u{feff}# header\r\n\r\nVERTEX_SE2 5 1 2 0.5 # trailing\r\n   \r\nVERTEX_SE2 -3 0 0 0\r\n\
                    VERTEX_SE2 2 4 5 6\r\nFIX 5\r\nEDGE_SE2 5 -3 1 0 0 1 0 0 1 0 1\r\n\
                    EDGE_SE2 -3 2 1 0 0 1 0 0 1 0 1 #c\r\nFIX -3 5";
        let r = read(text).unwrap();
        let g = planar(&r);
        assert!(!r.initialized && r.warnings.is_empty());
        assert_eq!(g.ids, vec![-3, 2, 5]);
        assert_eq!(g.poses[2], SE2::new(1.0, 2.0, 0.5));
        assert_eq!(g.poses[1], SE2::new(4.0, 5.0, 6.0)); // 6 rad is wrapped
        assert!(g.poses[1].theta <= std::f64::consts::PI);
        assert_eq!((g.edges[0].from, g.edges[0].to), (2, 0));
        assert_eq!((g.edges[1].from, g.edges[1].to), (0, 1));
        assert_eq!(g.fixed, vec![2, 0]);
    }

    #[test]
    fn information_is_symmetric_in_xytheta_order() {
        let r = read("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 0 1 1 2 3 10 1 2 20 3 30\n").unwrap();
        let i = planar(&r).edges[0].information;
        assert_eq!(
            i,
            Matrix::<3>::new(10.0, 1.0, 2.0, 1.0, 20.0, 3.0, 2.0, 3.0, 30.0)
        );
    }

    #[test]
    fn edges_only_file_is_initialised() {
        let r = read("EDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\nEDGE_SE2 0 1 1 0 1.5707963267948966 1 0 0 1 0 1\n")
            .unwrap();
        assert!(r.initialized);
        let g = planar(&r);
        assert_eq!(g.ids, vec![0, 1, 2]);
        assert_eq!(g.poses[0], SE2::identity());
        assert!((g.poses[2].x - 1.0).abs() < 1e-12 && (g.poses[2].y - 1.0).abs() < 1e-12);
        // disconnected edges-only file: the spanning tree's message, at line 0
        let e = fails("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 5 6 1 0 0 1 0 0 1 0 1\n");
        assert_has(&e, &["t.g2o: ", "no vertex lines", "vertex 5"]);
    }

    #[test]
    fn edges_only_overflowing_initialisation_is_an_error() {
        let e = fails("EDGE_SE2 0 1 1e308 0 0 1 0 0 1 0 1\nEDGE_SE2 1 2 1e308 0 0 1 0 0 1 0 1\n");
        assert_has(&e, &["non-finite pose", "vertex 2"]);
    }

    // ---- one test per error --------------------------------------------------------------

    #[test]
    fn io_error_unknown_tag() {
        let text = "VERTEX_SE2 0 0 0 0\nFOO 1 2\nVERTEX_SE2 1 0 0 0\n";
        assert_has(&fails(text), &["t.g2o:2:", "unknown tag FOO", "VERTEX_SE2"]);
        let r = read_str(
            text,
            "t.g2o",
            None,
            &ReadOptions {
                skip_unknown: true,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(r.warnings, vec!["t.g2o:2: skipped unknown tag FOO".to_string()]);
        assert_eq!(r.graph.num_poses(), 2);
        // a tagless line (e.g. Vertigo's ground-truth files) names its first number
        assert_has(&fails("1.5 2 3\n"), &["t.g2o:1:", "unknown tag 1.5"]);
    }

    #[test]
    fn io_error_skipped_warnings_are_capped_per_tag() {
        let mut text = String::from("VERTEX_SE2 0 0 0 0\n");
        for _ in 0..25 {
            text.push_str("BAR 1\n");
        }
        let r = read_str(
            &text,
            "t.g2o",
            None,
            &ReadOptions {
                skip_unknown: true,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(r.warnings.len(), WARNINGS_PER_TAG + 1);
        assert_has(r.warnings.last().unwrap(), &["15 more", "BAR"]);
    }

    #[test]
    fn io_error_vertigo_tags() {
        let lines = [
            "VERTEX_SWITCH 10 1",
            "EDGE_SWITCH_PRIOR 10 1 1",
            &format!("EDGE_SE2_SWITCHABLE 0 1 10 1 0 0 {INFO}"),
            "EDGE_SE3_SWITCHABLE 0 1 10 0 0 0 0 0 0 1 1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 1 0 0 1 0 1",
            &format!("EDGE_SE2_MAXMIX 0 1 0.1 1 0 0 {INFO}"),
        ];
        for l in lines {
            let text = format!("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\n{l}\n");
            let tag = l.split(' ').next().unwrap();
            assert_has(&fails(&text), &["t.g2o:3:", tag, "Vertigo", "not support"]);
            let r = read_str(
                &text,
                "t.g2o",
                None,
                &ReadOptions {
                    skip_unknown: true,
                    ..Default::default()
                },
            )
            .unwrap();
            assert_eq!(r.warnings.len(), 1);
            assert_has(&r.warnings[0], &["t.g2o:3:", tag, "Vertigo"]);
        }
        // a file of only Vertigo lines: the skipped lines are mentioned
        let e = read_str(
            "VERTEX_SWITCH 1 1\n",
            "t.g2o",
            None,
            &ReadOptions {
                skip_unknown: true,
                ..Default::default()
            },
        );
        assert_has(&e.unwrap_err().to_string(), &["no vertices or edges", "1 lines"]);
    }

    #[test]
    fn io_error_field_count() {
        let e = fails("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0\n");
        assert_has(
            &e,
            &["t.g2o:3:", "expected 11 fields for EDGE_SE2, got 10", "I33"],
        );
        assert_has(
            &fails("VERTEX_SE3:QUAT 0 0 0 0 0 0 1\n"),
            &["t.g2o:1:", "expected 8 fields", "got 7"],
        );
        let long = format!("VERTEX_SE2 0{}\n", " 1".repeat(100));
        assert_has(&fails(&long), &["expected 4 fields for VERTEX_SE2, got 101"]);
        assert_has(
            &fails("VERTEX_SE2 0 0 0 0\nFIX\n"),
            &["t.g2o:2:", "expected at least 1 field for FIX"],
        );
    }

    #[test]
    fn io_error_non_numeric_field() {
        let e = fails("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 abc 0\n");
        assert_has(
            &e,
            &["t.g2o:2:", "`abc`", "not a number", "field 3 (y) of VERTEX_SE2"],
        );
        let e = fails("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1.5 0 0 0\n");
        assert_has(&e, &["t.g2o:2:", "`1.5`", "not an integer"]);
        let e = fails("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 99999999999999999999 0 0 0\n");
        assert_has(&e, &["t.g2o:2:", "not an integer"]);
        let e = fails("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 9007199254740993 0 0 0\n");
        assert_has(&e, &["t.g2o:2:", "too large"]);
    }

    #[test]
    fn io_error_nan_and_inf() {
        for bad in ["nan", "NaN", "inf", "-inf", "infinity", "1e400"] {
            let e = fails(&format!(
                "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 0 1 {bad} 0 0 {INFO}\n"
            ));
            assert_has(&e, &["t.g2o:3:", &format!("`{bad}`"), "not finite", "dx"]);
        }
    }

    #[test]
    fn io_error_duplicate_vertex() {
        let e = fails("VERTEX_SE2 0 0 0 0\n# c\nVERTEX_SE2 1 0 0 0\nVERTEX_SE2 0 1 1 1\n");
        assert_has(
            &e,
            &["t.g2o:4:", "duplicate vertex id 0", "first defined on line 1"],
        );
    }

    #[test]
    fn io_error_edge_to_missing_vertex() {
        let e = fails(&format!(
            "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 0 1 1 0 0 {INFO}\nEDGE_SE2 1 7 1 0 0 {INFO}\n"
        ));
        assert_has(&e, &["t.g2o:4:", "edge 1 → 7", "vertex 7", "VERTEX_SE2"]);
        // a vertex given after its edges is fine
        read(&format!(
            "VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 1 0 0 {INFO}\nVERTEX_SE2 1 0 0 0\n"
        ))
        .unwrap();
    }

    #[test]
    fn io_error_self_loop() {
        let e = fails(&format!(
            "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 1 1 0 0 0 {INFO}\n"
        ));
        assert_has(&e, &["t.g2o:3:", "self-loop", "1 → 1"]);
    }

    #[test]
    fn io_error_information_not_spd() {
        let v = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\n";
        for info in [
            "1 0 0 1 0 0",
            "1 0 0 1 0 -1",
            "1 2 0 1 0 1",
            "0 0 0 0 0 0",
            "1e300 0 0 1e300 0 1e-300",
        ] {
            let e = fails(&format!("{v}EDGE_SE2 0 1 1 0 0 {info}\n"));
            assert_has(&e, &["t.g2o:3:", "edge 0 → 1", "not symmetric positive definite"]);
        }
        // large but fine: the check scales before factorising
        read(&format!("{v}EDGE_SE2 0 1 1 0 0 1e300 1e299 0 1e300 0 1e300\n")).unwrap();
        let zero3 = "0 ".repeat(21);
        let e = fails(&format!(
            "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0 1\nEDGE_SE3:QUAT 0 1 0 0 0 0 0 0 1 {zero3}\n"
        ));
        assert_has(
            &e,
            &[
                "t.g2o:3:",
                "edge 0 → 1",
                "EDGE_SE3:QUAT",
                "not symmetric positive definite",
            ],
        );
    }

    #[test]
    fn io_error_zero_quaternion() {
        let e = fails("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0 0\n");
        assert_has(
            &e,
            &["t.g2o:2:", "quaternion", "(nearly) zero", "VERTEX_SE3:QUAT"],
        );
        assert_has(
            &fails("VERTEX_SE3:QUAT 0 0 0 0 1e-12 0 0 0\n"),
            &["t.g2o:1:", "(nearly) zero"],
        );
        // huge and tiny-but-fine quaternions are normalised without overflow
        let r =
            read("VERTEX_SE3:QUAT 0 0 0 0 0 0 1e300 1e300\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0 1e-5\n").unwrap();
        let AnyGraph::Spatial(g) = &r.graph else { panic!() };
        assert!((g.poses[0].rot.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(g.poses[1].rot.angle() < 1e-15);
        // non-finite quaternions are caught as numbers
        assert_has(
            &fails("VERTEX_SE3:QUAT 0 0 0 0 0 0 inf 1\n"),
            &["t.g2o:1:", "qz", "not finite"],
        );
    }

    #[test]
    fn io_error_mixed_dimensions() {
        let e = fails("VERTEX_SE2 0 0 0 0\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0 1\n");
        assert_has(&e, &["t.g2o:2:", "mixed 2D and 3D", "line 1 (VERTEX_SE2)"]);
        let e = read_str(
            "VERTEX3 0 0 0 0 0 0 0\nEDGE2 0 1 1 0 0 1 0 1 1 0 0\n",
            "t.graph",
            None,
            &opts(),
        );
        assert_has(
            &e.unwrap_err().to_string(),
            &["t.graph:2:", "mixed 2D and 3D", "VERTEX3"],
        );
    }

    #[test]
    fn io_error_no_vertices_or_edges() {
        for text in ["", "\n\n", "# only a comment\n   # another\r\n"] {
            let e = read(text).unwrap_err();
            assert!(matches!(e, Error::Parse { line: 0, .. }), "{e:?}");
            assert_has(&e.to_string(), &["t.g2o: ", "no vertices or edges"]);
        }
    }

    #[test]
    fn io_error_fix_of_unknown_vertex() {
        let e = fails("VERTEX_SE2 0 0 0 0\nFIX 0\nFIX 7\n");
        assert_has(&e, &["t.g2o:3:", "FIX 7", "no vertex with id 7"]);
        assert_has(
            &fails("VERTEX_SE2 0 0 0 0\nFIX x\n"),
            &["t.g2o:2:", "`x`", "not an integer"],
        );
    }

    #[test]
    fn io_error_missing_file_and_bad_utf8() {
        let p = Path::new("/nonexistent/dir/nope.g2o");
        match read_file(p, None, &opts()) {
            Err(Error::Io { path, message }) => {
                assert_eq!(path, "/nonexistent/dir/nope.g2o");
                assert!(message.contains("cannot read"), "{message}");
            }
            other => panic!("expected an I/O error, got {other:?}"),
        }
        let dir = std::env::temp_dir().join(format!("loopsieve-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("bad.g2o");
        std::fs::write(&f, b"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 \xff 0 0\n").unwrap();
        let e = read_file(&f, None, &opts()).unwrap_err().to_string();
        assert_has(&e, &["bad.g2o:2:", "invalid UTF-8"]);
        let e = write_file(
            &AnyGraph::Planar(Default::default()),
            Path::new("/nonexistent/x.g2o"),
            Format::G2o,
        );
        assert!(matches!(e, Err(Error::Io { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn io_error_toro_messages() {
        let e = read_str("VERTEX3 0 0 0 0 0 0\n", "t.graph", None, &opts())
            .unwrap_err()
            .to_string();
        assert_has(
            &e,
            &[
                "t.graph:1:",
                "expected 7 fields for VERTEX3, got 6",
                "roll pitch yaw",
            ],
        );
        let e = read_str("VERTEX2 0 0 0 0\nVERTEX_SE2 1 0 0 0\n", "t.graph", None, &opts());
        assert_has(
            &e.unwrap_err().to_string(),
            &["t.graph:2:", "unknown tag VERTEX_SE2", "g2o tag"],
        );
    }

    #[test]
    fn spd_check() {
        assert!(is_spd(&Matrix::<3>::identity()));
        assert!(!is_spd(&Matrix::<3>::zeros()));
        let mut m = Matrix::<3>::identity();
        m[(0, 1)] = 0.5;
        assert!(!is_spd(&m), "asymmetric");
        m[(1, 0)] = 0.5;
        assert!(is_spd(&m));
        m[(2, 2)] = f64::NAN;
        assert!(!is_spd(&m));
    }

    // ---- the stored datasets ---------------------------------------------------------------

    /// A stored dataset: the repository's `data/` if it has it, else the shared copy.
    fn dataset(name: &str) -> PathBuf {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let local = root.join("data").join(name);
        if local.is_file() {
            return local;
        }
        let shared = root.join("../shared/datasets").join(name);
        assert!(
            shared.is_file(),
            "dataset {name} is neither at {} nor at {}",
            local.display(),
            shared.display()
        );
        shared
    }

    /// (file, dimension, poses, edges, loop closures, initialised), from `SOURCES.md`: the 23
    /// top-level `.g2o` files and the three ground-truth graphs.
    const DATASETS: [(&str, usize, usize, usize, usize, bool); 26] = [
        ("manhattan.g2o", 2, 3500, 5598, 2099, false),
        ("manhattan_g2o.g2o", 2, 3500, 5598, 2099, false),
        ("m3500.g2o", 2, 3500, 5453, 1954, false),
        ("intel.g2o", 2, 943, 1837, 895, false),
        ("intel_sesync.g2o", 2, 1728, 2512, 785, false),
        ("intel_carlone.g2o", 2, 1228, 1483, 256, false),
        ("csail.g2o", 2, 1045, 1172, 128, true),
        ("mit.g2o", 2, 808, 827, 20, false),
        ("fr079.g2o", 2, 989, 1217, 229, false),
        ("frh.g2o", 2, 1316, 2820, 1505, false),
        ("ais2klinik.g2o", 2, 15115, 16727, 1614, false),
        ("city10000.g2o", 2, 10000, 20687, 10688, false),
        ("ring.g2o", 2, 434, 459, 26, false),
        ("ringcity.g2o", 2, 2361, 3261, 901, false),
        ("bicocca25b.g2o", 2, 8358, 8803, 446, false),
        ("bicocca25b_1.000.g2o", 2, 8358, 8380, 23, false),
        ("kitti_00.g2o", 2, 4541, 4677, 137, true),
        ("sphere2500.g2o", 3, 2500, 4949, 2450, false),
        ("torus3d.g2o", 3, 5000, 9048, 4049, false),
        ("garage.g2o", 3, 1661, 6275, 4615, false),
        ("cubicle.g2o", 3, 5750, 16869, 8021, false),
        ("smallgrid3d.g2o", 3, 125, 297, 173, false),
        ("sphere_bignoise_vertex3.g2o", 3, 2200, 8647, 6448, false),
        ("groundtruth/ring_groundtruth.g2o", 2, 434, 459, 26, false),
        ("groundtruth/ringcity_groundtruth.g2o", 2, 2361, 3261, 901, false),
        ("groundtruth/bicocca25b_gt_gps.g2o", 2, 6580, 6579, 0, false),
    ];

    fn loops(g: &AnyGraph) -> usize {
        match g {
            AnyGraph::Planar(g) => g.num_loop_closures(),
            AnyGraph::Spatial(g) => g.num_loop_closures(),
        }
    }

    #[test]
    fn io_reads_every_dataset_with_the_documented_counts_and_round_trips() {
        for (name, dim, poses, edges, lc, init) in DATASETS {
            let path = dataset(name);
            if name == "cubicle.g2o" {
                // A defect of the file: 5021 of its 16869 information matrices are indefinite.
                // Each has the planar cross terms xθ, yθ of a 2D information in the slots
                // (z, roll), (z, pitch) instead of (x, yaw), (y, yaw); the reader refuses it.
                let e = read_file(&path, None, &opts()).unwrap_err().to_string();
                assert!(
                    e.contains("cubicle.g2o:5753: information matrix of edge 1 → 2"),
                    "{e}"
                );
                assert!(e.contains("not symmetric positive definite"), "{e}");
                assert!(e.contains("--repair-information"), "{e}");
                // with the repair the 5021 matrices become their diagonals, with one warning
                let repair = ReadOptions {
                    repair_information: true,
                    ..Default::default()
                };
                let r = read_file(&path, None, &repair).unwrap();
                assert_eq!((r.graph.num_poses(), r.graph.num_edges()), (poses, edges));
                assert_eq!(r.warnings.len(), 1, "{:?}", r.warnings);
                assert!(
                    r.warnings[0].contains("replaced 5021 information matrices"),
                    "{:?}",
                    r.warnings
                );
                assert!(r.warnings[0].contains("lines 5753, "), "{:?}", r.warnings);
                continue;
            }
            let r = read_file(&path, None, &opts()).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(r.graph.dimension(), dim, "{name}");
            assert_eq!(r.graph.num_poses(), poses, "{name}");
            assert_eq!(r.graph.num_edges(), edges, "{name}");
            assert_eq!(loops(&r.graph), lc, "{name}");
            assert_eq!(r.initialized, init, "{name}");
            assert!(r.warnings.is_empty(), "{name}: {:?}", r.warnings);
            // writing and reading back is exact, bit for bit
            let text = write_string(&r.graph, Format::G2o);
            let back = read_str(&text, name, Some(Format::G2o), &opts()).unwrap();
            assert!(!back.initialized);
            assert!(back.graph == r.graph, "{name}: g2o round trip differs");
        }
    }

    #[test]
    fn io_dataset_values_and_initialisation() {
        let r = read_file(&dataset("manhattan.g2o"), None, &opts()).unwrap();
        let g = planar(&r);
        assert_eq!(g.ids, (0..3500).collect::<Vec<_>>());
        // first edge as printed in the file
        let line = std::fs::read_to_string(dataset("manhattan.g2o")).unwrap();
        let first = line.lines().find(|l| l.starts_with("EDGE_SE2")).unwrap();
        let v: Vec<f64> = first
            .split_ascii_whitespace()
            .skip(3)
            .map(|t| t.parse().unwrap())
            .collect();
        let e = &g.edges[0];
        assert_eq!([e.measurement.x, e.measurement.y], [v[0], v[1]]);
        assert_eq!(
            [
                e.information[(0, 0)],
                e.information[(0, 1)],
                e.information[(1, 0)]
            ],
            [v[3], v[4], v[4]]
        );
        assert_eq!(
            [
                e.information[(0, 2)],
                e.information[(1, 1)],
                e.information[(2, 2)]
            ],
            [v[5], v[6], v[8]]
        );
        // edges-only csail: dead reckoning satisfies every odometry edge
        let r = read_file(&dataset("csail.g2o"), None, &opts()).unwrap();
        let g = planar(&r);
        for e in g.edges.iter().filter(|e| e.is_odometry()) {
            let err = SE2::edge_error(&g.poses[e.from], &g.poses[e.to], &e.measurement);
            assert!(err.norm() < 1e-9, "{err}");
        }
    }

    #[test]
    fn io_read_speed_torus3d() {
        let text = std::fs::read_to_string(dataset("torus3d.g2o")).unwrap();
        // best of three, so that a busy machine does not decide
        let dt = (0..3)
            .map(|_| {
                let t0 = std::time::Instant::now();
                let r = read_str(&text, "torus3d.g2o", None, &opts()).unwrap();
                let dt = t0.elapsed();
                assert_eq!(r.graph.num_edges(), 9048);
                dt
            })
            .min()
            .unwrap();
        eprintln!("torus3d.g2o ({} bytes) read in {:?}", text.len(), dt);
        let limit = if cfg!(debug_assertions) { 3.0 } else { 0.1 };
        assert!(dt.as_secs_f64() < limit, "reading torus3d took {dt:?}");
    }
}
