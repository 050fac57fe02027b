//! File formats: g2o (2D/3D, with priors and Vertigo's robust extensions), TORO (2D/3D), TUM
//! trajectories. `docs/formats.md` lists every layout.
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
//!
//! Inside: `lexer` (comments, tags, typed fields, format detection), `checks` (ids,
//! quaternions, SPD information), `builder` (records to a graph), `reader` (the line loop),
//! `write` (helpers of the writers).

mod atomic;
pub mod g2o;
pub mod toro;
pub mod tum;

mod builder;
mod checks;
#[cfg(test)]
mod extension_tests;
mod lexer;
mod reader;
#[cfg(test)]
pub(crate) mod testutil;
mod write;

pub(crate) use checks::upper_index;
pub use checks::{is_spd, unit_quaternion, MAX_ID};
pub(crate) use lexer::{strip_comment, Ctx, Fields, Record, INFO3_NAMES, INFO6_NAMES};
pub(crate) use write::{push_fixed, push_values, xyz, yaw_quaternion};

use crate::geometry::SE3;
use crate::graph::AnyGraph;
use crate::{on_graph, Error, Result};
use lexer::detect_format;
use reader::Reader;
use std::path::Path;

/// A pose-graph file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// g2o: `VERTEX_SE2`/`EDGE_SE2`, `VERTEX_SE3:QUAT`/`EDGE_SE3:QUAT`, `FIX`, the priors and
    /// Vertigo's tags ([`g2o::TAGS`]).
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
    let (text, label) = read_text(path)?;
    read_str(&text, &label, format, opts)
}

/// A text file's content and its name for messages (I/O and UTF-8 errors name the file and line).
fn read_text(path: &Path) -> Result<(String, String)> {
    let label = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, "cannot read the file", &e))?;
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
                    "invalid UTF-8 (byte {} of the file); expected a plain-text file",
                    upto + 1
                ),
            });
        }
    };
    Ok((text, label))
}

/// Reads a pose graph from text; `label` is the path used in messages (and, when `format`
/// is `None` and no tag decides the format, its extension chooses it).
///
/// Format detection by content: the first line whose tag is one of g2o's ([`g2o::TAGS`]:
/// vertices, edges, priors, `PARAMS_SE3OFFSET`, Vertigo's extension tags) makes the file g2o;
/// `VERTEX2`, `EDGE2`, `VERTEX3`, `EDGE3`, `VERTEX`, `EDGE` make it TORO.
///
/// The graph: vertices may come in any order and are stored sorted by id, edges keep the
/// file's order, `FIX id…` lines fill [`PoseGraph::fixed`](crate::PoseGraph::fixed). A file
/// without any vertex line gets a vertex (identity) for every id its edges use, and the poses
/// are then initialised along a spanning tree ([`ReadReport::initialized`]).
///
/// Priors become unary edges with [`crate::Role::Prior`]; Vertigo's switchable and max-mixture
/// edges loop closures whose [`crate::Origin`] keeps the switch or the weight (see the [`g2o`]
/// module and `docs/formats.md`).
///
/// Errors (each with file and line): unknown tag (unless [`ReadOptions::skip_unknown`]),
/// unsupported robust-extension tags (3D max-mixtures), wrong field count, a field that is not a
/// number or not finite, an id that is not an integer (or beyond ±2⁵³), a duplicate vertex
/// id, an edge to a vertex no vertex line defines (when the file has vertex lines), a
/// self-loop edge, an information matrix that is not symmetric positive definite (a position
/// prior's translation block), a zero quaternion, 2D and 3D lines in one file, `FIX` of an
/// unknown vertex, a 3D prior whose offset parameter is missing or not the identity, a
/// switchable edge whose switch is undefined, shared or a pose id, a duplicate switch or
/// parameter id, and a file with no vertices or edges (line 0).
pub fn read_str(text: &str, label: &str, format: Option<Format>, opts: &ReadOptions) -> Result<ReadReport> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let format =
        format.unwrap_or_else(|| detect_format(text).unwrap_or_else(|| Format::from_path(Path::new(label))));
    let mut reader = Reader::new(label, format, opts);
    let mut last = (0, "");
    for (k, raw) in text.lines().enumerate() {
        reader.line(k + 1, raw)?;
        last = (k + 1, raw);
    }
    let mut report = reader.finish()?;
    if let Some(w) = cut_short(text, label, last) {
        report.warnings.push(w);
    }
    Ok(report)
}

