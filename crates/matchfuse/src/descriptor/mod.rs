//! Local geometric descriptors: the 3DMatch network on TDF patches and the
//! hand-crafted baselines (FPFH, spin images), behind one interface.

pub mod data;
pub mod handcrafted;
pub mod lrf;
pub mod matching;
pub mod metric;
pub mod patch;
pub mod tdf;

pub use crate::config::pipeline::Method;

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::ThreeDMatch => "3dmatch",
            Method::Fpfh => "fpfh",
            Method::Spin => "spin",
        }
    }
}

/// `count` random surface points of `cloud` (seeded, without repetition).
pub fn sample_keypoints(cloud: &[[f32; 3]], count: usize, seed: u64) -> Vec<nalgebra::Vector3<f64>> {
    let mut rng = crate::util::rng::Rng::new(seed);
    let n = cloud.len();
    let mut idx: Vec<usize> = (0..n).collect();
    let k = count.min(n);
    for i in 0..k {
        let j = i + rng.below(n - i);
        idx.swap(i, j);
    }
    idx[..k]
        .iter()
        .map(|&i| nalgebra::Vector3::new(cloud[i][0] as f64, cloud[i][1] as f64, cloud[i][2] as f64))
        .collect()
}
