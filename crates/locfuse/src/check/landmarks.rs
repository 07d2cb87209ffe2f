//! The landmark stream's clock offset: the fixes' heading and displacement against the ones
//! dead-reckoned from the gyro (heading) and the odometry (distance), over candidate lags.
//!
//! The heading is the Z-Y-X yaw, integrated as `ψ̇ = (ω_y·sin φ + ω_z·cos φ)/cos θ` with roll
//! `φ` and pitch `θ` from the accelerometer (so it holds on slopes); a step of the odometry
//! moves the robot by `Δs·cos θ·(cos ψ, sin ψ)` horizontally. The dead-reckoned heading is
//! off the map's by a constant (and a slow drift), taken per fix as the circular mean of the
//! difference over the fixes within ±10 s. Each fix counts with its heading error
//! (`[landmarks] heading_rms_rad`) and each step between fixes with its displacement error
//! (`position_rms_m` at both ends, `[odometry] relative_error` of the distance).

use locfuse_core::fusion::wrap_angle;
use nalgebra::{Rotation2, Vector2, Vector3};
use serde_json::json;

use super::stats::Cumulative;
use super::{Data, Imu, Odo, Report, SIGNIFICANCE, Series, best_lag, clock_finding, est, none, num};

/// The dead-reckoned heading (`x` of the first; `y` integrates `cos θ`) on the IMU's samples,
/// and the horizontal path with that heading at the odometry's stamps put on the IMU's clock.
fn dead_reckoning(imu: &Imu<'_>, odo: &Odo<'_>, odo_offset_s: f64) -> (Cumulative, Cumulative) {
    // Roll and pitch from the specific force averaged over ±0.25 s; the yaw rate from them.
    let t = &imu.s.t_s;
    let tilt: Vec<(f64, f64)> = t
        .iter()
        .map(|&ti| {
            let f = imu
                .accel_cum
                .delta(ti - 0.25, ti + 0.25)
                .or_else(|| imu.accel_cum.delta(ti, ti + 0.25))
                .unwrap_or_else(|| Vector3::new(0.0, 0.0, -1.0));
            // FRD at rest: ay = −g·sin φ·cos θ, az = −g·cos φ·cos θ, ax = g·sin θ.
            ((-f.y).atan2(-f.z), f.x.atan2(f.y.hypot(f.z)))
        })
        .collect();
    let rates: Vec<Vector3<f64>> = imu
        .gyro
        .iter()
        .zip(&tilt)
        .map(|(g, (roll, pitch))| {
            Vector3::new((g.y * roll.sin() + g.z * roll.cos()) / pitch.cos(), pitch.cos(), 0.0)
        })
        .collect();
    // x: the heading; y: cos θ, whose integral over a step over its length is the mean.
    let yaw = Cumulative::new(t, &rates, 5.0 * (t[t.len() - 1] - t[0]) / t.len() as f64);
    // The horizontal path with the dead-reckoned heading, at the odometry's stamps.
    let mut p = Vector2::zeros();
    let mut cum = vec![Vector3::zeros()];
    let s = odo.s;
    let t_odo: Vec<f64> = s.t_s.iter().map(|t| t + odo_offset_s).collect();
    for k in 1..s.t_s.len() {
        let (a, b) = (t_odo[k - 1], t_odo[k]);
        let ds = 0.5 * ((s.v[k][0] - s.v[k - 1][0]) + (s.v[k][1] - s.v[k - 1][1]));
        if let (Some(psi), Some(c)) = (yaw.at(0.5 * (a + b)), yaw.delta(a, b)) {
            let cos_pitch = if b > a { c.y / (b - a) } else { 1.0 };
            p += ds * cos_pitch * Vector2::new(psi.x.cos(), psi.x.sin());
        }
        cum.push(Vector3::new(p.x, p.y, 0.0));
    }
    let path = Cumulative::from_cumulative(&t_odo, cum);
    (yaw, path)
}

