//! The [`Reader`]: the line loop of [`super::read_str`]. Each line is lexed, `FIX` lines
//! are collected, the rest go to the format's parser, and the records to a [`Builder`] of
//! the dimension the first record fixes; unknown tags fail or are skipped with capped
//! warnings.

use super::builder::{note_repairs, Builder};
use super::lexer::{strip_comment, Ctx, Fields, Record, PRIOR_TAG_HINTS, UNSUPPORTED_ROBUST_TAGS};
use super::{g2o, toro, Format, ReadOptions, ReadReport};
use crate::geometry::{Pose, SE2, SE3};
use crate::graph::{AnyGraph, Origin};
use crate::Result;
use std::collections::HashMap;

enum Body {
    Empty,
    Planar(Builder<SE2, 3>),
    Spatial(Builder<SE3, 6>),
}

/// Warnings printed individually per skipped tag before they are only counted.
const WARNINGS_PER_TAG: usize = 10;

/// The state of reading one file, line by line.
pub(super) struct Reader<'a> {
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
    /// Vertigo's switch vertices: id → (value, line).
    switches: HashMap<i64, (f64, usize)>,
    /// Vertigo's switch priors: (switch id, mean, information, line), in file order.
    switch_priors: Vec<(i64, f64, f64, usize)>,
    /// g2o's `PARAMS_SE3OFFSET` lines: id → (offset, line).
    offsets: HashMap<i64, (SE3, usize)>,
}

impl<'a> Reader<'a> {
    pub(super) fn new(path: &'a str, format: Format, opts: &'a ReadOptions) -> Self {
        Reader {
            path,
            format,
            opts,
            body: Body::Empty,
            first: (0, String::new()),
            fixes: Vec::new(),
            warnings: Vec::new(),
            skipped: Vec::new(),
            switches: HashMap::new(),
            switch_priors: Vec::new(),
            offsets: HashMap::new(),
        }
    }

