//! Rigid transforms (SE(3)) named by direction.
//!
//! A transform maps points of one frame into another: `cloud_to_camera.apply(p_cloud)` gives the
//! point in the camera frame. Name every variable `<from>_to_<to>`; composition reads right to
//! left like matrices: `camera_to_world * cloud_to_camera` = `cloud_to_world`.

use std::ops::Mul;
use std::path::Path;

use nalgebra::{Matrix3, Matrix4, Rotation3, UnitQuaternion, Vector3};

use crate::camera::parse_numbers;
use crate::error::{GeometryError, Result};

/// A rigid transform x' = R x + t (f64).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Se3 {
    pub rotation: Rotation3<f64>,
    pub translation: Vector3<f64>,
}

/// Largest |R^T R - I| entry accepted without re-orthonormalisation being reported as an error.
/// 7-Scenes poses reach 4e-4; anything beyond this is not a rotation matrix with rounding noise.
pub const MAX_ORTHONORMALITY_ERROR: f64 = 1e-2;

impl Default for Se3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Se3 {
    pub fn identity() -> Self {
        Self {
            rotation: Rotation3::identity(),
            translation: Vector3::zeros(),
        }
    }

    pub fn new(rotation: Rotation3<f64>, translation: Vector3<f64>) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// From a rotation axis-angle vector (radians) and a translation.
    pub fn from_axis_angle(axis_angle: Vector3<f64>, translation: Vector3<f64>) -> Self {
        Self::new(Rotation3::new(axis_angle), translation)
    }

    /// From a 4x4 homogeneous matrix whose 3x3 block is a rotation up to rounding noise
    /// (|R^T R - I| <= [`MAX_ORTHONORMALITY_ERROR`], det > 0, last row 0 0 0 1). The block is
    /// projected onto SO(3) (nearest rotation in the Frobenius norm, by SVD).
    pub fn from_matrix_orthonormalised(m: &Matrix4<f64>) -> Result<Self> {
        if m.iter().any(|x| !x.is_finite()) {
            return Err(GeometryError::NotRigid {
                reason: "the matrix has non-finite entries".into(),
            });
        }
        let last = m.row(3);
        if last[0].abs() > 1e-9
            || last[1].abs() > 1e-9
            || last[2].abs() > 1e-9
            || (last[3] - 1.0).abs() > 1e-9
        {
            return Err(GeometryError::NotRigid {
                reason: format!("last row is {last:?}, expected 0 0 0 1"),
            });
        }
        let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let err = (r.transpose() * r - Matrix3::identity()).abs().max();
        if err > MAX_ORTHONORMALITY_ERROR || r.determinant() <= 0.0 {
            return Err(GeometryError::NotRigid {
                reason: format!(
                    "the 3x3 block is not a rotation (|R^T R - I| = {err:.3e}, det = {:.4})",
                    r.determinant()
                ),
            });
        }
        Ok(Self::new(
            nearest_rotation(&r),
            m.fixed_view::<3, 1>(0, 3).into_owned(),
        ))
    }

    /// Parses a 4x4 pose text (16 numbers, any whitespace: 7-Scenes' tabs, CRLF, exponents).
    pub fn parse_matrix_text(text: &str) -> std::result::Result<Self, String> {
        let numbers = parse_numbers(text)?;
        if numbers.len() != 16 {
            return Err(format!(
                "expected 16 numbers (a 4x4 matrix), found {}",
                numbers.len()
            ));
        }
        let m = Matrix4::from_row_slice(&numbers);
        Self::from_matrix_orthonormalised(&m).map_err(|e| e.to_string())
    }

    /// Reads a 4x4 pose file (for 7-Scenes: camera-to-world); errors name the file.
    pub fn read_matrix_file(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| GeometryError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::parse_matrix_text(&text).map_err(|reason| GeometryError::ParseFile {
            path: path.to_owned(),
            reason,
        })
    }

