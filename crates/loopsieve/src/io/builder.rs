//! The [`Builder`]: vertices and edges of one dimension as read (by id), checked line by
//! line (duplicate ids, self-loops, SPD information) and turned into a [`PoseGraph`] (ids
//! resolved to indices, `FIX` lines applied, an edges-only file initialised).

use super::checks::is_spd;
use super::lexer::Ctx;
use crate::geometry::{Matrix, Pose};
use crate::graph::{Edge, Origin, PoseGraph};
use crate::Result;
use std::collections::HashMap;

/// Vertices and edges of one dimension, as read (ids, not yet indices).
pub(super) struct Builder<P, const D: usize> {
    vertices: Vec<(i64, P)>,
    /// First line of every vertex id (duplicate detection).
    vertex_line: HashMap<i64, usize>,
    edges: Vec<(i64, i64, P, Matrix<D>, Origin)>,
    edge_lines: Vec<usize>,
    vertex_tag: &'static str,
    repair: bool,
    /// Lines whose information matrix was replaced by its diagonal.
    pub(super) repaired: Vec<usize>,
}

impl<P: Pose<D>, const D: usize> Builder<P, D> {
    pub(super) fn new(vertex_tag: &'static str, repair: bool) -> Self {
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

    pub(super) fn vertex(&mut self, ctx: Ctx, id: i64, pose: P) -> Result<()> {
        if let Some(&first) = self.vertex_line.get(&id) {
            return Err(ctx.err(format!(
                "duplicate vertex id {id}: it was first defined on line {first}; expected every vertex id once"
            )));
        }
        self.vertex_line.insert(id, ctx.line);
        self.vertices.push((id, pose));
        Ok(())
    }

    #[allow(clippy::too_many_arguments)]
    pub(super) fn edge(
        &mut self,
        ctx: Ctx,
        tag: &str,
        from: i64,
        to: i64,
        z: P,
        mut info: Matrix<D>,
        origin: Origin,
    ) -> Result<()> {
        let prior = matches!(origin, Origin::PosePrior { .. } | Origin::PositionPrior { .. });
        if from == to && !prior {
            return Err(ctx.err(format!(
                "self-loop edge {from} → {to} ({tag}); expected an edge between two different vertices"
            )));
        }
        let what = if prior {
            format!("the prior on vertex {from} ({tag})")
        } else {
            format!("edge {from} → {to} ({tag})")
        };
        // a position prior has no rotational information: its translation block must be SPD
        let position = matches!(origin, Origin::PositionPrior { .. });
        let spd = |m: &Matrix<D>| {
            if !position {
                return is_spd(m);
            }
            let mut m = *m;
            for r in P::SPACE_DIM..D {
                m[(r, r)] = 1.0;
            }
            is_spd(&m)
        };
        if !spd(&info) {
            let diagonal = Matrix::<D>::from_diagonal(&info.diagonal());
            if self.repair && spd(&diagonal) {
                info = diagonal;
                self.repaired.push(ctx.line);
            } else {
                return Err(ctx.err(format!(
                    "information matrix of {what} is not symmetric positive definite \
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
        self.edges.push((from, to, z, info, origin));
        self.edge_lines.push(ctx.line);
        Ok(())
    }

    /// Every edge's origin with its line, for what only the whole file decides (switches).
    pub(super) fn origins_mut(&mut self) -> impl Iterator<Item = (&mut Origin, usize)> {
        self.edges
            .iter_mut()
            .map(|e| &mut e.4)
            .zip(self.edge_lines.iter().copied())
    }

    /// True when `id` is a pose vertex of the file.
    pub(super) fn has_vertex(&self, id: i64) -> bool {
        self.vertex_line.contains_key(&id)
    }

    /// The graph, and whether its poses were initialised (no vertex lines).
    pub(super) fn finish(self, path: &str, fixes: &[(i64, usize)]) -> Result<(PoseGraph<P, D>, bool)> {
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
        for ((from, to, z, info, origin), line) in edges.into_iter().zip(edge_lines) {
            let index = |id: i64| {
                graph.ids.binary_search(&id).map_err(|_| {
                    Ctx { path, line }.err(format!(
                        "edge {from} → {to} refers to vertex {id}, which no {vertex_tag} line defines; \
                         expected every edge endpoint to be a vertex of the file"
                    ))
                })
            };
            let (f, t) = (index(from)?, index(to)?);
            graph.edges.push(Edge {
                origin,
                ..Edge::new(f, t, z, info)
            });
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

/// One warning summarising the information matrices replaced by their diagonals.
pub(super) fn note_repairs(warnings: &mut Vec<String>, path: &str, lines: Vec<usize>) {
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

#[cfg(test)]
mod tests {
    use super::super::testutil::{assert_has, fails, planar, read, INFO};
    use crate::geometry::{Pose, SE2};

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
    fn io_error_fix_of_unknown_vertex() {
        let e = fails("VERTEX_SE2 0 0 0 0\nFIX 0\nFIX 7\n");
        assert_has(&e, &["t.g2o:3:", "FIX 7", "no vertex with id 7"]);
        assert_has(
            &fails("VERTEX_SE2 0 0 0 0\nFIX x\n"),
            &["t.g2o:2:", "`x`", "not an integer"],
        );
    }
}