    pub(super) fn line(&mut self, line: usize, raw: &str) -> Result<()> {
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
        let unsupported = UNSUPPORTED_ROBUST_TAGS.contains(&tag);
        let (other, other_is_tag) = match self.format {
            Format::G2o => (Format::Toro, toro::is_tag(tag)),
            Format::Toro => (Format::G2o, g2o::is_tag(tag)),
        };
        if !self.opts.skip_unknown {
            let hint = PRIOR_TAG_HINTS.iter().find(|(t, _)| *t == tag);
            let message = if unsupported {
                format!(
                    "{tag} is a robust-extension tag this reader does not support (Vertigo has no 3D \
                     max-mixture edge; g2o's EDGE_SE3:QUAT_SWITCHABLE is not Vertigo's); expected \
                     EDGE_SE3_SWITCHABLE or a plain EDGE_SE3:QUAT (or read with skip_unknown)"
                )
            } else if let (Some((_, g2o_tag)), Format::G2o) = (hint, self.format) {
                format!(
                    "unknown tag {tag}; g2o's tag for this prior is {g2o_tag} (expected one of {} or FIX)",
                    self.expected_tags()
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
                    "unknown tag {}; expected one of {} or FIX (or read with skip_unknown to skip such lines)",
                    super::lexer::shown(tag),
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
            let what = if unsupported {
                format!("skipped {tag} (robust extension, not supported; the line is ignored)")
            } else {
                format!("skipped unknown tag {tag}")
            };
            self.warnings.push(format!("{}:{}: {what}", ctx.path, ctx.line));
        }
        Ok(())
    }

    fn expected_tags(&self) -> &'static str {
        match self.format {
            Format::G2o => {
                "VERTEX_SE2, EDGE_SE2, VERTEX_SE3:QUAT, EDGE_SE3:QUAT, a prior (EDGE_PRIOR_SE2…), a \
                 Vertigo tag (docs/formats.md)"
            }
            Format::Toro => "VERTEX2, EDGE2, VERTEX, EDGE, VERTEX3, EDGE3",
        }
    }

    fn add(&mut self, ctx: Ctx, tag: &str, record: Record) -> Result<()> {
        // records that are no pose vertex or edge: they do not decide the dimension
        match record {
            Record::Switch { id, value } => {
                if let Some((_, first)) = self.switches.get(&id) {
                    return Err(ctx.err(format!(
                        "duplicate switch id {id}: it was first defined on line {first}; expected every \
                         VERTEX_SWITCH id once"
                    )));
                }
                self.switches.insert(id, (value, ctx.line));
                return Ok(());
            }
            Record::SwitchPrior {
                id,
                mean,
                information,
            } => {
                if let Some(&(_, _, _, first)) = self.switch_priors.iter().find(|p| p.0 == id) {
                    return Err(ctx.err(format!(
                        "a second EDGE_SWITCH_PRIOR for switch {id} (the first is on line {first}); \
                         expected one prior per switch"
                    )));
                }
                self.switch_priors.push((id, mean, information, ctx.line));
                return Ok(());
            }
            Record::Offset3 { id, pose } => {
                if let Some((_, first)) = self.offsets.get(&id) {
                    return Err(ctx.err(format!(
                        "duplicate PARAMS_SE3OFFSET id {id}: it was first defined on line {first}; \
                         expected every parameter id once"
                    )));
                }
                self.offsets.insert(id, (pose, ctx.line));
                return Ok(());
            }
            _ => {}
        }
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
            (
                Body::Planar(b),
                Record::Edge2 {
                    from,
                    to,
                    z,
                    info,
                    origin,
                },
            ) => b.edge(ctx, tag, from, to, z, info, origin),
            (Body::Spatial(b), Record::Vertex3 { id, pose }) => b.vertex(ctx, id, pose),
            (
                Body::Spatial(b),
                Record::Edge3 {
                    from,
                    to,
                    z,
                    info,
                    origin,
                },
            ) => b.edge(ctx, tag, from, to, z, info, origin),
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

    pub(super) fn finish(self) -> Result<ReadReport> {
        let Reader {
            path,
            mut body,
            fixes,
            mut warnings,
            skipped,
            switches,
            switch_priors,
            offsets,
            ..
        } = self;
        let ctx = |line| Ctx { path, line };
        match &mut body {
            Body::Empty => {}
            Body::Planar(b) => {
                if let Some((id, (_, line))) = offsets.iter().min_by_key(|(_, (_, l))| *l) {
                    return Err(ctx(*line).err(format!(
                        "PARAMS_SE3OFFSET {id} is a parameter of 3D priors, but the file is 2D; expected \
                         no PARAMS_SE3OFFSET line in a 2D file"
                    )));
                }
                resolve_switches(b, path, &switches, &switch_priors, &mut warnings)?;
            }
            Body::Spatial(b) => {
                check_offsets(b, path, &offsets)?;
                resolve_switches(b, path, &switches, &switch_priors, &mut warnings)?;
            }
        }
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

/// Every 3D prior's offset parameter is defined and is the identity (the only offset read: a
/// prior with another offset measures `X·P`, which this model does not have).
fn check_offsets(b: &mut Builder<SE3, 6>, path: &str, offsets: &HashMap<i64, (SE3, usize)>) -> Result<()> {
    for (origin, line) in b.origins_mut() {
        let (Origin::PosePrior { parameter } | Origin::PositionPrior { parameter }) = *origin else {
            continue;
        };
        match offsets.get(&parameter) {
            None => {
                return Err(Ctx { path, line }.err(format!(
                    "the prior refers to offset parameter {parameter}, which no PARAMS_SE3OFFSET line \
                     defines; expected a line `PARAMS_SE3OFFSET {parameter} 0 0 0 0 0 0 1` (g2o needs it too)"
                )))
            }
            Some((pose, pline)) => {
                let v = pose.to_xyz_quat();
                if v != [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] {
                    return Err(Ctx { path, line }.err(format!(
                        "the prior uses offset parameter {parameter} (line {pline}), which is not the \
                         identity; priors with an offset are not supported: expected \
                         `PARAMS_SE3OFFSET {parameter} 0 0 0 0 0 0 1` (or the prior measured at the vertex \
                         itself)"
                    )));
                }
            }
        }
    }
    Ok(())
}

/// Fills in every switchable edge's switch value and prior, checking that its switch exists, is
/// no pose and switches only it; a prior of a switch no line defines is an error, a switch no
/// edge uses a warning.
fn resolve_switches<P: Pose<D>, const D: usize>(
    b: &mut Builder<P, D>,
    path: &str,
    switches: &HashMap<i64, (f64, usize)>,
    priors: &[(i64, f64, f64, usize)],
    warnings: &mut Vec<String>,
) -> Result<()> {
    let ctx = |line| Ctx { path, line };
    let mut sorted: Vec<(&i64, &(f64, usize))> = switches.iter().collect();
    sorted.sort_unstable_by_key(|(_, (_, line))| *line);
    for (id, (_, line)) in &sorted {
        if b.has_vertex(**id) {
            return Err(ctx(*line).err(format!(
                "switch id {id} is also the id of a pose vertex; expected switch ids apart from the pose \
                 ids (g2o keeps them in one id space)"
            )));
        }
    }
    if let Some(&(id, _, _, line)) = priors.iter().find(|p| !switches.contains_key(&p.0)) {
        return Err(ctx(line).err(format!(
            "EDGE_SWITCH_PRIOR of switch {id}, which no VERTEX_SWITCH line defines; expected a line \
             `VERTEX_SWITCH {id} 1` for it"
        )));
    }
    let mut user: HashMap<i64, usize> = HashMap::new();
    for (origin, line) in b.origins_mut() {
        let Origin::Switchable {
            switch,
            initial,
            prior,
        } = origin
        else {
            continue;
        };
        let Some(&(value, _)) = switches.get(switch) else {
            return Err(ctx(line).err(format!(
                "the switchable edge refers to switch {switch}, which no VERTEX_SWITCH line defines; \
                 expected a line `VERTEX_SWITCH {switch} 1` (and its EDGE_SWITCH_PRIOR)"
            )));
        };
        if let Some(first) = user.insert(*switch, line) {
            return Err(ctx(line).err(format!(
                "switch {switch} already switches the edge on line {first}; expected one switch per \
                 switchable edge"
            )));
        }
        *initial = value;
        *prior = priors.iter().find(|p| p.0 == *switch).map(|p| (p.1, p.2));
    }
    let unused = sorted.iter().filter(|(id, _)| !user.contains_key(id)).count();
    if unused > 0 {
        warnings.push(format!(
            "{path}: {unused} switch vertices no switchable edge uses were ignored (the first on line {})",
            sorted
                .iter()
                .find(|(id, _)| !user.contains_key(id))
                .map_or(0, |(_, (_, l))| *l)
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{assert_has, fails, opts, planar, read};
    use super::super::{read_str, ReadOptions};
    use super::WARNINGS_PER_TAG;
    use crate::geometry::SE2;
    use crate::Error;

    #[test]
    fn comments_blank_lines_crlf_and_order() {
        let text =
            "\u{feff}# header\r\n\r\nVERTEX_SE2 5 1 2 0.5 # trailing\r\n   \r\nVERTEX_SE2 -3 0 0 0\r\n\
                    VERTEX_SE2 2 4 5 6\r\nFIX 5\r\nEDGE_SE2 5 -3 1 0 0 1 0 0 1 0 1\r\n\
                    EDGE_SE2 -3 2 1 0 0 1 0 0 1 0 1 #c\r\nFIX -3 5";
        let r = read(text).unwrap();
        let g = planar(&r);
        assert!(!r.initialized);
        // the last line ends in a number without a newline: said, since it may have been cut
        assert_eq!(r.warnings.len(), 1);
        assert_has(&r.warnings[0], &[":10:", "without a newline"]);
        assert_eq!(g.ids, vec![-3, 2, 5]);
        assert_eq!(g.poses[2], SE2::new(1.0, 2.0, 0.5));
        assert_eq!(g.poses[1], SE2::new(4.0, 5.0, 6.0)); // 6 rad is wrapped
        assert!(g.poses[1].theta <= std::f64::consts::PI);
        assert_eq!((g.edges[0].from, g.edges[0].to), (2, 0));
        assert_eq!((g.edges[1].from, g.edges[1].to), (0, 1));
        assert_eq!(g.fixed, vec![2, 0]);
    }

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
    fn io_error_unsupported_robust_tags_and_prior_tag_hints() {
        let info21 = "1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 1 0 0 1 0 1";
        for l in [
            format!("EDGE_SE3_MAXMIX 0 1 1e-07 0 0 0 0 0 0 1 {info21}"),
            format!("EDGE_SE3:QUAT_MAXMIX 0 1 1e-07 0 0 0 0 0 0 1 {info21}"),
            format!("EDGE_SE3:QUAT_SWITCHABLE 0 1 10 0 0 0 0 0 0 1 {info21}"),
        ] {
            let text = format!("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0 1\n{l}\n");
            let tag = l.split(' ').next().unwrap();
            assert_has(&fails(&text), &["t.g2o:3:", tag, "not support"]);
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
            assert_has(&r.warnings[0], &["t.g2o:3:", tag, "robust extension"]);
        }
        // names that are not g2o's: the message names g2o's tag
        for (wrong, right) in [
            ("EDGE_SE2_PRIOR", "EDGE_PRIOR_SE2"),
            ("EDGE_SE2_XYPRIOR", "EDGE_PRIOR_SE2_XY"),
            ("EDGE_SE3_XYZPRIOR", "EDGE_SE3_XYZ_PRIOR"),
        ] {
            let e = fails(&format!("VERTEX_SE2 0 0 0 0\n{wrong} 0 1 2 3 1 0 0 1 0 1\n"));
            assert_has(&e, &["t.g2o:2:", wrong, right]);
        }
        // a file of only switch lines: no poses
        let e = read_str("VERTEX_SWITCH 1 1\n", "t.g2o", None, &opts());
        assert_has(&e.unwrap_err().to_string(), &["no vertices or edges"]);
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
}