    /// The 4x4 homogeneous matrix.
    pub fn matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(self.rotation.matrix());
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }

    /// The inverse transform (`a_to_b.inverse()` is `b_to_a`).
    pub fn inverse(&self) -> Self {
        let rotation = self.rotation.inverse();
        Self::new(rotation, -(rotation * self.translation))
    }

    /// Applies the transform to a point.
    #[inline]
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let q = self.rotation * Vector3::new(p[0], p[1], p[2]) + self.translation;
        [q.x, q.y, q.z]
    }

    /// Applies the transform to f32 points (computed in f64, stored as f32).
    pub fn apply_points(&self, points: &[[f32; 3]]) -> Vec<[f32; 3]> {
        let r = self.rotation.matrix();
        let t = self.translation;
        points
            .iter()
            .map(|p| {
                let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
                [
                    (r[(0, 0)] * x + r[(0, 1)] * y + r[(0, 2)] * z + t.x) as f32,
                    (r[(1, 0)] * x + r[(1, 1)] * y + r[(1, 2)] * z + t.y) as f32,
                    (r[(2, 0)] * x + r[(2, 1)] * y + r[(2, 2)] * z + t.z) as f32,
                ]
            })
            .collect()
    }

    /// Rotates a direction (normals): no translation.
    #[inline]
    pub fn rotate(&self, d: [f64; 3]) -> [f64; 3] {
        let q = self.rotation * Vector3::new(d[0], d[1], d[2]);
        [q.x, q.y, q.z]
    }

    /// The rotation as a unit quaternion.
    pub fn quaternion(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_rotation_matrix(&self.rotation)
    }

    /// Geodesic rotation error in degrees: arccos((tr(R_a^T R_b) - 1) / 2), clipped to [-1, 1]
    /// as the 2D3D-MATR evaluation does.
    pub fn rotation_error_deg(&self, other: &Se3) -> f64 {
        let m = self.rotation.matrix().transpose() * other.rotation.matrix();
        let c = ((m.trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
        c.acos().to_degrees()
    }

    /// Translation error in metres: |t_a - t_b|.
    pub fn translation_error_m(&self, other: &Se3) -> f64 {
        (self.translation - other.translation).norm()
    }
}

impl Mul for Se3 {
    type Output = Se3;
    /// `b_to_c * a_to_b` = `a_to_c`.
    fn mul(self, rhs: Se3) -> Se3 {
        Se3::new(
            self.rotation * rhs.rotation,
            self.rotation * rhs.translation + self.translation,
        )
    }
}

/// The rotation nearest to `r` in the Frobenius norm (U V^T of its SVD, det forced to +1).
pub fn nearest_rotation(r: &Matrix3<f64>) -> Rotation3<f64> {
    let svd = r.svd(true, true);
    let (u, v_t) = (svd.u.expect("u requested"), svd.v_t.expect("v_t requested"));
    let mut d = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    Rotation3::from_matrix_unchecked(u * d * v_t)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Se3 {
        Se3::from_axis_angle(Vector3::new(0.3, -0.2, 0.9), Vector3::new(1.0, -2.0, 0.5))
    }

    #[test]
    fn inverse_and_composition() {
        let a_to_b = sample();
        let b_to_c =
            Se3::from_axis_angle(Vector3::new(-1.0, 0.1, 0.2), Vector3::new(0.1, 0.2, 0.3));
        let p = [0.4, -0.7, 2.0];
        let q = (b_to_c * a_to_b).apply(p);
        let q2 = b_to_c.apply(a_to_b.apply(p));
        for i in 0..3 {
            assert!((q[i] - q2[i]).abs() < 1e-12);
        }
        let back = a_to_b.inverse().apply(a_to_b.apply(p));
        for i in 0..3 {
            assert!((back[i] - p[i]).abs() < 1e-12);
        }
        let id = a_to_b.inverse() * a_to_b;
        assert!(id.rotation_error_deg(&Se3::identity()) < 1e-6);
        assert!(id.translation_error_m(&Se3::identity()) < 1e-12);
    }

    #[test]
    fn errors_are_geodesic() {
        let a = Se3::identity();
        let b = Se3::from_axis_angle(
            Vector3::new(0.0, 0.0, 10f64.to_radians()),
            Vector3::new(3.0, 4.0, 0.0),
        );
        assert!((a.rotation_error_deg(&b) - 10.0).abs() < 1e-9);
        assert!((a.translation_error_m(&b) - 5.0).abs() < 1e-12);
        let c = Se3::from_axis_angle(
            Vector3::new(std::f64::consts::PI, 0.0, 0.0),
            Vector3::zeros(),
        );
        assert!((a.rotation_error_deg(&c) - 180.0).abs() < 1e-6);
    }

    #[test]
    fn parses_seven_scenes_pose_and_orthonormalises() {
        // frame-000000.pose.txt of 7-Scenes redkitchen layout: tabs, exponents, CRLF, trailing tab.
        let text = " 9.9935108e-001\t-2.9570999e-002\t 2.0152999e-002\t 1.0837000e-002\t\r\n 3.1085000e-002\t 9.9569505e-001\t-8.7158002e-002\t 1.0536000e-002\t\r\n-1.7495001e-002\t 8.7715000e-002\t 9.9600798e-001\t 2.1849999e-002\t\r\n 0.0000000e+000\t 0.0000000e+000\t 0.0000000e+000\t 1.0000000e+000\t\r\n";
        let pose = Se3::parse_matrix_text(text).unwrap();
        let r = pose.rotation.matrix();
        assert!((r.transpose() * r - Matrix3::identity()).abs().max() < 1e-12);
        assert!((r.determinant() - 1.0).abs() < 1e-12);
        assert!((pose.translation.x - 1.0837e-2).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_pose_text() {
        assert!(Se3::parse_matrix_text("1 0 0 0 0 1 0 0 0 0 1 0 0 0 0")
            .unwrap_err()
            .contains("found 15"));
        assert!(Se3::parse_matrix_text("1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 x")
            .unwrap_err()
            .contains("'x'"));
        assert!(Se3::parse_matrix_text("2 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1")
            .unwrap_err()
            .contains("not a rotation"));
        assert!(Se3::parse_matrix_text("1 0 0 0 0 1 0 0 0 0 1 0 0 0 1 1")
            .unwrap_err()
            .contains("last row"));
        assert!(Se3::parse_matrix_text("-1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1")
            .unwrap_err()
            .contains("det"));
    }

    #[test]
    fn matrix_round_trip() {
        let t = sample();
        let back = Se3::from_matrix_orthonormalised(&t.matrix()).unwrap();
        assert!(t.rotation_error_deg(&back) < 1e-9);
        assert!(t.translation_error_m(&back) < 1e-12);
    }
}
