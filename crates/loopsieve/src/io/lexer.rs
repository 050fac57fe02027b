//! The line lexer shared by all formats: comments, tags, format detection by tag, and
//! [`Fields`], the value tokens of one line with typed accessors whose errors name the file,
//! line and field; [`Record`] is what a format module makes of a line.

use super::checks::{unit_quaternion, MAX_ID};
use super::{g2o, toro, Format};
use crate::geometry::{Matrix, SE2, SE3};
use crate::graph::Origin;
use crate::{Error, Result};
use nalgebra::UnitQuaternion;

/// Tags of robust extensions that are known but not read: 3D max-mixtures (Vertigo's generator
/// writes `EDGE_SE3_MAXMIX` and `EDGE_SE3:QUAT_MAXMIX`, but Vertigo has no 3D max-mixture edge)
/// and g2o's contributed `EDGE_SE3:QUAT_SWITCHABLE`.
pub(super) const UNSUPPORTED_ROBUST_TAGS: [&str; 3] = [
    "EDGE_SE3_MAXMIX",
    "EDGE_SE3:QUAT_MAXMIX",
    "EDGE_SE3:QUAT_SWITCHABLE",
];

/// Names that look like g2o's prior tags but are not g2o's, with the tag g2o uses.
pub(super) const PRIOR_TAG_HINTS: [(&str, &str); 4] = [
    ("EDGE_SE2_PRIOR", "EDGE_PRIOR_SE2"),
    ("EDGE_SE2_XYPRIOR", "EDGE_PRIOR_SE2_XY"),
    ("EDGE_SE3_XYZPRIOR", "EDGE_SE3_XYZ_PRIOR"),
    ("EDGE_PRIOR_SE3", "EDGE_SE3_PRIOR"),
];

/// Longest token quoted whole in a message.
const SHOWN: usize = 40;

/// `tok` as a message quotes it: whole up to [`SHOWN`] characters, else its start and its length
/// (a 10 MB token must not make a 10 MB message).
pub(crate) fn shown(tok: &str) -> std::borrow::Cow<'_, str> {
    match tok.char_indices().nth(SHOWN) {
        None => tok.into(),
        Some((cut, _)) => format!("{}… ({} characters)", &tok[..cut], tok.chars().count()).into(),
    }
}

/// The line without its `#…` comment.
#[inline]
pub(crate) fn strip_comment(line: &str) -> &str {
    match line.find('#') {
        Some(k) => &line[..k],
        None => line,
    }
}

/// The format the first line with a g2o or TORO tag decides (`None`: no such line).
pub(super) fn detect_format(text: &str) -> Option<Format> {
    for line in text.lines() {
        let Some(tag) = strip_comment(line).split_ascii_whitespace().next() else {
            continue;
        };
        if g2o::is_tag(tag) || UNSUPPORTED_ROBUST_TAGS.contains(&tag) {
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
        let (tok, raw) = (shown(self.toks[k]), self.toks[k]);
        match raw.parse::<f64>() {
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
    pub fn id_token(&self, k: usize, raw: &str, name: &str) -> Result<i64> {
        let tok = shown(raw);
        match raw.parse::<i64>() {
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

/// One parsed line. (It lives only while its line is handled, so the size of the 3D edge
/// variant does not matter.) An edge record's `origin` says which line it was: a prior has
/// `from == to`; a switchable edge's switch values are filled in when the file is complete.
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
        origin: Origin,
    },
    Edge3 {
        from: i64,
        to: i64,
        z: SE3,
        info: Matrix<6>,
        origin: Origin,
    },
    /// Vertigo's `VERTEX_SWITCH id value`: a switch variable, not a pose.
    Switch {
        id: i64,
        value: f64,
    },
    /// Vertigo's `EDGE_SWITCH_PRIOR id mean information`.
    SwitchPrior {
        id: i64,
        mean: f64,
        information: f64,
    },
    /// g2o's `PARAMS_SE3OFFSET id x y z qx qy qz qw` (the offset of 3D priors).
    Offset3 {
        id: i64,
        pose: SE3,
    },
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{assert_has, fails, opts, planar, read, INFO};
    use super::super::{read_str, Format};
    use super::shown;
    use crate::geometry::Matrix;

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
    fn information_is_symmetric_in_xytheta_order() {
        let r = read("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 0 1 1 2 3 10 1 2 20 3 30\n").unwrap();
        let i = planar(&r).edges[0].information;
        assert_eq!(
            i,
            Matrix::<3>::new(10.0, 1.0, 2.0, 1.0, 20.0, 3.0, 2.0, 3.0, 30.0)
        );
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
    fn messages_quote_long_tokens_shortly() {
        let long = "1".repeat(10_000_000);
        let text = format!("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 {long}x 0 0\n{long}\n");
        let t = std::time::Instant::now();
        let e = crate::io::read_str(&text, "big.g2o", None, &Default::default())
            .unwrap_err()
            .to_string();
        assert!(e.len() < 300, "{} characters", e.len());
        assert!(
            e.contains("(10000001 characters)") && e.starts_with("big.g2o:2:"),
            "{e}"
        );
        assert!(t.elapsed().as_secs_f64() < 5.0);
        assert_eq!(shown("abc"), "abc");
        let tag = format!("VERTEX_SE2 0 0 0 0\n{} 1 2\n", "X".repeat(100));
        let e = crate::io::read_str(&tag, "t.g2o", None, &Default::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("XXXX… (100 characters)"), "{e}");
    }
}
