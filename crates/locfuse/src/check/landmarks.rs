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
use super::{
    Data, Imu, Odo, Report, SIGNIFICANCE, Series, Severity, best_lag, clock_finding, est, none, num,
};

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

/// The fixes' frame against the robot's motion (`landmarks.csv`): between consecutive fixes
/// their heading must turn as the gyro does (slope +1 against the dead-reckoned heading; −1 if
/// the heading is negated, or if x and y are swapped, which mirrors the map), and a wheeled robot
/// moves along its heading (forward or back), so the fixes' displacement must point along their
/// heading: the axial coherence `mean cos 2(α − ψ)` of its direction `α` against `ψ` is near 1,
/// near 0 or below with the heading negated or the axes swapped. `fuse` would weigh such fixes
/// against the gyro and the odometry (a swap took the position RMSE from 1 mm to 42 mm).
pub(super) fn fix_frame(r: &mut Report, d: &Data, imu: &Imu<'_>, odo: &Odo<'_>, lm: &Series<3>) {
    if !d.landmark_fixes || lm.t_s.len() < 16 {
        return;
    }
    let (yaw, _) = dead_reckoning(imu, odo, 0.0);
    // A step's direction is known to about 0.24 rad beyond six times the fixes' position RMS.
    let min_step = MIN_FIX_STEP_RMS * d.robot.landmarks.map_or(0.005, |l| l.position_rms_m);
    let (mut sxy, mut sxx) = (0.0, 0.0);
    let (mut coherence, mut moves) = (0.0, 0usize);
    for i in 0..lm.t_s.len() - 1 {
        let (a, b) = (lm.t_s[i], lm.t_s[i + 1]);
        if b - a > MAX_FIX_PAIR_S {
            continue;
        }
        if let Some(dr) = yaw.delta(a, b) {
            let turn = wrap_angle(lm.v[i + 1][2] - lm.v[i][2]);
            sxy += turn * dr.x;
            sxx += dr.x * dr.x;
        }
        let step = Vector2::new(lm.v[i + 1][0] - lm.v[i][0], lm.v[i + 1][1] - lm.v[i][1]);
        if step.norm() > min_step {
            let psi = 0.5 * (lm.v[i][2] + lm.v[i][2] + wrap_angle(lm.v[i + 1][2] - lm.v[i][2]));
            coherence += (2.0 * (step.y.atan2(step.x) - psi)).cos();
            moves += 1;
        }
    }
    let turned = sxx.sqrt();
    let slope = (turned > 1.0).then(|| sxy / sxx);
    let coherence = (moves >= 10).then(|| coherence / moves as f64);
    r.estimate(
        "landmarks.frame",
        json!({"heading_slope": slope.map(num), "turned_rad": num(turned), "axial_coherence": coherence.map(num), "steps": moves}),
    );
    let negated = slope.is_some_and(|k| k < 0.0);
    let off_axis = coherence.is_some_and(|c| c < MIN_AXIAL_COHERENCE);
    if !(negated || off_axis) {
        return;
    }
    let mut what = Vec::new();
    if let Some(k) = slope.filter(|_| negated) {
        what.push(format!(
            "their heading turns against the gyro's (slope {k:.2} over {turned:.1} rad of turns, where +1)"
        ));
    }
    if let Some(c) = coherence.filter(|_| off_axis) {
        what.push(format!(
            "their displacement does not point along their heading (axial coherence {c:.2} over {moves} steps, where about 1 for a wheeled robot)"
        ));
    }
    r.add(
        "landmark_frame",
        Severity::Error,
        &lm.path,
        format!(
            "the fixes disagree with the robot's motion: {}: the heading is negated or in another convention, or x and y are swapped (another map frame: NED, x north, y east, yaw from north towards east)",
            what.join("; and ")
        ),
        json!({"heading_slope": slope, "axial_coherence": coherence, "steps": moves, "turned_rad": turned}),
        "write the fixes in the map's NED frame: x north, y east, yaw positive towards east (docs/log-format.md)".into(),
    );
}

/// The least axial coherence of the fixes' steps with their heading: about 0.9 on simulated
/// drives with fixes of 5 mm (flat, hills, slope30, seeds 2–4), −0.1 to 0.4 with x and y swapped
/// (`check::fixes_in_another_frame_are_named`). A robot driving along one diagonal only (north-east)
/// cannot show a swap: its steps are their own mirror images.
const MIN_AXIAL_COHERENCE: f64 = 0.6;

/// Fixes farther apart than this (s) are not compared as a pair.
const MAX_FIX_PAIR_S: f64 = 5.0;
/// A displacement between fixes shorter than this many position RMSs (`[landmarks]
/// position_rms_m`) has too uncertain a direction to compare.
const MIN_FIX_STEP_RMS: f64 = 6.0;
