//! Stage A-1 of CPS: spatial clustering of loop closures by their vertex indices (the RRR
//! clustering of Latif, Cadena & Neira, as the CPS authors use it).
//!
//! Loop closures are visited in lexicographic order of `(from, to)`. For a loop closure let
//! `a = max(from, to)` and `b = min(from, to)`. A cluster keeps the bounds `[a_low, a_high]` and
//! `[b_low, b_high]` of its members; a loop closure joins the first cluster (in creation order)
//! with `(|a − a_high| < T or |a − a_low| < T)` and `(|b − b_high| < T or |b − b_low| < T)` and
//! widens its bounds, otherwise it starts a new cluster. Clusters never merge.

use crate::graph::Edge;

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
    /// A cluster of loop closure `i` alone, `a` and `b` its larger and smaller endpoint.
    fn start(i: usize, a: usize, b: usize) -> Cluster {
        Cluster {
            members: vec![i],
            a_low: a,
            a_high: a,
            b_low: b,
            b_high: b,
        }
    }

    /// Adds loop closure `i` and widens the bounds.
    fn join(&mut self, i: usize, a: usize, b: usize) {
        self.members.push(i);
        self.a_low = self.a_low.min(a);
        self.a_high = self.a_high.max(a);
        self.b_low = self.b_low.min(b);
        self.b_high = self.b_high.max(b);
    }

    fn admits(&self, a: usize, b: usize, window: usize) -> bool {
        let near = |x: usize, y: usize| x.abs_diff(y) < window;
        (near(a, self.a_high) || near(a, self.a_low)) && (near(b, self.b_high) || near(b, self.b_low))
    }
}

/// Clusters the loop closures `pairs[i] = (from, to)` (vertex indices) with index window `window`
/// (T). Every loop closure is in exactly one cluster; clusters are numbered in creation order.
///
/// The first admitting cluster is found through an index instead of a scan of every cluster: a
/// cluster can admit `a` only if `a_low` or `a_high` is within T of it, i.e. in bucket
/// `⌊a / T⌋ − 1 … ⌊a / T⌋ + 1` of the clusters' `a_low` and `a_high` values, and of the candidates
/// there the lowest-numbered admitting one is the first in creation order — the scan's choice, at
/// O(candidates) per loop closure instead of O(clusters) (every online update of CPS clusters all
/// the loop closures so far afresh: manhattan with 30 % outliers, 2,792 of them).
pub fn cluster(pairs: &[(usize, usize)], window: usize) -> Vec<Cluster> {
    let mut order: Vec<usize> = (0..pairs.len()).collect();
    order.sort_by_key(|&i| (pairs[i], i));
    let mut clusters: Vec<Cluster> = Vec::new();
    // buckets `width` wide (a window of 0 admits nothing: any width finds no candidate to admit)
    let width = window.max(1);
    let top = pairs.iter().map(|&(f, t)| f.max(t)).max().unwrap_or(0);
    let mut index = BoundIndex::new(top / width + 1);
    let mut candidates: Vec<u32> = Vec::new();
    for i in order {
        let (f, t) = pairs[i];
        let (a, b) = (f.max(t), f.min(t));
        let bucket = a / width;
        candidates.clear();
        for k in bucket.saturating_sub(1)..=(bucket + 1).min(index.buckets() - 1) {
            candidates.extend_from_slice(&index.low[k]);
            candidates.extend_from_slice(&index.high[k]);
        }
        let first = (candidates.iter().map(|&c| c as usize))
            .filter(|&c| clusters[c].admits(a, b, window))
            .min();
        match first {
            Some(c) => {
                let before = (clusters[c].a_low, clusters[c].a_high);
                clusters[c].join(i, a, b);
                index.moved(c, before, (clusters[c].a_low, clusters[c].a_high), width);
            }
            None => {
                index.low[bucket].push(clusters.len() as u32);
                index.high[bucket].push(clusters.len() as u32);
                clusters.push(Cluster::start(i, a, b));
            }
        }
    }
    clusters
}

/// [`cluster`] of the loop closures `lcs` (indices into `edges`) by their endpoints; members
/// index `lcs`.
pub fn cluster_edges<P, const D: usize>(edges: &[Edge<P, D>], lcs: &[usize], window: usize) -> Vec<Cluster> {
    let pairs: Vec<(usize, usize)> = lcs.iter().map(|&k| (edges[k].from, edges[k].to)).collect();
    cluster(&pairs, window)
}

/// The clusters by the bucket (`value / width`) of their `a_low` and of their `a_high`.
struct BoundIndex {
    low: Vec<Vec<u32>>,
    high: Vec<Vec<u32>>,
}

impl BoundIndex {
    fn new(buckets: usize) -> BoundIndex {
        BoundIndex {
            low: vec![Vec::new(); buckets],
            high: vec![Vec::new(); buckets],
        }
    }

    fn buckets(&self) -> usize {
        self.low.len()
    }

    /// Cluster `c`'s `a` bounds went from `before` to `after`.
    fn moved(&mut self, c: usize, before: (usize, usize), after: (usize, usize), width: usize) {
        let shift = |lists: &mut [Vec<u32>], from: usize, to: usize| {
            if from / width != to / width {
                let list = &mut lists[from / width];
                let at = list
                    .iter()
                    .position(|&x| x as usize == c)
                    .expect("indexed cluster");
                list.swap_remove(at);
                lists[to / width].push(c as u32);
            }
        };
        shift(&mut self.low, before.0, after.0);
        shift(&mut self.high, before.1, after.1);
    }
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

    /// The scan over every cluster in creation order: the definition the index must reproduce.
    fn scanned(pairs: &[(usize, usize)], window: usize) -> Vec<Cluster> {
        let mut order: Vec<usize> = (0..pairs.len()).collect();
        order.sort_by_key(|&i| (pairs[i], i));
        let mut clusters: Vec<Cluster> = Vec::new();
        for i in order {
            let (f, t) = pairs[i];
            let (a, b) = (f.max(t), f.min(t));
            match clusters.iter_mut().find(|c| c.admits(a, b, window)) {
                Some(c) => c.join(i, a, b),
                None => clusters.push(Cluster::start(i, a, b)),
            }
        }
        clusters
    }

    #[test]
    fn the_index_finds_what_the_scan_finds() {
        // seeded pairs: revisits (runs of neighbouring pairs, which widen clusters across
        // buckets), scattered singletons and duplicates, at windows from 0 to larger than the graph
        let mut state = 0x9e3779b97f4a7c15u64;
        let mut next = |m: usize| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % m as u64) as usize
        };
        for round in 0..40 {
            let n = 50 + next(3000);
            let mut pairs = Vec::new();
            for _ in 0..next(400) {
                let (a, b) = (next(n), next(n));
                let run = 1 + next(30);
                for k in 0..run {
                    let (f, t) = ((a + k).min(n - 1), (b + k / 2).min(n - 1));
                    pairs.push(if round % 2 == 0 { (f, t) } else { (t, f) });
                }
                if next(5) == 0 {
                    pairs.push(*pairs.last().unwrap());
                }
            }
            for window in [0, 1, 3, 10, 50, 4000] {
                assert_eq!(
                    cluster(&pairs, window),
                    scanned(&pairs, window),
                    "round {round}, window {window}"
                );
            }
        }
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