/// A file whose last line ends in a number without a newline may have been cut in the middle of
/// that number (`… 100` of `… 1000`), and no reader can tell: said as a warning (a file written
/// whole ends with a newline; the bundled files that do not are verified by their sha256).
fn cut_short(text: &str, label: &str, (line, raw): (usize, &str)) -> Option<String> {
    if text.ends_with('\n') || line == 0 {
        return None;
    }
    let content = lexer::strip_comment(raw).trim_end();
    content
        .ends_with(|c: char| c.is_ascii_digit() || c == '.')
        .then(|| {
            format!(
                "{label}:{line}: the file ends without a newline after a number; if it was cut short, \
             that number may be incomplete (re-export the file if in doubt)"
            )
        })
}

/// The whole graph in `format`: vertices (by id), `FIX` lines, then the edges in order. TORO has
/// no prior: a graph with priors is refused for it (write g2o instead).
pub fn write_string(graph: &AnyGraph, format: Format) -> Result<String> {
    let mut out = String::with_capacity(64 + 120 * graph.num_poses() + 260 * graph.num_edges());
    match format {
        Format::G2o => g2o::write(graph, &mut out),
        Format::Toro => {
            let priors = on_graph!(graph, g => g.num_priors());
            if priors > 0 {
                return Err(Error::Parameter(format!(
                    "the graph has {priors} priors and TORO has no prior edge; expected format g2o for \
                     a graph with priors (EDGE_PRIOR_SE2, EDGE_SE3_PRIOR, …)"
                )));
            }
            toro::write(graph, &mut out)
        }
    }
    Ok(out)
}

pub use atomic::{write_all_atomic, write_atomic};

/// Writes [`write_string`] to `path` atomically ([`write_atomic`]).
pub fn write_file(graph: &AnyGraph, path: &Path, format: Format) -> Result<()> {
    write_atomic(path, write_string(graph, format)?.as_bytes())
}

/// The poses as a TUM trajectory, one `t x y z qx qy qz qw` line per pose in id order. `t`
/// is the vertex id unless `timestamps` (one per pose, finite) is given; 2D poses become
/// `z = 0` with a yaw quaternion.
pub fn tum_string(graph: &AnyGraph, timestamps: Option<&[f64]>) -> Result<String> {
    tum::tum_string(graph, timestamps)
}

/// Reads a TUM trajectory (`t x y z qx qy qz qw` per line, fields separated by white space or
/// commas; `#` comments); `label` names the source in messages.
pub fn read_tum(text: &str, label: &str) -> Result<Vec<(f64, SE3)>> {
    tum::read_tum(text, label)
}

/// Reads a TUM trajectory file (see [`read_tum`]).
pub fn read_tum_file(path: &Path) -> Result<Vec<(f64, SE3)>> {
    let (text, label) = read_text(path)?;
    read_tum(&text, &label)
}

#[cfg(test)]
mod tests {
    use super::testutil::{assert_has, opts, planar};
    use super::*;
    use crate::geometry::{Pose, SE2};
    use std::path::PathBuf;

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
    fn a_last_line_cut_after_a_number_is_said() {
        let whole = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 100\n";
        let r = read_str(whole, "t.g2o", None, &opts()).unwrap();
        assert!(r.warnings.is_empty(), "{:?}", r.warnings);
        let cut = &whole[..whole.len() - 3]; // "… 1" of "… 100"
        let r = read_str(cut, "t.g2o", None, &opts()).unwrap();
        assert_eq!(r.warnings.len(), 1);
        assert_has(&r.warnings[0], &["t.g2o:3:", "without a newline", "incomplete"]);
        let commented = format!("{whole}# the end");
        assert!(read_str(&commented, "t.g2o", None, &opts())
            .unwrap()
            .warnings
            .is_empty());
    }

    #[test]
    fn io_error_missing_file_and_bad_utf8() {
        let p = Path::new("/nonexistent/dir/nope.g2o");
        match read_file(p, None, &opts()) {
            Err(Error::Io {
                path, message, kind, ..
            }) => {
                assert_eq!(kind, std::io::ErrorKind::NotFound);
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

    /// (file, dimension, poses, edges, loop closures, initialised), from `SOURCES.md`: the 26
    /// top-level `.g2o` files and the three ground-truth graphs.
    const DATASETS: [(&str, usize, usize, usize, usize, bool); 29] = [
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
        ("bicocca25b_0.250.g2o", 2, 8358, 8627, 270, false),
        ("bicocca25b_0.500.g2o", 2, 8358, 8479, 122, false),
        ("bicocca25b_0.750.g2o", 2, 8358, 8419, 62, false),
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
            // the bicocca files end without a newline (as published; their sha256 is checked)
            let unterminated = name.starts_with("bicocca");
            assert_eq!(
                r.warnings.len(),
                usize::from(unterminated),
                "{name}: {:?}",
                r.warnings
            );
            // writing and reading back is exact, bit for bit
            let text = write_string(&r.graph, Format::G2o).unwrap();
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
