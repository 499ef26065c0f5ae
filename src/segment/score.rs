//! Scoring segmentations: against ground-truth apple instances (purity, over- and
//! under-segmentation), and against another partition (agreement after one-to-one matching).
//!
//! **Instance scores** ([`score_instances`]). Ground truth is per point: a class label (0 =
//! apple) and an instance id (≥ 0 for a fruit, −1 otherwise). For every apple instance `g` the
//! predicted segments overlapping it are counted; a segment is *significant* for `g` when it
//! holds at least `min_fraction` of `g`'s points.
//! - `g` is **over-segmented** when ≥ 2 segments are significant for it;
//! - `g` is **under-segmented** when its main segment (largest overlap) is significant for
//!   another apple instance too (two fruits in one segment);
//! - `g` is **missed** when no segment is significant for it (mostly unassigned).
//!
//! An *apple segment* is a segment whose majority ground-truth class is apple. Its **instance
//! purity** is the fraction of its points in its majority instance; its **class purity** the
//! fraction labelled apple. Both are reported point-weighted over apple segments.
//!
//! **Partition agreement** ([`partition_agreement`]). Two labelings of the same points are
//! compared as partitions (−1 is one more class, as in the oracle's `rgbgrow_ref.py`): after a
//! one-to-one matching of their classes, the fraction of points whose classes are matched. The
//! matching is greedy by descending overlap, which is a lower bound on the optimal (Hungarian)
//! agreement, so a threshold that holds here holds for the optimum.

use crate::error::{Error, Result};
use std::collections::{BTreeMap, HashMap};

/// Parameters of [`score_instances`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoreParams {
    /// A segment is significant for an instance when it holds at least this fraction of it.
    pub min_fraction: f64,
    /// Class id of apples in the ground-truth labels.
    pub apple_label: i32,
    /// Instances with fewer points are left out of the instance scores (a fruit seen by a
    /// handful of points cannot survive any minimum segment size).
    pub min_instance_points: usize,
}

impl Default for ScoreParams {
    fn default() -> Self {
        ScoreParams {
            min_fraction: 0.1,
            apple_label: 0,
            min_instance_points: 1,
        }
    }
}

/// Scores of a segmentation against ground-truth apple instances.
#[derive(Debug, Clone, PartialEq)]
pub struct InstanceScore {
    /// Ground-truth apple instances with at least `min_instance_points` points.
    pub n_instances: usize,
    /// Predicted segments.
    pub n_segments: usize,
    /// Segments whose majority class is apple.
    pub n_apple_segments: usize,
    /// Point-weighted instance purity of the apple segments (1 = each holds one fruit only).
    pub apple_purity: f64,
    /// Point-weighted fraction of apple-labelled points in the apple segments.
    pub apple_class_purity: f64,
    /// Fraction of instances split into ≥ 2 significant segments.
    pub over_segmented: f64,
    /// Fraction of instances whose main segment is significant for another instance too.
    pub under_segmented: f64,
    /// Fraction of instances with no significant segment.
    pub missed: f64,
    /// Mean number of significant segments per instance.
    pub segments_per_instance: f64,
    /// Mean fraction of an instance's points in its main segment.
    pub mean_coverage: f64,
}

