//! Terrain: the surface `z = f(x, y)` (NED, so z is positive downwards) that the robot drives on,
//! and the attitude that the surface imposes on a robot with a given heading.

use locfuse_core::math::{PI, asin_clamped, atan2, cos, sin, sin_cos, sqrt, tan};
use nalgebra::Vector3;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// Number of sinusoidal waves that make up [`Terrain::Hills`].
pub const HILL_WAVES: usize = 6;

/// Roll and pitch imposed by the surface, with their partial derivatives
/// `[∂/∂x, ∂/∂y, ∂/∂γ]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceAttitude {
    /// Roll (rad).
    pub roll_rad: f64,
    /// Pitch (rad).
    pub pitch_rad: f64,
    /// `[∂α/∂x, ∂α/∂y, ∂α/∂γ]` (rad/m, rad/m, -).
    pub d_roll: [f64; 3],
    /// `[∂β/∂x, ∂β/∂y, ∂β/∂γ]`.
    pub d_pitch: [f64; 3],
}

/// The ground surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Terrain {
    /// Level ground, z = 0.
    Flat,
    /// A plane through the origin rising by `slope_rad` towards the azimuth `uphill_azimuth_rad`
    /// (0 = north, clockwise seen from above).
    Plane {
        /// Slope angle (rad).
        slope_rad: f64,
        /// Direction of steepest ascent from north (rad).
        uphill_azimuth_rad: f64,
    },
    /// Rolling hills: a sum of [`HILL_WAVES`] sinusoids `h = Σ A_i·sin(k_i·p + φ_i)` (h = −z, m)
    /// with random directions and phases, amplitudes scaled so that the slope never exceeds
    /// `max_slope_rad` (`Σ A_i·|k_i| = tan(max_slope)`).
    Hills {
        /// Wave vectors (rad/m).
        k: [[f64; 2]; HILL_WAVES],
        /// Amplitudes (m).
        amplitude_m: [f64; HILL_WAVES],
        /// Phases (rad).
        phase_rad: [f64; HILL_WAVES],
    },
}

impl Terrain {
    /// Random hills with wavelengths between `wavelength_m` and twice that, and a maximum slope.
    pub fn hills(rng: &mut ChaCha8Rng, max_slope_rad: f64, wavelength_m: f64) -> Self {
        let mut k = [[0.0; 2]; HILL_WAVES];
        let mut amplitude_m = [0.0; HILL_WAVES];
        let mut phase_rad = [0.0; HILL_WAVES];
        let mut sum = 0.0;
        for i in 0..HILL_WAVES {
            let dir = rng.random_range(0.0..2.0 * PI);
            let kn = 2.0 * PI / (wavelength_m * rng.random_range(1.0..2.0));
            k[i] = [kn * cos(dir), kn * sin(dir)];
            amplitude_m[i] = rng.random_range(0.5..1.0);
            phase_rad[i] = rng.random_range(0.0..2.0 * PI);
            sum += amplitude_m[i] * kn;
        }
        let scale = tan(max_slope_rad) / sum;
        for a in &mut amplitude_m {
            *a *= scale;
        }
        Self::Hills { k, amplitude_m, phase_rad }
    }

    /// `(z, ∂z/∂x, ∂z/∂y)` at `(x, y)` (m, -, -).
    pub fn surface(&self, x_m: f64, y_m: f64) -> (f64, f64, f64) {
        let s = self.surface_hessian(x_m, y_m);
        (s[0], s[1], s[2])
    }

    /// `[z, z_x, z_y, z_xx, z_xy, z_yy]` at `(x, y)`.
    pub fn surface_hessian(&self, x_m: f64, y_m: f64) -> [f64; 6] {
        match *self {
            Self::Flat => [0.0; 6],
            Self::Plane { slope_rad, uphill_azimuth_rad } => {
                let (s, c) = sin_cos(uphill_azimuth_rad);
                let t = tan(slope_rad);
                [-t * (c * x_m + s * y_m), -t * c, -t * s, 0.0, 0.0, 0.0]
            }
            Self::Hills { k, amplitude_m, phase_rad } => {
                let mut out = [0.0; 6];
                for i in 0..HILL_WAVES {
                    let (s, c) = sin_cos(k[i][0] * x_m + k[i][1] * y_m + phase_rad[i]);
                    let (a, kx, ky) = (amplitude_m[i], k[i][0], k[i][1]);
                    out[0] -= a * s;
                    out[1] -= a * c * kx;
                    out[2] -= a * c * ky;
                    out[3] += a * s * kx * kx;
                    out[4] += a * s * kx * ky;
                    out[5] += a * s * ky * ky;
                }
                out
            }
        }
    }

    /// Roll and pitch (rad) of a robot with heading `yaw_rad` standing on the surface at
    /// `(x, y)`: its body z axis is the surface's downward normal.
    pub fn roll_pitch(&self, x_m: f64, y_m: f64, yaw_rad: f64) -> (f64, f64) {
        let a = self.attitude(x_m, y_m, yaw_rad);
        (a.roll_rad, a.pitch_rad)
    }

