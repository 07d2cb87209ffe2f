//! The magnetometer's hard and soft iron in three dimensions, for a log in which the sensor was
//! turned through every direction (a robot lifted and turned over by hand, a hand-held IMU).
//!
//! A field of constant magnitude seen through a soft-iron map `A` and a hard-iron offset `h`,
//! `b = A·m + h` with `|m| = R`, lies on the ellipsoid `(b − h)ᵀ·Q·(b − h) = 1`,
//! `Q = (A·Aᵀ)⁻¹/R²`. Its algebraic form `bᵀ·M·b + 2·vᵀ·b = 1` is linear in the nine entries of the
//! symmetric `M` and of `v`, a least-squares fit; then `h = −M⁻¹·v` and `Q = M/(1 + hᵀ·M·h)`.
//! The correction `S = Q^½·det(Q)^(−1/6)` (determinant 1) maps `b − h` onto a sphere of radius
//! `det(Q)^(−1/6)`: it undoes `A` up to a rotation and a scale, which no magnetometer alone can
//! tell.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use super::stats::ols;

/// An ellipsoid fit: the centre (hard iron, µT), the correction `S` (determinant 1, symmetric)
/// and the radius of the corrected sphere (µT).
pub(super) type Fit3 = (Vector3<f64>, Matrix3<f64>, f64);

/// The algebraic ellipsoid through `pts` (`None` when it is not an ellipsoid: too few points,
/// a singular fit, or a quadric that is not positive definite).
pub(super) fn fit(pts: &[Vector3<f64>]) -> Option<Fit3> {
    if pts.len() < 20 {
        return None;
    }
    let rows: Vec<(Vec<f64>, f64)> = pts
        .iter()
        .map(|p| {
            let (x, y, z) = (p.x, p.y, p.z);
            (vec![x * x, y * y, z * z, 2.0 * x * y, 2.0 * x * z, 2.0 * y * z, 2.0 * x, 2.0 * y, 2.0 * z], 1.0)
        })
        .collect();
    let f = ols(&rows, 0)?;
    let b = &f.beta;
    let m = Matrix3::new(b[0], b[3], b[4], b[3], b[1], b[5], b[4], b[5], b[2]);
    let v = Vector3::new(b[6], b[7], b[8]);
    let h = -(m.try_inverse()? * v);
    let k = 1.0 + h.dot(&(m * h));
    if !(k.is_finite() && k > 0.0) {
        return None;
    }
    let q = m / k;
    let eig = SymmetricEigen::new(q);
    if eig.eigenvalues.iter().any(|l| !(l.is_finite() && *l > 0.0)) {
        return None;
    }
    let det = eig.eigenvalues.product();
    let radius = det.powf(-1.0 / 6.0);
    let sqrt_q = eig.eigenvectors
        * Matrix3::from_diagonal(&eig.eigenvalues.map(f64::sqrt))
        * eig.eigenvectors.transpose();
    Some((h, sqrt_q * radius, radius))
}

/// How well `pts` cover the directions: the smallest eigenvalue of their covariance, less the
/// noise's variance `noise_ut²`, over their mean square. About 1/3 for every direction alike (a
/// little less with a hard iron), 0 for a field that turns about one axis only (a robot on the
/// ground: a cone), for small rotations, and for noise alone.
pub(super) fn spread(pts: &[Vector3<f64>], noise_ut: f64) -> f64 {
    if pts.len() < 3 {
        return 0.0;
    }
    let n = pts.len() as f64;
    let mean = pts.iter().sum::<Vector3<f64>>() / n;
    let cov = pts.iter().map(|p| (p - mean) * (p - mean).transpose()).sum::<Matrix3<f64>>() / n;
    let ms = pts.iter().map(Vector3::norm_squared).sum::<f64>() / n;
    let low = SymmetricEigen::new(cov).eigenvalues.min() - noise_ut * noise_ut;
    if ms > 0.0 { (low / ms).max(0.0) } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Directions spread evenly over the sphere (a Fibonacci lattice).
    fn sphere(n: usize) -> Vec<Vector3<f64>> {
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let r = (1.0 - z * z).sqrt();
                let a = golden * i as f64;
                Vector3::new(r * a.cos(), r * a.sin(), z)
            })
            .collect()
    }

    /// Deterministic noise of RMS about `rms` per axis.
    fn noise(i: usize, rms: f64) -> Vector3<f64> {
        let f = |k: f64| ((i as f64 * k).sin() * 43_758.545_3).rem_euclid(1.0) - 0.5;
        Vector3::new(f(12.989_8), f(78.233), f(37.719)) * (rms * 12f64.sqrt())
    }

    #[test]
    fn a_known_hard_and_soft_iron_is_recovered() {
        let h = Vector3::new(8.0, -5.0, 30.0);
        let a = Matrix3::new(1.15, 0.05, 0.02, 0.05, 0.9, -0.03, 0.02, -0.03, 1.05);
        let pts: Vec<Vector3<f64>> =
            sphere(2000).iter().enumerate().map(|(i, u)| a * (u * 49.0) + h + noise(i, 0.5)).collect();
        let (c, s, radius) = fit(&pts).expect("an ellipsoid");
        assert!((c - h).norm() < 0.1, "centre {c:?}");
        // S·A is a rotation times a scale; A symmetric and S symmetric: S = A⁻¹ at determinant 1.
        let truth = a.try_inverse().unwrap() * a.determinant().cbrt();
        assert!((s - truth).abs().max() < 2e-3, "{s:?} against {truth:?}");
        assert!((radius - 49.0 * a.determinant().cbrt()).abs() < 0.1, "radius {radius}");
        // Every corrected point lies on the sphere.
        let worst = pts.iter().map(|p| ((s * (p - c)).norm() - radius).abs()).fold(0.0, f64::max);
        assert!(worst < 3.0, "{worst}");
    }

    #[test]
    fn the_spread_tells_every_direction_from_a_turn_about_z() {
        let all: Vec<Vector3<f64>> = sphere(500).iter().map(|u| u * 49.0).collect();
        assert!((spread(&all, 0.0) - 1.0 / 3.0).abs() < 0.02, "{}", spread(&all, 0.0));
        // A robot on level ground: the field turns about z on a cone of its dip, with noise.
        let cone: Vec<Vector3<f64>> = (0..500)
            .map(|i| {
                Vector3::new((i as f64 * 0.1).cos() * 20.0, (i as f64 * 0.1).sin() * 20.0, 44.0)
                    + noise(i, 2.0)
            })
            .collect();
        assert!(spread(&cone, 2.0) < 1e-3, "{}", spread(&cone, 2.0));
        // Noise alone (a sensor that does not turn) spreads in every direction: not coverage.
        let still: Vec<Vector3<f64>> =
            (0..500).map(|i| Vector3::new(20.0, 0.0, 44.0) + noise(i, 2.0)).collect();
        assert!(spread(&still, 2.0) < 1e-3, "{}", spread(&still, 2.0));
    }
}