/// Scores `labels` (predicted segment per point, −1 = none) against ground-truth classes and
/// instances (see the module docs). Errors on length mismatches.
pub fn score_instances(
    labels: &[i32],
    gt_labels: &[i32],
    gt_instances: &[i32],
    params: &ScoreParams,
) -> Result<InstanceScore> {
    let n = labels.len();
    if gt_labels.len() != n || gt_instances.len() != n {
        return Err(Error::InvalidInput(format!(
            "scoring: {n} predicted labels, {} ground-truth labels, {} instances",
            gt_labels.len(),
            gt_instances.len()
        )));
    }
    let apple = |i: usize| gt_labels[i] == params.apple_label && gt_instances[i] >= 0;
    // Overlaps (instance, segment) → count, instance sizes, segment sizes.
    let mut overlap: HashMap<(i32, i32), usize> = HashMap::new();
    let mut inst_size: BTreeMap<i32, usize> = BTreeMap::new();
    let mut seg_size: HashMap<i32, usize> = HashMap::new();
    let mut seg_apple: HashMap<i32, usize> = HashMap::new();
    for i in 0..n {
        let s = labels[i];
        if s >= 0 {
            *seg_size.entry(s).or_default() += 1;
            if gt_labels[i] == params.apple_label {
                *seg_apple.entry(s).or_default() += 1;
            }
        }
        if apple(i) {
            *inst_size.entry(gt_instances[i]).or_default() += 1;
            if s >= 0 {
                *overlap.entry((gt_instances[i], s)).or_default() += 1;
            }
        }
    }
    inst_size.retain(|_, &mut c| c >= params.min_instance_points);
    overlap.retain(|&(g, _), _| inst_size.contains_key(&g));
    // Per instance: significant segments and main segment.
    let mut by_inst: HashMap<i32, Vec<(i32, usize)>> = HashMap::new();
    let mut by_seg: HashMap<i32, Vec<(i32, usize)>> = HashMap::new();
    for (&(g, s), &c) in &overlap {
        by_inst.entry(g).or_default().push((s, c));
        by_seg.entry(s).or_default().push((g, c));
    }
    let significant = |g: i32, c: usize| {
        c as f64 >= params.min_fraction * inst_size.get(&g).copied().unwrap_or(0) as f64
    };
    let (mut over, mut under, mut missed) = (0usize, 0usize, 0usize);
    let (mut sig_total, mut cov_total) = (0usize, 0f64);
    for (&g, &size) in &inst_size {
        let segs = by_inst.get(&g).map(Vec::as_slice).unwrap_or(&[]);
        let sig = segs.iter().filter(|&&(_, c)| significant(g, c)).count();
        sig_total += sig;
        if sig >= 2 {
            over += 1;
        }
        if sig == 0 {
            missed += 1;
        }
        if let Some(&(main, c)) = segs.iter().max_by(|a, b| a.1.cmp(&b.1).then(b.0.cmp(&a.0))) {
            cov_total += c as f64 / size as f64;
            let shared = by_seg
                .get(&main)
                .is_some_and(|v| v.iter().any(|&(h, ch)| h != g && significant(h, ch)));
            if shared && significant(g, c) {
                under += 1;
            }
        }
    }
    // Apple segments: majority class apple.
    let (mut pts, mut pure, mut class_pure, mut n_apple_segments) = (0usize, 0usize, 0usize, 0);
    for (&s, &size) in &seg_size {
        let a = seg_apple.get(&s).copied().unwrap_or(0);
        if 2 * a <= size {
            continue;
        }
        n_apple_segments += 1;
        pts += size;
        class_pure += a;
        pure += by_seg
            .get(&s)
            .and_then(|v| v.iter().map(|&(_, c)| c).max())
            .unwrap_or(0);
    }
    let ni = inst_size.len();
    let frac = |a: usize| if ni == 0 { 0.0 } else { a as f64 / ni as f64 };
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    Ok(InstanceScore {
        n_instances: ni,
        n_segments: seg_size.len(),
        n_apple_segments,
        apple_purity: ratio(pure, pts),
        apple_class_purity: ratio(class_pure, pts),
        over_segmented: frac(over),
        under_segmented: frac(under),
        missed: frac(missed),
        segments_per_instance: frac(sig_total),
        mean_coverage: if ni == 0 { 0.0 } else { cov_total / ni as f64 },
    })
}

/// Agreement between two partitions of the same points (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct PartitionAgreement {
    /// The partitions are identical up to relabelling (−1 must map to −1).
    pub identical: bool,
    /// Fraction of points in matched classes after greedy one-to-one matching (≤ optimal).
    pub points_agreeing: f64,
    /// Number of clusters (labels ≥ 0) in `a` and in `b`.
    pub n_clusters: (usize, usize),
}

