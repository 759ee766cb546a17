//! Local reference frames (LRF) for rotation-invariant TDF patches.
//!
//! 3DMatch aligns a patch to the camera's axes, so the same surface point
//! seen by two cameras far apart gives two rotated patches, and the network
//! must learn that invariance from data. Here a patch may instead be
//! aligned to a frame computed from the surface around the keypoint, the
//! construction of 3DSmoothNet (Gojcic et al. 2019) on SHOT's weighted
//! covariance (Tombari et al. 2010), with the camera's up where it helps:
//!
//! * neighbours `q` within `radius` of the keypoint `p`, weights `r − ‖q − p‖`;
//! * `z`: the eigenvector of the smallest eigenvalue of
//!   `Σ w (q − p)(q − p)ᵀ`, turned to face the fragment's camera;
//! * `x`: on surfaces more than 25° from horizontal, the fragment camera's
//!   up direction (−y) along the surface. Indoor cameras are held upright
//!   (small roll), so this is repeatable across views (test scenes: median
//!   10° against 44° for the next rule). On near-horizontal surfaces (floor,
//!   table tops), 3DSmoothNet's rule: the sum over neighbours of their
//!   offsets projected on the tangent plane, weighted by `(r − d)²` and by
//!   their squared height above that plane, so it points to where the
//!   surface bends away (a nearby wall, an edge); on a plane, where that
//!   sum vanishes, the largest eigenvector with SHOT's majority sign;
//! * `y = z × x`.
//!
//! The patch is then rasterised in that frame: the cloud's points within
//! the window are moved into the frame and snapped to its 1 cm grid (no
//! resampling of a grid, so a tilted plane has no holes), and the exact
//! distance transform runs there as for camera-aligned patches.
//! Cost per patch: one radius query (≈ 10³ points at 1 cm density), a 3×3
//! eigen-decomposition, and the window's distance transform.

use super::tdf::{finish_window, PatchScratch, PATCH, PATCH_VOXELS, TRUNC_VOXELS};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, Rotation3, Vector3};

/// Radius of the LRF's support (the patch's half side).
pub const LRF_RADIUS_M: f64 = 0.15;
/// Surfaces at least this far from horizontal take x from the camera's up.
pub const UPRIGHT_MIN_DEG: f64 = 25.0;

/// How a patch is oriented.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum PatchFrame {
    /// The fragment's (camera's) axes, as in 3DMatch.
    #[default]
    #[serde(rename = "camera")]
    Camera,
    /// The local reference frame of `FrameIndex::frame`.
    #[serde(rename = "lrf")]
    Local,
}

impl PatchFrame {
    pub fn name(self) -> &'static str {
        match self {
            PatchFrame::Camera => "camera",
            PatchFrame::Local => "lrf",
        }
    }
}

/// A keypoint's local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Columns: the patch's x, y, z axes in fragment coordinates.
    pub rotation: Rotation3<f64>,
    /// x is the camera's up along the surface (repeatable up to the
    /// camera's roll), not the surface's bending direction.
    pub upright: bool,
}

/// The points of one fragment, indexed for LRFs and frame-aligned patches.
pub struct FrameIndex {
    points: Vec<[f32; 3]>,
    tree: ImmutableKdTree<f32, 3>,
    voxel: f64,
}

impl FrameIndex {
    /// Index `cloud` (fragment coordinates); `voxel` is the TDF voxel.
    pub fn new(cloud: &[[f32; 3]], voxel: f64) -> Self {
        let points: Vec<[f32; 3]> = cloud.iter().copied().filter(|p| p.iter().all(|v| v.is_finite())).collect();
        let tree = ImmutableKdTree::new_from_slice(&points).expect("k-d tree over finite points");
        FrameIndex { points, tree, voxel }
    }

