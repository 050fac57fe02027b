//! Deterministic fuzzing of the readers: small valid g2o and TORO texts (2D and 3D, with
//! vertices and edges-only) under thousands of random byte, token and line mutations. The
//! reader must never panic, and every graph it accepts must be sane: finite poses, valid
//! indices, symmetric positive definite information (a position prior's translation block), and an
//! exact write/read round trip (Vertigo's switchable and max-mixture edges come back plain).

use loopsieve::geometry::{Matrix, SE2, SE3};
use loopsieve::io::{read_str, read_tum, tum_string, write_string, Format, ReadOptions};
use loopsieve::{AnyGraph, Origin, PoseGraph};
use std::panic::{catch_unwind, AssertUnwindSafe};

/// xorshift64*: a tiny deterministic generator, so the test needs no crate.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const G2O_2D: &str = "# a small 2D g2o graph\n\
VERTEX_SE2 0 0 0 0\n\
VERTEX_SE2 1 1 0 0.5\n\
VERTEX_SE2 2 1.5 0.8 1.2\n\
VERTEX_SE2 3 0.5 1.5 -3.1\n\
FIX 0\n\
EDGE_SE2 0 1 1 0 0.5 500 0 0 500 0 2000\n\
EDGE_SE2 1 2 0.9 0.2 0.7 500 10 -3 400 2 1000 # trailing comment\n\
EDGE_SE2 2 3 1.1 -0.1 1.9 500 0 0 500 0 2000\n\
EDGE_SE2 3 0 0.2 1.4 3.0 100 0 0 100 0 1000\n";

/// Priors and Vertigo's lines (2D), and a 3D prior with its offset parameter.
const G2O_2D_EXTENSIONS: &str = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0.5\nVERTEX_SE2 2 1.5 0.8 1.2\n\
EDGE_SE2 0 1 1 0 0.5 500 0 0 500 0 2000\nEDGE_SE2 1 2 0.9 0.2 0.7 500 10 -3 400 2 1000\n\
EDGE_PRIOR_SE2 1 1 0 0.5 10 1 0 10 0 40\nEDGE_PRIOR_SE2_XY 2 1.5 0.8 4 1 4\n\
VERTEX_SWITCH 7 1\nEDGE_SWITCH_PRIOR 7 1 1.0\nEDGE_SE2_SWITCHABLE 2 0 7 -1 -1 -1.2 100 0 0 100 0 1000\n\
EDGE_SE2_MAXMIX 0 2 1e-07 1.5 0.8 1.2 42.7 0 0 42.7 0 42.7\n";
const G2O_3D_PRIORS: &str =
    "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 1 0 0 0 0 0.247404 0.968912\n\
PARAMS_SE3OFFSET 0 0 0 0 0 0 0 1\n\
EDGE_SE3:QUAT 0 1 1 0 0 0 0 0.247404 0.968912 10 0 0 0 0 0 10 0 0 0 0 10 0 0 0 40 0 0 40 0 40\n\
EDGE_SE3_PRIOR 1 0 1 0 0 0 0 0.247404 0.968912 10 0 0 0 0 0 10 0 0 0 0 10 0 0 0 40 0 0 40 0 40\n\
EDGE_SE3_XYZ_PRIOR 0 0 0.1 0 0 4 0 0 4 0 4\n";

const G2O_2D_EDGES_ONLY: &str = "EDGE_SE2 0 1 1 0 0.5 500 0 0 500 0 2000\r\n\
EDGE_SE2 1 2 0.9 0.2 0.7 500 10 -3 400 2 1000\r\n\
EDGE_SE2 3 2 -1.1 0.1 -1.9 500 0 0 500 0 2000\r\n\
EDGE_SE2 0 3 0.2 1.4 3.0 100 0 0 100 0 1000\r\n";

const INFO6: &str = "100 0 0 0 0 0 100 0 0 0 0 100 0 0 0 400 0 0 400 0 400";
const INFO6B: &str = "100 1 2 0 0 0 100 0 0 0 0 100 0 0 0 400 5 0 400 0 400";

fn g2o_3d() -> String {
    format!(
        "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\n\
         VERTEX_SE3:QUAT 1 1 0 0 0 0 0.247404 0.968912\n\
         VERTEX_SE3:QUAT 2 1.5 0.8 0.1 0.1 0 0.564642 0.825336\n\
         FIX 0\n\
         EDGE_SE3:QUAT 0 1 1 0 0 0 0 0.247404 0.968912 {INFO6}\n\
         EDGE_SE3:QUAT 1 2 0.9 0.2 0.1 0.1 0 0.34 0.93 {INFO6B}\n\
         EDGE_SE3:QUAT 2 0 -1.2 -1 0 0 0.1 -0.5 0.86 {INFO6}\n"
    )
}

