//! Order statistics used by the reports: medians and percentiles (nearest
//! rank). Each sorts or partially sorts its slice in place.

/// The upper median (`v[len / 2]` of the sorted values); 0 when empty.
pub fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let m = v.len() / 2;
    v.select_nth_unstable_by(m, |a, b| a.total_cmp(b));
    v[m]
}

/// [`median`] of `f32` values, as `f64`.
pub fn median_f32(v: &mut [f32]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let m = v.len() / 2;
    v.select_nth_unstable_by(m, |a, b| a.total_cmp(b));
    v[m] as f64
}

/// The `q`-quantile (0–1) by nearest rank, `v[round((len − 1)·q)]` of the
/// sorted values; NaN when empty.
pub fn percentile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let k = ((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    v.select_nth_unstable_by(k, |a, b| a.total_cmp(b));
    v[k]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn order_statistics() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0, 10.0]), 3.0);
        assert_eq!(median(&mut []), 0.0);
        assert_eq!(median_f32(&mut [5.0, -1.0, 2.0]), 2.0);
        let mut v: Vec<f64> = (0..101).rev().map(f64::from).collect();
        assert_eq!(percentile(&mut v, 0.95), 95.0);
        assert_eq!(percentile(&mut v, 0.5), 50.0);
        assert!(percentile(&mut [], 0.5).is_nan());
    }
}