/// Compares two labelings of the same points as partitions. Errors on a length mismatch.
pub fn partition_agreement(a: &[i32], b: &[i32]) -> Result<PartitionAgreement> {
    if a.len() != b.len() {
        return Err(Error::InvalidInput(format!(
            "partition agreement: {} vs {} labels",
            a.len(),
            b.len()
        )));
    }
    let count = |l: &[i32]| {
        let mut u: Vec<i32> = l.iter().copied().filter(|&x| x >= 0).collect();
        u.sort_unstable();
        u.dedup();
        u.len()
    };
    let n_clusters = (count(a), count(b));
    let mut pairs: HashMap<(i32, i32), usize> = HashMap::new();
    for (&x, &y) in a.iter().zip(b) {
        *pairs.entry((x.max(-1), y.max(-1))).or_default() += 1;
    }
    // Identical iff the pair map is a bijection that maps -1 to -1 only.
    let mut fa: HashMap<i32, i32> = HashMap::new();
    let mut fb: HashMap<i32, i32> = HashMap::new();
    let mut identical = true;
    for &(x, y) in pairs.keys() {
        if fa.insert(x, y).is_some_and(|o| o != y) || fb.insert(y, x).is_some_and(|o| o != x) {
            identical = false;
        }
        if (x < 0) != (y < 0) {
            identical = false;
        }
    }
    let mut list: Vec<((i32, i32), usize)> = pairs.into_iter().collect();
    list.sort_unstable_by(|p, q| q.1.cmp(&p.1).then(p.0.cmp(&q.0)));
    let mut used_a: HashMap<i32, ()> = HashMap::new();
    let mut used_b: HashMap<i32, ()> = HashMap::new();
    let mut agree = 0usize;
    for ((x, y), c) in list {
        if used_a.contains_key(&x) || used_b.contains_key(&y) {
            continue;
        }
        used_a.insert(x, ());
        used_b.insert(y, ());
        agree += c;
    }
    let points_agreeing = if a.is_empty() {
        1.0
    } else {
        agree as f64 / a.len() as f64
    };
    Ok(PartitionAgreement {
        identical,
        points_agreeing,
        n_clusters,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agreement_is_relabelling_invariant_and_counts_mismatches() {
        let a = [0, 0, 1, 1, -1, 2];
        let b = [5, 5, 3, 3, -1, 0];
        let r = partition_agreement(&a, &b).unwrap();
        assert!(r.identical);
        assert_eq!(r.points_agreeing, 1.0);
        assert_eq!(r.n_clusters, (3, 3));
        let c = [5, 5, 3, 5, -1, 0];
        let r = partition_agreement(&a, &c).unwrap();
        assert!(!r.identical);
        assert!((r.points_agreeing - 5.0 / 6.0).abs() < 1e-12);
        // -1 is not a relabelling of a cluster.
        assert!(!partition_agreement(&[0, 1], &[0, -1]).unwrap().identical);
        assert!(partition_agreement(&[0], &[0, 1]).is_err());
    }

    #[test]
    fn instance_scores_detect_over_and_under_segmentation() {
        // Instances 0 and 1 (apples, 10 points each), 10 leaf points (label 2, instance -1).
        let mut gl = vec![0; 20];
        gl.extend(vec![2; 10]);
        let mut gi: Vec<i32> = (0..20).map(|i| i / 10).collect();
        gi.extend(vec![-1; 10]);
        // Perfect: one segment per apple, leaves their own.
        let mut pred: Vec<i32> = (0..20).map(|i| i / 10).collect();
        pred.extend(vec![2; 10]);
        let s = score_instances(&pred, &gl, &gi, &Default::default()).unwrap();
        assert_eq!((s.n_instances, s.n_apple_segments), (2, 2));
        assert_eq!(
            (s.apple_purity, s.over_segmented, s.under_segmented),
            (1.0, 0.0, 0.0)
        );
        assert_eq!(s.mean_coverage, 1.0);
        // Both apples in one segment: under-segmented, purity 0.5.
        let mut pred = vec![0; 20];
        pred.extend(vec![1; 10]);
        let s = score_instances(&pred, &gl, &gi, &Default::default()).unwrap();
        assert_eq!((s.apple_purity, s.under_segmented), (0.5, 1.0));
        // Apple 0 split in halves: over-segmented for one of two instances.
        let mut pred: Vec<i32> = (0..20).map(|i| if i < 5 { 3 } else { i / 10 }).collect();
        pred.extend(vec![2; 10]);
        let s = score_instances(&pred, &gl, &gi, &Default::default()).unwrap();
        assert_eq!(s.over_segmented, 0.5);
        assert_eq!(s.segments_per_instance, 1.5);
        // Unassigned apple: missed.
        let mut pred: Vec<i32> = (0..20).map(|i| if i < 10 { -1 } else { 1 }).collect();
        pred.extend(vec![2; 10]);
        let s = score_instances(&pred, &gl, &gi, &Default::default()).unwrap();
        assert_eq!(s.missed, 0.5);
    }
}