fn toro_2d() -> String {
    "VERTEX2 0 0 0 0\nVERTEX2 1 1 0 0.5\nVERTEX 2 1.5 0.8 1.2\n\
     EDGE2 0 1 1 0 0.5 500 0 500 2000 0 0\n\
     EDGE 1 2 0.9 0.2 0.7 500 10 400 1000 -3 2\n\
     EDGE2 2 0 -1 -1 -1.2 100 0 100 1000 0 0\n"
        .to_string()
}

fn toro_3d() -> String {
    format!(
        "VERTEX3 0 0 0 0 0 0 0\nVERTEX3 1 1 0 0 0.1 -0.2 0.5\nVERTEX3 2 1.5 0.8 0.1 0.2 0.1 1.2\n\
         EDGE3 0 1 1 0 0 0.1 -0.2 0.5 {INFO6}\n\
         EDGE3 1 2 0.9 0.2 0.1 0.1 0.3 0.7 {INFO6B}\n\
         EDGE3 2 0 -1 -1 0 -0.3 0.1 -1.2 {INFO6}\n"
    )
}

const TOKENS: [&str; 56] = [
    "nan",
    "NaN",
    "inf",
    "-inf",
    "infinity",
    "1e308",
    "-1e308",
    "1e-320",
    "5e-324",
    "0",
    "-0",
    "1e400",
    "9223372036854775807",
    "-9223372036854775808",
    "9007199254740992",
    "9007199254740993",
    "99999999999999999999",
    "",
    "#",
    "\r",
    "\n",
    "\n\n",
    "FIX",
    "VERTEX_SE2",
    "EDGE_SE2",
    "VERTEX_SE3:QUAT",
    "EDGE_SE3:QUAT",
    "VERTEX2",
    "EDGE2",
    "VERTEX3",
    "EDGE3",
    "VERTEX",
    "EDGE",
    "VERTEX_SWITCH",
    "EDGE_SWITCH_PRIOR",
    "EDGE_SE2_SWITCHABLE",
    "EDGE_SE3_SWITCHABLE",
    "EDGE_SE2_MAXMIX",
    "EDGE_PRIOR_SE2",
    "EDGE_PRIOR_SE2_XY",
    "EDGE_SE3_PRIOR",
    "EDGE_SE3_XYZ_PRIOR",
    "PARAMS_SE3OFFSET",
    "1.5",
    "-1",
    "0x10",
    "1,5",
    "\u{feff}",
    "é",
    "+",
    "-",
    ".",
    "e",
    "1e",
    " ",
    "\t",
];

/// One random mutation of `text`.
fn mutate(rng: &mut Rng, text: &mut Vec<u8>) {
    let n = text.len();
    match rng.below(9) {
        // flip one byte (mostly to ASCII, sometimes to a non-ASCII byte)
        0 if n > 0 => {
            let k = rng.below(n);
            text[k] = if rng.below(8) == 0 {
                0x80 | rng.below(128) as u8
            } else {
                32 + rng.below(95) as u8
            };
        }
        // delete a short run
        1 if n > 0 => {
            let k = rng.below(n);
            let len = 1 + rng.below(8);
            text.drain(k..(k + len).min(n));
        }
        // swap a digit for another
        2 => {
            let digits: Vec<usize> = (0..n).filter(|&k| text[k].is_ascii_digit()).collect();
            if !digits.is_empty() {
                let k = digits[rng.below(digits.len())];
                text[k] = b'0' + rng.below(10) as u8;
            }
        }
        // replace a whitespace-separated token with an interesting one
        3 | 4 => {
            let bounds = token_bounds(text);
            if !bounds.is_empty() {
                let (a, b) = bounds[rng.below(bounds.len())];
                let tok = TOKENS[rng.below(TOKENS.len())].as_bytes();
                text.splice(a..b, tok.iter().copied());
            }
        }
        // insert an interesting token at a token boundary
        5 => {
            let bounds = token_bounds(text);
            let at = if bounds.is_empty() {
                0
            } else {
                bounds[rng.below(bounds.len())].1
            };
            let tok = format!(" {}", TOKENS[rng.below(TOKENS.len())]);
            text.splice(at..at, tok.bytes());
        }
        // duplicate, delete or swap whole lines
        _ => {
            let s = String::from_utf8_lossy(text).into_owned();
            let mut lines: Vec<&str> = s.split('\n').collect();
            let m = lines.len();
            let (i, j) = (rng.below(m), rng.below(m));
            match rng.below(3) {
                0 => lines.insert(j, lines[i]),
                1 if m > 1 => {
                    lines.remove(i);
                }
                _ => lines.swap(i, j),
            }
            *text = lines.join("\n").into_bytes();
        }
    }
}

