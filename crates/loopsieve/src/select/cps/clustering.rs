//! Stage A-1 of CPS: spatial clustering of loop closures by their vertex indices (the RRR
//! clustering of Latif, Cadena & Neira, as the CPS authors use it).
//!
//! Loop closures are visited in lexicographic order of `(from, to)`. For a loop closure let
//! `a = max(from, to)` and `b = min(from, to)`. A cluster keeps the bounds `[a_low, a_high]` and
//! `[b_low, b_high]` of its members; a loop closure joins the first cluster (in creation order)
//! with `(|a − a_high| < T or |a − a_low| < T)` and `(|b − b_high| < T or |b − b_low| < T)` and
//! widens its bounds, otherwise it starts a new cluster. Clusters never merge.

/// One spatial cluster: its members (indices into the caller's list, in visiting order) and the
/// index bounds of their larger (`a`) and smaller (`b`) endpoints.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Cluster {
    pub members: Vec<usize>,
    pub a_low: usize,
    pub a_high: usize,
    pub b_low: usize,
    pub b_high: usize,
}

impl Cluster {
    fn admits(&self, a: usize, b: usize, window: usize) -> bool {
        let near = |x: usize, y: usize| x.abs_diff(y) < window;
        (near(a, self.a_high) || near(a, self.a_low)) && (near(b, self.b_high) || near(b, self.b_low))
    }
}

/// Clusters the loop closures `pairs[i] = (from, to)` (vertex indices) with index window `window`
/// (T). Every loop closure is in exactly one cluster; clusters are numbered in creation order.
pub fn cluster(pairs: &[(usize, usize)], window: usize) -> Vec<Cluster> {
    let mut order: Vec<usize> = (0..pairs.len()).collect();
    order.sort_by_key(|&i| (pairs[i], i));
    let mut clusters: Vec<Cluster> = Vec::new();
    for i in order {
        let (f, t) = pairs[i];
        let (a, b) = (f.max(t), f.min(t));
        match clusters.iter_mut().find(|c| c.admits(a, b, window)) {
            Some(c) => {
                c.members.push(i);
                c.a_low = c.a_low.min(a);
                c.a_high = c.a_high.max(a);
                c.b_low = c.b_low.min(b);
                c.b_high = c.b_high.max(b);
            }
            None => clusters.push(Cluster {
                members: vec![i],
                a_low: a,
                a_high: a,
                b_low: b,
                b_high: b,
            }),
        }
    }
    clusters
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neighbours_join_and_far_ones_start_new_clusters() {
        // a revisit 100..110 → 0..10, a second one 300..305 → 50..55, and a loner
        let mut pairs = vec![];
        for k in 0..10 {
            pairs.push((100 + k, k));
        }
        for k in 0..5 {
            pairs.push((50 + k, 300 + k)); // from < to: a and b are swapped
        }
        pairs.push((1000, 700));
        let c = cluster(&pairs, 10);
        assert_eq!(c.len(), 3);
        // visiting order is lexicographic in (from, to): the (50.., 300..) group comes first
        assert_eq!(c[0].members, (10..15).collect::<Vec<_>>());
        assert_eq!(
            (c[0].a_low, c[0].a_high, c[0].b_low, c[0].b_high),
            (300, 304, 50, 54)
        );
        assert_eq!(c[1].members, (0..10).collect::<Vec<_>>());
        assert_eq!(
            (c[1].a_low, c[1].a_high, c[1].b_low, c[1].b_high),
            (100, 109, 0, 9)
        );
        assert_eq!(c[2].members, vec![15]);
    }

    #[test]
    fn window_is_strict_and_bounds_widen() {
        // (30, 0) is 10 away from (20, 0): a new cluster with T = 10, the same one with T = 11
        let pairs = vec![(20, 0), (30, 0), (31, 1)];
        let c = cluster(&pairs, 10);
        assert_eq!(c.len(), 2);
        assert_eq!(c[0].members, vec![0]);
        assert_eq!(c[1].members, vec![1, 2]);
        let c = cluster(&pairs, 11);
        assert_eq!(c.len(), 1);
        assert_eq!((c[0].a_low, c[0].a_high, c[0].b_low, c[0].b_high), (20, 31, 0, 1));
    }

    #[test]
    fn joins_the_first_admitting_cluster_and_never_merges() {
        // (102, 8) is admitted by both clusters and joins the first; the widened first cluster
        // then overlaps the second, which stays separate
        let pairs = vec![(100, 0), (101, 15), (102, 8)];
        let c = cluster(&pairs, 10);
        assert_eq!(c.len(), 2);
        assert_eq!(c[0].members, vec![0, 2]);
        assert_eq!(c[1].members, vec![1]);
    }
}