    fn within(&self, p: &Vector3<f64>, r: f64, out: &mut Vec<usize>) {
        out.clear();
        let q = [p.x as f32, p.y as f32, p.z as f32];
        if self.points.is_empty() {
            return;
        }
        out.extend(
            self.tree
                .query(&q)
                .within::<SquaredEuclidean<f32>>((r * r) as f32)
                .unsorted()
                .execute()
                .iter()
                .map(|n| n.item as usize),
        );
    }

    fn point(&self, i: usize) -> Vector3<f64> {
        let p = self.points[i];
        Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
    }

    /// The local frame at `p` (columns x, y, z in fragment coordinates)
    /// and whether its x comes from the camera's up direction: z is the
    /// surface normal facing `viewpoint`; x is the fragment's up (−y, the
    /// camera held upright) along the surface where the surface is more
    /// than `UPRIGHT_MIN_DEG` from horizontal, else the bending direction
    /// (see the module's notes). With fewer than 5 neighbours, z faces the
    /// viewpoint.
    pub fn frame(&self, p: &Vector3<f64>, viewpoint: &Vector3<f64>, scratch: &mut Vec<usize>) -> Frame {
        let r = LRF_RADIUS_M;
        self.within(p, r, scratch);
        let view = viewpoint - p;
        let mut c = Matrix3::zeros();
        let mut wsum = 0.0;
        for &i in scratch.iter() {
            let d = self.point(i) - p;
            let w = r - d.norm();
            c += w * d * d.transpose();
            wsum += w;
        }
        let up = Vector3::new(0.0, -1.0, 0.0);
        if scratch.len() < 5 || wsum <= 0.0 {
            return Frame { rotation: frame_from(view, up), upright: false };
        }
        let e = (c / wsum).symmetric_eigen();
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b]));
        let mut z: Vector3<f64> = e.eigenvectors.column(order[0]).into_owned();
        if z.dot(&view) < 0.0 {
            z = -z;
        }
        if (up - up.dot(&z) * z).norm() > UPRIGHT_MIN_DEG.to_radians().sin() {
            return Frame { rotation: frame_from(z, up), upright: true };
        }
        let mut x = Vector3::zeros();
        for &i in scratch.iter() {
            let d = self.point(i) - p;
            let h = d.dot(&z);
            let a = r - d.norm();
            x += (a * a) * (h * h) * (d - h * z);
        }
        if x.norm() <= 1e-12 * scratch.len() as f64 * r.powi(5) {
            // Flat: the in-plane principal direction, signed by the majority.
            let mut m: Vector3<f64> = e.eigenvectors.column(order[2]).into_owned();
            let pos = scratch.iter().filter(|&&i| (self.point(i) - p).dot(&m) >= 0.0).count();
            if 2 * pos < scratch.len() {
                m = -m;
            }
            x = m;
        }
        Frame { rotation: frame_from(z, x), upright: false }
    }

    /// The 30³ TDF patch centred on `p` in the frame `rot` (columns = the
    /// patch's x, y, z axes in fragment coordinates), x fastest, values as
    /// `Occupancy::patch`.
    pub fn patch(&self, p: &Vector3<f64>, rot: &Rotation3<f64>, scratch: &mut PatchScratch, out: &mut [f32]) {
        assert_eq!(out.len(), PATCH_VOXELS);
        let win = PATCH + 2 * TRUNC_VOXELS;
        let h = (PATCH / 2 + TRUNC_VOXELS) as f64;
        let reach = (h + 0.5) * self.voxel * 3f64.sqrt();
        let mut idx = std::mem::take(&mut scratch.idx);
        self.within(p, reach, &mut idx);
        let f = scratch.window();
        let rt = rot.matrix().transpose();
        for &i in &idx {
            let v = rt * (self.point(i) - p) / self.voxel;
            let g = [(v.x + h).round(), (v.y + h).round(), (v.z + h).round()];
            if g.iter().all(|&c| c >= 0.0 && c < win as f64) {
                f[g[0] as usize + win * (g[1] as usize + win * g[2] as usize)] = 0.0;
            }
        }
        scratch.idx = idx;
        finish_window(scratch, out);
    }
}