    /// Roll and pitch with their partial derivatives with respect to x, y (per m) and the
    /// heading (per rad): analytic in the heading, and in x and y zero on planes and central
    /// differences on hills.
    pub fn attitude(&self, x_m: f64, y_m: f64, yaw_rad: f64) -> SurfaceAttitude {
        let [_, zx, zy, zxx, zxy, zyy] = self.surface_hessian(x_m, y_m);
        let norm = sqrt(1.0 + zx * zx + zy * zy);
        let n = Vector3::new(-zx, -zy, 1.0) / norm;
        // n in the yawed frame: Rz(γ)ᵀ·n = Ry(β)·Rx(α)·e3 = [cα·sβ, −sα, cα·cβ].
        let (sg, cg) = sin_cos(yaw_rad);
        let turn = |v: Vector3<f64>| Vector3::new(cg * v.x + sg * v.y, -sg * v.x + cg * v.y, v.z);
        let np = turn(n);
        let h2 = np.x * np.x + np.z * np.z; // cos²α
        // dα = −dn'_y/cos α, dβ = (n'_z·dn'_x − n'_x·dn'_z)/cos²α.
        let d = |dn: Vector3<f64>| {
            if h2 > 0.0 { (-dn.y / sqrt(h2), (np.z * dn.x - np.x * dn.z) / h2) } else { (0.0, 0.0) }
        };
        // ∂n'/∂γ = (n'_y, −n'_x, 0); ∂n/∂x and ∂n/∂y from the Hessian (unit-normal derivative).
        let (rg, pg) = d(Vector3::new(np.y, -np.x, 0.0));
        let dn = |raw: Vector3<f64>| turn((raw - n * n.dot(&raw)) / norm);
        let (rx, px) = d(dn(Vector3::new(-zxx, -zxy, 0.0)));
        let (ry, py) = d(dn(Vector3::new(-zxy, -zyy, 0.0)));
        SurfaceAttitude {
            roll_rad: asin_clamped(-np.y),
            pitch_rad: atan2(np.x, np.z),
            d_roll: [rx, ry, rg],
            d_pitch: [px, py, pg],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use locfuse_core::pose::{Euler, rotation_from_euler};
    use rand::SeedableRng;

    #[test]
    fn plane_attitude_matches_a_pitched_robot() {
        let t = Terrain::Plane { slope_rad: 0.3, uphill_azimuth_rad: 0.0 };
        // Facing north up the slope: nose up, no roll.
        let (r, p) = t.roll_pitch(1.0, 2.0, 0.0);
        assert!(r.abs() < 1e-12 && (p - 0.3).abs() < 1e-12);
        // Facing east: the slope rises on the left, so the right side is down: positive roll.
        let (r, p) = t.roll_pitch(0.0, 0.0, PI / 2.0);
        assert!((r - 0.3).abs() < 1e-12 && p.abs() < 1e-12, "{r} {p}");
        // The body z axis is normal to the plane for any heading.
        for yaw in [0.3, 1.7, -2.5] {
            let (r, p) = t.roll_pitch(0.0, 0.0, yaw);
            let z = rotation_from_euler(Euler::new(r, p, yaw)) * Vector3::z();
            let (_, zx, zy) = t.surface(0.0, 0.0);
            assert!((z.cross(&Vector3::new(-zx, -zy, 1.0))).norm() < 1e-12);
        }
        // Going north raises the robot (z decreases).
        assert!(t.surface(1.0, 0.0).0 < 0.0);
    }

    #[test]
    fn attitude_partials_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for t in
            [Terrain::Plane { slope_rad: 0.5, uphill_azimuth_rad: 0.7 }, Terrain::hills(&mut rng, 0.25, 1.0)]
        {
            for (x, y, g) in [(0.3, -0.2, 0.4), (1.0, 0.5, -2.0), (-0.7, 0.1, 3.0)] {
                let a = t.attitude(x, y, g);
                let h = 1e-6;
                let num = |dx: f64, dy: f64, dg: f64| {
                    let p = t.roll_pitch(x + dx, y + dy, g + dg);
                    let m = t.roll_pitch(x - dx, y - dy, g - dg);
                    ((p.0 - m.0) / (2.0 * h), (p.1 - m.1) / (2.0 * h))
                };
                for (k, (dx, dy, dg)) in [(h, 0.0, 0.0), (0.0, h, 0.0), (0.0, 0.0, h)].into_iter().enumerate()
                {
                    let (nr, np) = num(dx, dy, dg);
                    assert!(
                        (nr - a.d_roll[k]).abs() < 1e-6 && (np - a.d_pitch[k]).abs() < 1e-6,
                        "{k}: {nr} {np} vs {a:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn hills_respect_the_maximum_slope_and_the_gradient_is_right() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let h = Terrain::hills(&mut rng, 0.2, 1.5);
        let mut max_slope: f64 = 0.0;
        for i in 0..100 {
            for j in 0..100 {
                let (x, y) = (f64::from(i) * 0.05, f64::from(j) * 0.05);
                let (z, zx, zy) = h.surface(x, y);
                max_slope = max_slope.max((zx * zx + zy * zy).sqrt().atan());
                let e = 1e-6;
                assert!(((h.surface(x + e, y).0 - z) / e - zx).abs() < 1e-5);
                assert!(((h.surface(x, y + e).0 - z) / e - zy).abs() < 1e-5);
            }
        }
        assert!(max_slope <= 0.2 + 1e-12 && max_slope > 0.05, "{max_slope}");
        // The Hessian against differences of the gradient.
        let (x, y, e) = (0.37, -1.2, 1e-6);
        let s = h.surface_hessian(x, y);
        let (px, py) = (h.surface_hessian(x + e, y), h.surface_hessian(x, y + e));
        assert!(((px[1] - s[1]) / e - s[3]).abs() < 1e-5 && ((py[1] - s[1]) / e - s[4]).abs() < 1e-5);
        assert!(((py[2] - s[2]) / e - s[5]).abs() < 1e-5);
    }
}
