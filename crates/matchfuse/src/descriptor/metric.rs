//! The keypoint-matching error of 3DMatch's toolbox (`getError.m`): the
//! false-positive rate at 95 % recall, computed exactly so: 1001 thresholds
//! `t = k · 1.05 · max(d) / 1000`, a pair predicted a match when `d < t`,
//! and the mean FPR over the thresholds whose recall lies strictly between
//! 0.949 and 0.951. And the thresholds of feature-match recall.

/// A mutual match is correct within this distance under the truth
/// (feature-match recall's τ1, 3DSmoothNet's protocol).
pub const FMR_DISTANCE_M: f64 = 0.10;
/// A fragment pair is a feature-match hit when this share of its mutual
/// matches is correct (τ2).
pub const FMR_INLIER_RATIO: f64 = 0.05;

/// The mutual nearest neighbours of descriptors `da` and `db` (rows of
/// `dim`) and the share of them that `correct(i, j)` accepts (0 without
/// matches): a fragment pair's feature-match inlier ratio.
pub fn mutual_inlier_ratio(da: &[f32], db: &[f32], dim: usize, correct: impl Fn(usize, usize) -> bool) -> (usize, f64) {
    let m = super::matching::mutual_matches(&super::matching::nearest(da, db, dim), None);
    let good = m.iter().filter(|&&(i, j)| correct(i, j)).count();
    (m.len(), good as f64 / m.len().max(1) as f64)
}

/// FPR at 95 % recall of distances `d` against labels (true = match).
/// `None` when no threshold lands in the recall window or a class is empty.
pub fn fpr_at_95(d: &[f64], is_match: &[bool]) -> Option<f64> {
    assert_eq!(d.len(), is_match.len());
    let pos = is_match.iter().filter(|&&m| m).count();
    let neg = is_match.len() - pos;
    if pos == 0 || neg == 0 {
        return None;
    }
    let max = d.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    // Sort once, then each threshold is a binary search per class.
    let mut dp: Vec<f64> = d.iter().zip(is_match).filter(|(_, &m)| m).map(|(v, _)| *v).collect();
    let mut dn: Vec<f64> = d.iter().zip(is_match).filter(|(_, &m)| !m).map(|(v, _)| *v).collect();
    dp.sort_by(|a, b| a.total_cmp(b));
    dn.sort_by(|a, b| a.total_cmp(b));
    let below = |v: &[f64], t: f64| v.partition_point(|&x| x < t);
    let mut sum = 0.0;
    let mut count = 0usize;
    for k in 0..=1000 {
        let t = k as f64 * 1.05 * max / 1000.0;
        let tp = below(&dp, t);
        let fp = below(&dn, t);
        let recall = tp as f64 / pos as f64;
        if recall > 0.949 && recall < 0.951 {
            sum += fp as f64 / neg as f64;
            count += 1;
        }
    }
    (count > 0).then(|| sum / count as f64)
}

/// Read a 3DMatch keypoint log: the count on the first line, then one value
/// per line (distances, or labels 1 = match / 0 = non-match).
pub fn read_values(path: &std::path::Path) -> crate::Result<Vec<f64>> {
    use crate::error::Error;
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let (_, first) =
        lines.next().ok_or_else(|| Error::input(path, "empty file: expected a count on the first line"))?;
    let n: usize = first
        .trim()
        .parse()
        .map_err(|_| Error::input_at(path, 1, format!("expected the value count, found `{}`", first.trim())))?;
    let mut v = Vec::with_capacity(n);
    for (k, l) in lines {
        let x: f64 = l
            .trim()
            .parse()
            .map_err(|_| Error::input_at(path, k + 1, format!("expected a number, found `{}`", l.trim())))?;
        if !x.is_finite() {
            return Err(Error::input_at(path, k + 1, format!("value `{}` is not finite", l.trim())));
        }
        v.push(x);
    }
    if v.len() != n {
        return Err(Error::input(path, format!("the first line says {n} values, the file holds {}", v.len())));
    }
    Ok(v)
}

/// Labels from a label log (1 = match, 0 = non-match; anything else is an error).
pub fn read_labels(path: &std::path::Path) -> crate::Result<Vec<bool>> {
    let v = read_values(path)?;
    v.iter()
        .enumerate()
        .map(|(i, &x)| match x {
            1.0 => Ok(true),
            0.0 => Ok(false),
            _ => Err(crate::error::Error::input_at(path, i + 2, format!("label {x}: expected 0 or 1"))),
        })
        .collect()
}

/// Write values in the same format.
pub fn write_values(w: &mut dyn std::io::Write, v: &[f64]) -> std::io::Result<()> {
    writeln!(w, "{}", v.len())?;
    for x in v {
        writeln!(w, "{x}")?;
    }
    Ok(())
}

/// FPR at the smallest threshold accepting at least 95 % of the matches
/// (strict `d < t` as above): defined for any sample size, unlike the
/// toolbox's recall window, which small sets can step over. Used for
/// validation during training.
pub fn fpr_at_95_any(d: &[f64], is_match: &[bool]) -> Option<f64> {
    let mut dp: Vec<f64> = d.iter().zip(is_match).filter(|(_, &m)| m).map(|(v, _)| *v).collect();
    let dn: Vec<f64> = d.iter().zip(is_match).filter(|(_, &m)| !m).map(|(v, _)| *v).collect();
    if dp.is_empty() || dn.is_empty() {
        return None;
    }
    dp.sort_by(|a, b| a.total_cmp(b));
    let k = ((0.95 * dp.len() as f64).ceil() as usize).clamp(1, dp.len());
    // Accept the k smallest match distances: t just above dp[k − 1].
    let t = dp[k - 1];
    Some(dn.iter().filter(|&&x| x <= t).count() as f64 / dn.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separable_sets_have_zero_error_and_identical_ones_the_recall() {
        // Matches spread over [0, 10), non-matches all beyond: FPR 0.
        let mut d: Vec<f64> = (0..1000).map(|i| i as f64 / 100.0).collect();
        d.extend(std::iter::repeat_n(10.5, 1000));
        let m: Vec<bool> = (0..2000).map(|i| i < 1000).collect();
        assert_eq!(fpr_at_95(&d, &m), Some(0.0));
        // Both classes drawn alike: FPR equals the recall, ≈ 95 %.
        let d: Vec<f64> = (0..2000).map(|i| (i / 2) as f64 / 100.0).collect();
        let m: Vec<bool> = (0..2000).map(|i| i % 2 == 0).collect();
        let e = fpr_at_95(&d, &m).unwrap();
        assert!((e - 0.95).abs() < 0.002, "{e}");
        // One class empty: undefined.
        assert_eq!(fpr_at_95(&[1.0, 2.0], &[true, true]), None);
    }
}