impl FrameIndex {
    /// The patch at `p` in its local frame (normal facing the fragment's
    /// camera at the origin). `spin` turns it about the normal, by at most
    /// `spin.1` radians where the frame is upright and by any angle
    /// elsewhere (training augmentation).
    pub fn local_patch(
        &self,
        p: &Vector3<f64>,
        spin: Option<(&mut crate::util::rng::Rng, f64)>,
        scratch: &mut PatchScratch,
        out: &mut [f32],
    ) {
        let mut idx = std::mem::take(&mut scratch.idx);
        let f = self.frame(p, &Vector3::zeros(), &mut idx);
        scratch.idx = idx;
        let mut rot = f.rotation;
        if let Some((rng, max)) = spin {
            let a = if f.upright { rng.range(-max, max) } else { rng.range(0.0, std::f64::consts::TAU) };
            rot *= Rotation3::from_axis_angle(&Vector3::z_axis(), a);
        }
        self.patch(p, &rot, scratch, out);
    }
}

/// The rotation with z along `z` and x along `x` made orthogonal to it
/// (any x ⟂ z when `x` is parallel to `z`).
fn frame_from(z: Vector3<f64>, x: Vector3<f64>) -> Rotation3<f64> {
    let z = z.try_normalize(1e-12).unwrap_or_else(Vector3::z);
    let mut xp = x - x.dot(&z) * z;
    if xp.norm() < 1e-9 {
        let a = if z.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
        xp = a - a.dot(&z) * z;
    }
    let x = xp.normalize();
    let y = z.cross(&x);
    Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rng::Rng;

    /// A floor with a box on it and a wall behind, sampled every 5 mm.
    fn corner_scene() -> Vec<[f32; 3]> {
        let mut pts = Vec::new();
        let s = 0.005;
        for i in 0..120 {
            for j in 0..120 {
                let (u, v) = (-0.3 + i as f64 * s, -0.3 + j as f64 * s);
                pts.push([u as f32, 0.2, (1.0 + v) as f32]); // floor y = 0.2 (camera y down)
                pts.push([u as f32, (0.2 - 0.3 - v) as f32, 1.3]); // wall z = 1.3
            }
        }
        for i in 0..20 {
            for j in 0..20 {
                let (u, v) = (0.05 + i as f64 * s, 0.9 + j as f64 * s);
                pts.push([u as f32, 0.1, v as f32]); // box top at y = 0.1
            }
        }
        pts
    }

    fn transform(pts: &[[f32; 3]], r: &Rotation3<f64>, t: &Vector3<f64>) -> Vec<[f32; 3]> {
        pts.iter()
            .map(|p| {
                let q = r * Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) + t;
                [q.x as f32, q.y as f32, q.z as f32]
            })
            .collect()
    }

    #[test]
    fn frames_are_rotations_and_follow_a_rigid_motion() {
        let pts = corner_scene();
        let a = FrameIndex::new(&pts, 0.01);
        // The camera turns about its vertical axis (it stays upright).
        let mut rng = Rng::new(4);
        let r = Rotation3::from_axis_angle(&Vector3::y_axis(), rng.range(0.5, 1.0));
        let t = Vector3::new(0.1, -0.05, 0.3);
        let b = FrameIndex::new(&transform(&pts, &r, &t), 0.01);
        let (va, vb) = (Vector3::zeros(), t); // the camera moves with the scene
        let mut s = Vec::new();
        // A floor point near the wall (bending rule), a
        // wall point (upright rule).
        let cases = [(Vector3::new(0.0, 0.2, 1.2), false), (Vector3::new(0.0, 0.0, 1.3), true)];
        for (p, upright) in cases {
            let fa = a.frame(&p, &va, &mut s);
            let fb = b.frame(&(r * p + t), &vb, &mut s);
            assert_eq!((fa.upright, fb.upright), (upright, upright), "rule at {p:?}");
            let (fa, fb) = (fa.rotation, fb.rotation);
            let m = fa.matrix();
            assert!((m.transpose() * m - Matrix3::identity()).norm() < 1e-9);
            assert!((m.determinant() - 1.0).abs() < 1e-9);
            let angle = (r * fa).rotation_to(&fb).angle();
            assert!(angle < 0.02, "frame at {p:?} differs by {angle} rad after the motion");
        }
    }

    #[test]
    fn frame_aligned_patches_are_invariant_to_rotation() {
        let pts = corner_scene();
        let a = FrameIndex::new(&pts, 0.01);
        let r = Rotation3::from_axis_angle(&Vector3::y_axis(), -0.7);
        let t = Vector3::new(-0.2, 0.1, 0.4);
        let b = FrameIndex::new(&transform(&pts, &r, &t), 0.01);
        let p = Vector3::new(0.1, 0.2, 1.25);
        let mut s = Vec::new();
        let mut sc = PatchScratch::default();
        let (mut pa, mut pb) = (vec![0f32; PATCH_VOXELS], vec![0f32; PATCH_VOXELS]);
        let fa = a.frame(&p, &Vector3::zeros(), &mut s).rotation;
        a.patch(&p, &fa, &mut sc, &mut pa);
        let q = r * p + t;
        let fb = b.frame(&q, &t, &mut s).rotation;
        b.patch(&q, &fb, &mut sc, &mut pb);
        let diff = pa.iter().zip(&pb).map(|(x, y)| (x - y).abs() as f64).sum::<f64>() / PATCH_VOXELS as f64;
        let mass = pa.iter().map(|&x| x as f64).sum::<f64>() / PATCH_VOXELS as f64;
        assert!(mass > 0.05, "the patch holds surface ({mass})");
        assert!(diff < 0.1 * mass, "mean |Δ| {diff} against mean value {mass}");
        // A camera-aligned patch of the moved scene differs far more.
        let id = Rotation3::identity();
        b.patch(&q, &id, &mut sc, &mut pb);
        let cam = pa.iter().zip(&pb).map(|(x, y)| (x - y).abs() as f64).sum::<f64>() / PATCH_VOXELS as f64;
        assert!(cam > 3.0 * diff, "camera-aligned Δ {cam} vs frame-aligned {diff}");
    }

    #[test]
    fn identity_frame_patch_equals_the_camera_aligned_patch_on_grid_points() {
        // Points and keypoint on the 1 cm grid: rasterising in an identity
        // frame must give exactly the occupancy-grid patch.
        let mut rng = Rng::new(9);
        let pts: Vec<[f32; 3]> = (0..4000)
            .map(|_| {
                let g = |r: &mut Rng| (r.below(50) as f64 * 0.01 - 0.25) as f32;
                let (x, y) = (g(&mut rng), g(&mut rng));
                [x, y, (1.0 + 0.01 * ((x * 40.0).sin() * 3.0).round() as f64) as f32]
            })
            .collect();
        let idx = FrameIndex::new(&pts, 0.01);
        let occ = crate::descriptor::tdf::Occupancy::from_points(&pts, 0.01);
        let mut sc = PatchScratch::default();
        let (mut a, mut b) = (vec![0f32; PATCH_VOXELS], vec![0f32; PATCH_VOXELS]);
        let c = Vector3::new(pts[7][0] as f64, pts[7][1] as f64, pts[7][2] as f64);
        idx.patch(&c, &Rotation3::identity(), &mut sc, &mut a);
        occ.patch(&c, &mut sc, &mut b);
        let worst = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
        assert!(worst < 1e-6, "max |Δ| {worst}");
        assert!(a.iter().filter(|&&v| v == 1.0).count() > 100);
    }
}
