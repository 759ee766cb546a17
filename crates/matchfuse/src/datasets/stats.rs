//! Depth statistics of a sequence: every selected frame decoded in parallel
//! (streaming, one frame per worker in memory) into a 1 mm histogram.
//! Decoding errors name the file.

use crate::config::pipeline::IngestConfig;
use crate::datasets::Dataset;
use crate::error::Result;
use rayon::prelude::*;
use serde::Serialize;

/// Depth histogram at 1 mm resolution up to 20 m, for exact-enough medians
/// without keeping the pixels.
#[derive(Clone)]
pub struct DepthHistogram {
    bins: Vec<u64>,
    pub min_m: f64,
    pub max_m: f64,
    pub valid: u64,
    pub total: u64,
}
const BIN_M: f64 = 0.001;
const BINS: usize = 20_000;
impl Default for DepthHistogram {
    fn default() -> Self {
        DepthHistogram { bins: vec![0; BINS], min_m: f64::INFINITY, max_m: 0.0, valid: 0, total: 0 }
    }
}
impl DepthHistogram {
    pub fn add_frame(&mut self, depth_m: &[f32]) {
        self.total += depth_m.len() as u64;
        for &d in depth_m {
            if d > 0.0 {
                let d = d as f64;
                self.valid += 1;
                self.min_m = self.min_m.min(d);
                self.max_m = self.max_m.max(d);
                self.bins[((d / BIN_M) as usize).min(BINS - 1)] += 1;
            }
        }
    }

    pub fn merge(mut self, o: &DepthHistogram) -> Self {
        for (a, b) in self.bins.iter_mut().zip(&o.bins) {
            *a += b;
        }
        self.min_m = self.min_m.min(o.min_m);
        self.max_m = self.max_m.max(o.max_m);
        self.valid += o.valid;
        self.total += o.total;
        self
    }

    pub fn quantile(&self, q: f64) -> f64 {
        if self.valid == 0 {
            return 0.0;
        }
        let target = (q * self.valid as f64).ceil().max(1.0) as u64;
        let mut acc = 0;
        for (k, &c) in self.bins.iter().enumerate() {
            acc += c;
            if acc >= target {
                return (k as f64 + 0.5) * BIN_M;
            }
        }
        self.max_m
    }

    pub fn stats(&self) -> DepthStats {
        let finite = |x: f64| if x.is_finite() { x } else { 0.0 };
        DepthStats {
            valid_fraction: if self.total == 0 { 0.0 } else { self.valid as f64 / self.total as f64 },
            min_m: finite(self.min_m),
            median_m: self.quantile(0.5),
            max_m: self.max_m,
        }
    }
}
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct DepthStats {
    pub valid_fraction: f64,
    pub min_m: f64,
    pub median_m: f64,
    pub max_m: f64,
}
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct IngestSummary {
    pub frames: usize,
    pub with_color: usize,
    pub with_pose: usize,
    /// Statistics of all valid depth.
    pub depth: DepthStats,
    /// Fraction of pixels inside `ingest.depth_min_m..depth_max_m`.
    pub in_range_fraction: f64,
    pub seconds: f64,
    pub frames_per_second: f64,
}
/// Decode every frame and gather statistics.
pub fn scan(ingest: &IngestConfig, ds: &Dataset) -> Result<IngestSummary> {
    let start = std::time::Instant::now();
    let (lo, hi) = (ingest.depth_min_m as f32, ingest.depth_max_m as f32);
    let pb = crate::util::progress_bar(ds.len() as u64, "ingest");
    #[derive(Default)]
    struct Acc {
        hist: DepthHistogram,
        in_range: u64,
        color: usize,
        pose: usize,
    }
    let acc = (0..ds.len())
        .into_par_iter()
        .map(|i| -> Result<Acc> {
            let f = ds.read_frame(i)?;
            pb.inc(1);
            let mut a = Acc::default();
            a.hist.add_frame(&f.depth_m);
            a.in_range = f.depth_m.iter().filter(|&&d| d >= lo && d <= hi).count() as u64;
            a.color = usize::from(!f.color.is_empty());
            a.pose = usize::from(f.world_from_camera.is_some());
            Ok(a)
        })
        .try_reduce(Acc::default, |a, b| {
            Ok(Acc {
                hist: a.hist.merge(&b.hist),
                in_range: a.in_range + b.in_range,
                color: a.color + b.color,
                pose: a.pose + b.pose,
            })
        })?;
    pb.finish_and_clear();
    if acc.in_range == 0 {
        return Err(crate::Error::input(
            &ds.root,
            format!(
                "none of the {} frames has a depth pixel in {lo}..{hi} m (ingest.depth_min_m, depth_max_m): nothing to reconstruct",
                ds.len()
            ),
        ));
    }
    let secs = start.elapsed().as_secs_f64();
    Ok(IngestSummary {
        frames: ds.len(),
        with_color: acc.color,
        with_pose: acc.pose,
        depth: acc.hist.stats(),
        in_range_fraction: if acc.hist.total == 0 { 0.0 } else { acc.in_range as f64 / acc.hist.total as f64 },
        seconds: secs,
        frames_per_second: ds.len() as f64 / secs.max(1e-9),
    })
}
/// Depth statistics over up to `samples` evenly spaced frames.
pub fn sample_depth_stats(ds: &Dataset, samples: usize) -> Result<DepthStats> {
    let n = ds.len();
    let picks: Vec<usize> = if n <= samples {
        (0..n).collect()
    } else {
        (0..samples).map(|k| k * (n - 1) / (samples - 1).max(1)).collect()
    };
    let h = picks
        .par_iter()
        .map(|&i| -> Result<DepthHistogram> {
            let mut h = DepthHistogram::default();
            h.add_frame(&ds.read_frame(i)?.depth_m);
            Ok(h)
        })
        .try_reduce(DepthHistogram::default, |a, b| Ok(a.merge(&b)))?;
    Ok(h.stats())
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_median() {
        let mut h = DepthHistogram::default();
        h.add_frame(&[0.0, 1.0, 2.0, 3.0, 0.0]);
        let s = h.stats();
        assert!((s.median_m - 2.0).abs() < 0.001, "{s:?}");
        assert_eq!(s.valid_fraction, 0.6);
        assert_eq!((s.min_m, s.max_m), (1.0, 3.0));
    }
}