fn token_bounds(text: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = None;
    for (k, &c) in text.iter().enumerate() {
        let ws = c == b' ' || c == b'\n' || c == b'\t' || c == b'\r';
        match (ws, start) {
            (false, None) => start = Some(k),
            (true, Some(s)) => {
                out.push((s, k));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push((s, text.len()));
    }
    out
}

fn spd<const D: usize>(m: &Matrix<D>) -> bool {
    let scale = m.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    m.iter().all(|v| v.is_finite()) && *m == m.transpose() && scale > 0.0 && (m / scale).cholesky().is_some()
}

fn check_graph<P: Copy, const D: usize>(
    space: usize,
    g: &PoseGraph<P, D>,
    finite: impl Fn(&P) -> bool,
    what: &str,
) -> Result<(), String> {
    let n = g.poses.len();
    if g.ids.len() != n || n == 0 {
        return Err(format!("{what}: {} ids for {n} poses", g.ids.len()));
    }
    if g.ids.windows(2).any(|w| w[0] >= w[1]) {
        return Err(format!("{what}: ids not strictly increasing"));
    }
    if let Some(k) = g.poses.iter().position(|p| !finite(p)) {
        return Err(format!("{what}: pose {k} not finite"));
    }
    for (k, e) in g.edges.iter().enumerate() {
        if e.from >= n || e.to >= n || (e.from == e.to) != e.is_prior() {
            return Err(format!("{what}: edge {k} has bad endpoints {} {}", e.from, e.to));
        }
        if !finite(&e.measurement) {
            return Err(format!("{what}: measurement of edge {k} not finite"));
        }
        let mut info = e.information;
        if let Origin::PositionPrior { .. } = e.origin {
            if (0..D).any(|r| (0..D).any(|c| (r >= space || c >= space) && info[(r, c)] != 0.0)) {
                return Err(format!("{what}: position prior {k} has rotational information"));
            }
            for r in space..D {
                info[(r, r)] = 1.0;
            }
        }
        if !spd(&info) {
            return Err(format!(
                "{what}: information of edge {k} not SPD: {}",
                e.information
            ));
        }
    }
    if g.fixed.iter().any(|&k| k >= n) {
        return Err(format!("{what}: fixed index out of range"));
    }
    Ok(())
}

/// The origin an edge has after a g2o round trip: Vertigo's become plain.
fn plainer(o: Origin) -> Origin {
    match o {
        Origin::Switchable { .. } | Origin::MaxMixture { .. } => Origin::Plain,
        o => o,
    }
}

fn se2_ok(p: &SE2) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.theta > -std::f64::consts::PI && p.theta <= std::f64::consts::PI
}

fn se3_ok(p: &SE3) -> bool {
    p.t.iter().all(|v| v.is_finite()) && (p.rot.quaternion().norm() - 1.0).abs() < 1e-12
}

/// Everything an accepted graph must satisfy.
fn check(graph: &AnyGraph) -> Result<(), String> {
    match graph {
        AnyGraph::Planar(g) => check_graph(2, g, se2_ok, "2D")?,
        AnyGraph::Spatial(g) => check_graph(3, g, se3_ok, "3D")?,
    }
    let opts = ReadOptions::default();
    // Vertigo's edges are written as plain g2o
    let mut plain = graph.clone();
    match &mut plain {
        AnyGraph::Planar(g) => g.edges.iter_mut().for_each(|e| e.origin = plainer(e.origin)),
        AnyGraph::Spatial(g) => g.edges.iter_mut().for_each(|e| e.origin = plainer(e.origin)),
    }
    let text = write_string(graph, Format::G2o).map_err(|e| format!("write: {e}"))?;
    let back = read_str(&text, "rt.g2o", Some(Format::G2o), &opts).map_err(|e| format!("re-read: {e}"))?;
    if back.graph != plain {
        return Err("g2o round trip differs".into());
    }
    let priors = graph
        .roles()
        .iter()
        .filter(|r| **r == loopsieve::Role::Prior)
        .count();
    match write_string(graph, Format::Toro) {
        Err(e) if priors > 0 && e.to_string().contains("TORO has no prior") => {}
        Err(e) => return Err(format!("TORO write: {e}")),
        Ok(_) if priors > 0 => return Err("TORO wrote priors".into()),
        Ok(toro) => {
            let back = read_str(&toro, "rt.graph", Some(Format::Toro), &opts)
                .map_err(|e| format!("TORO re-read: {e}"))?;
            if graph.dimension() == 2 && back.graph != plain {
                return Err("TORO 2D round trip differs".into());
            }
        }
    }
    let tum = tum_string(graph, None).map_err(|e| format!("tum: {e}"))?;
    let poses = read_tum(&tum, "rt.tum").map_err(|e| format!("tum re-read: {e}"))?;
    if poses.len() != graph.num_poses() {
        return Err("TUM pose count differs".into());
    }
    Ok(())
}

fn fuzz(seed_text: &str, label: &str, seed: u64, rounds: usize) -> (usize, usize) {
    let mut rng = Rng(seed);
    let (mut accepted, mut rejected) = (0, 0);
    for round in 0..rounds {
        let mut bytes = seed_text.as_bytes().to_vec();
        for _ in 0..1 + rng.below(4) {
            mutate(&mut rng, &mut bytes);
        }
        let text = String::from_utf8_lossy(&bytes).into_owned();
        for skip_unknown in [false, true] {
            let opts = ReadOptions {
                skip_unknown,
                ..Default::default()
            };
            let format = match rng.below(3) {
                0 => None,
                1 => Some(Format::G2o),
                _ => Some(Format::Toro),
            };
            let outcome = catch_unwind(AssertUnwindSafe(|| {
                read_str(&text, label, format, &opts).map(|r| (check(&r.graph), r.warnings.len()))
            }));
            match outcome {
                Err(_) => panic!("{label} round {round}: the reader panicked on\n{text}"),
                Ok(Ok((Err(why), _))) => {
                    panic!("{label} round {round}: accepted a bad graph ({why}) from\n{text}")
                }
                Ok(Ok((Ok(()), _))) => accepted += 1,
                Ok(Err(e)) => {
                    let msg = e.to_string();
                    assert!(
                        msg.starts_with(label),
                        "{label} round {round}: message without the path: {msg}"
                    );
                    rejected += 1;
                }
            }
        }
    }
    (accepted, rejected)
}

#[test]
fn io_fuzz_never_panics_and_accepts_only_sane_graphs() {
    let cases = [
        (G2O_2D.to_string(), "fuzz2.g2o"),
        (G2O_2D_EDGES_ONLY.to_string(), "edges.g2o"),
        (G2O_2D_EXTENSIONS.to_string(), "robust.g2o"),
        (G2O_3D_PRIORS.to_string(), "priors3.g2o"),
        (g2o_3d(), "fuzz3.g2o"),
        (toro_2d(), "fuzz2.graph"),
        (toro_3d(), "fuzz3.graph"),
    ];
    let mut total = (0, 0);
    for (k, (text, label)) in cases.iter().enumerate() {
        // the unmutated texts are valid
        let r = read_str(text, label, None, &ReadOptions::default()).unwrap_or_else(|e| panic!("{e}"));
        check(&r.graph).unwrap();
        let (a, b) = fuzz(text, label, 0x9E37_79B9_7F4A_7C15 ^ (k as u64 + 1), 4000);
        // both outcomes are exercised
        assert!(a > 50 && b > 50, "{label}: {a} accepted, {b} rejected");
        total = (total.0 + a, total.1 + b);
    }
    eprintln!("io fuzz: {} accepted, {} rejected", total.0, total.1);
}

#[test]
fn io_fuzz_random_bytes() {
    let mut rng = Rng(12345);
    for _ in 0..2000 {
        let len = rng.below(200);
        let bytes: Vec<u8> = (0..len)
            .map(|_| match rng.below(4) {
                0 => b' ',
                1 => b'\n',
                _ => 32 + rng.below(95) as u8,
            })
            .collect();
        let text = String::from_utf8_lossy(&bytes).into_owned();
        let r = catch_unwind(AssertUnwindSafe(|| {
            read_str(&text, "r.g2o", None, &ReadOptions::default())
        }));
        match r {
            Err(_) => panic!("panicked on {text:?}"),
            Ok(Ok(rep)) => check(&rep.graph).unwrap(),
            Ok(Err(_)) => {}
        }
        assert!(catch_unwind(|| read_tum(&text, "r.tum")).is_ok());
    }
}