/// Estimate `[time_offsets] landmarks_s` from `landmarks.csv` (pose fixes).
///
/// `odo_offset_s` puts the odometry on the IMU's clock (its own clock offset, when significant).
pub(super) fn clock_offset_landmarks(
    r: &mut Report,
    d: &Data,
    imu: &Imu<'_>,
    odo: &Odo<'_>,
    odo_offset_s: f64,
    lm: &Series<3>,
) {
    const NAME: &str = "time_offsets.landmarks_s";
    if !d.landmark_fixes {
        r.estimate(NAME, none("markers.csv holds detections, not poses: not estimated"));
        return;
    }
    let n = lm.t_s.len();
    if n < 16 || lm.t_s[n - 1] - lm.t_s[0] < 14.0 {
        r.estimate(NAME, none("fewer than 16 fixes over at least 14 s"));
        return;
    }
    let (yaw, path) = dead_reckoning(imu, odo, odo_offset_s);
    let (sp2, sh2) =
        d.robot.landmarks.map_or((2.5e-5, 0.01), |l| (l.position_rms_m.powi(2), l.heading_rms_rad.powi(2)));
    let delta = d.robot.params().odometry.rel_error;
    let fix = |i: usize| Vector2::new(lm.v[i][0], lm.v[i][1]);
    let resid = |tau: f64, seg: (f64, f64)| -> Option<f64> {
        let inside: Vec<usize> = (0..n).filter(|&i| lm.t_s[i] >= seg.0 && lm.t_s[i] <= seg.1).collect();
        // The dead-reckoned heading at each fix, and its offset from the fix's.
        let dr: Vec<Option<f64>> = (0..n).map(|i| yaw.at(lm.t_s[i] + tau).map(|y| y.x)).collect();
        let offset = |i: usize| -> Option<f64> {
            let (mut c, mut sn) = (0.0, 0.0);
            for j in (0..n).filter(|&j| (lm.t_s[j] - lm.t_s[i]).abs() <= 10.0) {
                if let Some(y) = dr[j] {
                    let e = lm.v[j][2] - y;
                    (c, sn) = (c + e.cos(), sn + e.sin());
                }
            }
            (c != 0.0 || sn != 0.0).then(|| sn.atan2(c))
        };
        let (mut sum, mut count) = (0.0, 0usize);
        for &i in &inside {
            let (Some(y), Some(c)) = (dr[i], offset(i)) else { continue };
            sum += wrap_angle(lm.v[i][2] - y - c).powi(2) / sh2;
            count += 1;
            if i + 1 < n && lm.t_s[i + 1] <= seg.1 {
                let Some(step) = path.delta(lm.t_s[i] + tau, lm.t_s[i + 1] + tau) else { continue };
                let dr_step = Rotation2::new(c) * step.xy();
                let var = 2.0 * sp2 + (delta * dr_step.norm()).powi(2);
                sum += (fix(i + 1) - fix(i) - dr_step).norm_squared() / var;
            }
        }
        (count >= 4).then(|| sum / count as f64)
    };
    let span = (lm.t_s[0] + 2.0, lm.t_s[n - 1] - 2.0);
    let Some((tau, se, _)) = best_lag(span, &resid) else {
        r.estimate(NAME, none("not enough fixes overlapping the IMU and odometry"));
        return;
    };
    if se > 0.2 {
        r.estimate(
            NAME,
            json!({"value": null, "se": num(se), "reason": "not identifiable: the robot turns and moves too little between fixes"}),
        );
        return;
    }
    r.estimate(NAME, est(tau, se, "s"));
    let old = d.robot.time_offsets.and_then(|o| o.landmarks_s).unwrap_or(0.0);
    if tau.abs() > 0.05 && tau.abs() > SIGNIFICANCE * se {
        let what = "the landmark fixes' heading and displacement match the gyro's and the odometry's";
        clock_finding(r, &lm.path, "landmarks_s", what, (tau, se, old), json!({}));
    }
}
