//! Classification metrics: ROC-AUC and precision/recall/F1 at a threshold.

use serde::Serialize;

/// ROC-AUC by the rank-sum (Mann–Whitney U) statistic, ties counted half. `None` when
/// either class is absent.
pub fn roc_auc(labels: &[u8], scores: &[f32]) -> Option<f64> {
    let mut idx: Vec<usize> = (0..labels.len()).collect();
    idx.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
    let (mut rank_sum_pos, mut n_pos) = (0.0f64, 0usize);
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && scores[idx[j + 1]] == scores[idx[i]] {
            j += 1;
        }
        // Ranks i+1 ..= j+1 share their mean.
        let mean_rank = (i + j) as f64 / 2.0 + 1.0;
        for &k in &idx[i..=j] {
            if labels[k] == 1 {
                rank_sum_pos += mean_rank;
                n_pos += 1;
            }
        }
        i = j + 1;
    }
    let n_neg = labels.len() - n_pos;
    if n_pos == 0 || n_neg == 0 {
        return None;
    }
    let u = rank_sum_pos - (n_pos * (n_pos + 1)) as f64 / 2.0;
    Some(u / (n_pos as f64 * n_neg as f64))
}

/// Precision, recall and F1 of `score >= threshold` as the positive decision.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Prf {
    /// TP / (TP + FP) (0 when nothing is predicted positive).
    pub precision: f64,
    /// TP / (TP + FN).
    pub recall: f64,
    /// Harmonic mean of precision and recall.
    pub f1: f64,
}

/// Precision, recall and F1 at `threshold`.
pub fn prf_at(labels: &[u8], scores: &[f32], threshold: f32) -> Prf {
    let (mut tp, mut fp, mut fn_) = (0usize, 0usize, 0usize);
    for (&l, &s) in labels.iter().zip(scores) {
        match (l == 1, s >= threshold) {
            (true, true) => tp += 1,
            (false, true) => fp += 1,
            (true, false) => fn_ += 1,
            (false, false) => {}
        }
    }
    let precision = if tp + fp > 0 {
        tp as f64 / (tp + fp) as f64
    } else {
        0.0
    };
    let recall = if tp + fn_ > 0 {
        tp as f64 / (tp + fn_) as f64
    } else {
        0.0
    };
    let f1 = if precision + recall > 0.0 {
        2.0 * precision * recall / (precision + recall)
    } else {
        0.0
    };
    Prf {
        precision,
        recall,
        f1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auc_and_prf_on_hand_computed_cases() {
        assert_eq!(roc_auc(&[0, 0, 1, 1], &[0.1, 0.2, 0.8, 0.9]), Some(1.0));
        assert_eq!(roc_auc(&[1, 1, 0, 0], &[0.1, 0.2, 0.8, 0.9]), Some(0.0));
        // One positive ranked above one of two negatives, and tied with the other: (1 + 0.5) / 2.
        assert_eq!(roc_auc(&[1, 0, 0], &[0.5, 0.5, 0.1]), Some(0.75));
        assert_eq!(roc_auc(&[1, 1], &[0.5, 0.6]), None);
        let p = prf_at(&[1, 1, 0, 0], &[0.9, 0.7, 0.85, 0.1], 0.8);
        assert_eq!((p.precision, p.recall), (0.5, 0.5));
        assert!((p.f1 - 0.5).abs() < 1e-12);
    }
}
