//! Rigid transforms. A `Pose` maps points of its source frame into its target
//! frame; variables say which (`world_from_camera`, `camera_from_world`).

use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};

pub type Pose = Isometry3<f64>;

/// Why a 4×4 matrix is not a rigid transform.
#[derive(Debug, Clone, PartialEq)]
pub enum PoseMatrixError {
    NotFinite,
    BadLastRow,
    NotARotation { det: f64, orthogonality_error: f64 },
}

impl std::fmt::Display for PoseMatrixError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PoseMatrixError::NotFinite => write!(f, "the matrix has non-finite entries"),
            PoseMatrixError::BadLastRow => write!(f, "the last row must be 0 0 0 1"),
            PoseMatrixError::NotARotation { det, orthogonality_error } => write!(
                f,
                "the upper-left 3x3 block is not a rotation (det {det:.4}, |RᵀR − I| {orthogonality_error:.4})"
            ),
        }
    }
}

/// Turn a 4×4 homogeneous matrix into a rigid pose. The rotation block is
/// re-orthonormalised (real trajectories carry a little float noise), but a
/// matrix far from rigid is refused.
pub fn pose_from_matrix(m: &Matrix4<f64>) -> Result<Pose, PoseMatrixError> {
    if m.iter().any(|v| !v.is_finite()) {
        return Err(PoseMatrixError::NotFinite);
    }
    let last = m.fixed_view::<1, 4>(3, 0);
    if (last[0].abs() + last[1].abs() + last[2].abs() + (last[3] - 1.0).abs()) > 1e-6 {
        return Err(PoseMatrixError::BadLastRow);
    }
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let det = r.determinant();
    let orthogonality_error = (r.transpose() * r - Matrix3::identity()).abs().max();
    if (det - 1.0).abs() > 0.05 || orthogonality_error > 0.05 {
        return Err(PoseMatrixError::NotARotation { det, orthogonality_error });
    }
    // The nearest rotation (polar decomposition, U·Vᵀ); an iterative fit
    // started at `r` itself would keep `r`'s scale, and a quaternion read
    // from a scaled matrix is not a unit one.
    let svd = r.svd(true, true);
    let (u, v_t) = (svd.u.expect("u"), svd.v_t.expect("v_t"));
    let mut d = Matrix3::identity();
    d[(2, 2)] = (u * v_t).determinant().signum();
    let rot = Rotation3::from_matrix_unchecked(u * d * v_t);
    let q = UnitQuaternion::new_normalize(UnitQuaternion::from_rotation_matrix(&rot).into_inner());
    let t = Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
    Ok(Isometry3::from_parts(Translation3::from(t), q))
}

/// The f32 points of a cloud moved by `t` (computed in f64).
pub fn transform_points(t: &Pose, cloud: &[[f32; 3]]) -> Vec<[f32; 3]> {
    cloud
        .iter()
        .map(|p| {
            let q = t * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect()
}

/// Rotation angle of a pose in degrees.
pub fn rotation_angle_deg(p: &Pose) -> f64 {
    p.rotation.angle().to_degrees()
}

/// Camera pose looking from `eye` towards `target`, with camera axes in the
/// computer-vision convention (x right, y down, z forward) and `up` the world
/// up direction. Returns `world_from_camera`.
pub fn look_at(eye: Vector3<f64>, target: Vector3<f64>, up: Vector3<f64>) -> Pose {
    let z = (target - eye).normalize();
    let x = z.cross(&up).normalize();
    let y = z.cross(&x);
    let r = Matrix3::from_columns(&[x, y, z]);
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Isometry3::from_parts(Translation3::from(eye), rot)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_slightly_scaled_rotation_reads_as_the_nearest_rigid_pose() {
        // Text poses of real datasets are a little off orthonormal (7-Scenes': ~1e-4).
        let p =
            Isometry3::from_parts(Translation3::new(0.3, -1.0, 2.0), UnitQuaternion::from_euler_angles(0.4, -0.2, 1.3));
        let mut m = p.to_homogeneous();
        for r in 0..3 {
            for c in 0..3 {
                m[(r, c)] *= 0.9999;
            }
        }
        let q = pose_from_matrix(&m).unwrap();
        let back = q.to_homogeneous();
        let rr: Matrix3<f64> = back.fixed_view::<3, 3>(0, 0).into_owned();
        assert!((rr.transpose() * rr - Matrix3::identity()).abs().max() < 1e-12);
        assert!((q.rotation.into_inner().norm() - 1.0).abs() < 1e-12);
        assert!((back - p.to_homogeneous()).abs().max() < 1e-9);
    }

    #[test]
    fn matrix_round_trip() {
        let p = Isometry3::new(Vector3::new(1.0, -2.0, 0.5), Vector3::new(0.1, 0.2, -0.3));
        let q = pose_from_matrix(&p.to_homogeneous()).unwrap();
        assert!((p.to_homogeneous() - q.to_homogeneous()).abs().max() < 1e-12);
    }

    #[test]
    fn rejects_non_rigid() {
        let mut m = Matrix4::identity();
        m[(0, 0)] = 2.0;
        assert!(matches!(pose_from_matrix(&m), Err(PoseMatrixError::NotARotation { .. })));
        let mut m = Matrix4::identity();
        m[(3, 0)] = 1.0;
        assert_eq!(pose_from_matrix(&m), Err(PoseMatrixError::BadLastRow));
    }

    #[test]
    fn look_at_points_z_at_target() {
        let p = look_at(Vector3::new(0.0, 0.0, 1.5), Vector3::new(2.0, 0.0, 1.5), Vector3::z());
        let fwd = p.rotation * Vector3::z();
        assert!((fwd - Vector3::x()).norm() < 1e-12);
        let down = p.rotation * Vector3::y();
        assert!((down + Vector3::z()).norm() < 1e-12);
    }
}
