//! The gyro's and the accelerometer's biases from the rotation of gravity in the body.
//!
//! Gravity is fixed in the world, so in the body it turns as `ġ = g × ω`. With a gyro bias
//! `b_g` and an accelerometer bias `b_a` the measured specific force `f = g + b_a` and rotation
//! `θ = ∫ω + b_g·Δt` over consecutive quasi-static blocks give, to first order,
//! `Δf − f × θ = θ × b_a − Δt·(f × b_g)`: linear in both biases. A bias of the accelerometer
//! stays fixed in the body while the robot turns, where a true tilt turns with it; a bias of
//! the gyro turns gravity where the robot did not turn. The gyro's bias about gravity (z on
//! level ground) is not observable this way (its standard error says so), and the
//! accelerometer's along z is left out: a ground robot barely rotates about x and y, so it
//! would trade off against the gyro's x and y (the norm check sees it).

use nalgebra::{Matrix3, Vector3};
use serde_json::json;

use super::stats::{HAC_LAG, ols};
use super::{BLOCK_S, Data, Imu, Odo, Report, SIGNIFICANCE, Severity, gravity_blocks, num};

/// `[v]×`, the matrix of `v × ·`.
fn cross_matrix(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Fit both biases; report them and raise `gyro_bias` (x, y) and `accel_bias` findings.
pub(super) fn rotation_biases(r: &mut Report, d: &Data, imu: &Imu<'_>, odo: &Odo<'_>) {
    let mut rows = Vec::new();
    for (f0, f1, th) in gravity_blocks(imu, Some(odo)) {
        let f = 0.5 * (f0 + f1);
        let y = (f1 - f0) - f.cross(&th);
        let (a, g) = (cross_matrix(&th), -BLOCK_S * cross_matrix(&f));
        for i in 0..3 {
            let x = vec![a[(i, 0)], a[(i, 1)], g[(i, 0)], g[(i, 1)], g[(i, 2)]];
            rows.push((x, y[i]));
        }
    }
    if rows.len() < 300 {
        r.estimate("accel.bias_m_per_s2", super::none("fewer than 100 quasi-static blocks"));
        return;
    }
    // Three rows a block: the lag covers as many blocks as elsewhere.
    let Some(fit) = ols(&rows, 3 * HAC_LAG) else { return };
    let val = |i: usize| (fit.beta[i], fit.se(i));
    let acc: Vec<(f64, f64)> = (0..2).map(val).collect();
    let gyr: Vec<(f64, f64)> = (2..5).map(val).collect();
    let vec_est = |v: &[(f64, f64)], unit: &str| {
        json!({"value": v.iter().map(|x| num(x.0)).collect::<Vec<_>>(),
               "se": v.iter().map(|x| num(x.1)).collect::<Vec<_>>(), "unit": unit, "blocks": rows.len() / 3})
    };
    r.estimate("accel.bias_m_per_s2", vec_est(&acc, "m/s^2"));
    r.estimate("gyro.bias_from_gravity_rad_per_s", vec_est(&gyr, "rad/s"));
    let path = &imu.s.path;
    let significant = |x: (f64, f64), size: f64| x.0.abs() > SIGNIFICANCE * x.1 && x.0.abs() > size;
    // The configured RMS includes the residual bias: half of it is the bias it promises (the
    // same rule as the gyro's bias at rest).
    let g_rms = d.robot.params().gyro.rms_rad_per_s;
    let gyro_axes: Vec<usize> = (0..2).filter(|&j| significant(gyr[j], 0.5 * g_rms)).collect();
    if !gyro_axes.is_empty() {
        let mut delta = [None; 3];
        for &j in &gyro_axes {
            delta[j] = Some(gyr[j].0);
        }
        let fix = r.gyro_bias_key(d, delta);
        r.add(
            "gyro_bias",
            Severity::Warning,
            path,
            format!(
                "gravity turns in the body as if the gyro read [{:.5} ± {:.5}, {:.5} ± {:.5}] rad/s on x and y more than the robot turned, more than half its configured RMS {g_rms} rad/s: a gyro bias",
                gyr[0].0, gyr[0].1, gyr[1].0, gyr[1].1
            ),
            json!({"bias_rad_per_s": [gyr[0].0, gyr[1].0], "se": [gyr[0].1, gyr[1].1]}),
            fix,
        );
    }
    let a_rms = d.robot.params().accel.rms_m_per_s2;
    let acc_axes: Vec<usize> = (0..2).filter(|&j| significant(acc[j], 0.5 * a_rms)).collect();
    if !acc_axes.is_empty() {
        let cols: Vec<String> = acc_axes
            .iter()
            .map(|&j| format!("{:.4} from the column {}", acc[j].0, ["ax", "ay", "az"][j]))
            .collect();
        r.add(
            "accel_bias",
            Severity::Warning,
            path,
            format!(
                "the accelerometer reads [{:.3} ± {:.3}, {:.3} ± {:.3}] m/s² on x and y that stay fixed in the body while gravity turns (a true tilt turns with the robot), more than half its configured RMS {a_rms} m/s²: an accelerometer bias (it tilts roll and pitch by about bias/g)",
                acc[0].0, acc[0].1, acc[1].0, acc[1].1
            ),
            json!({"bias_m_per_s2": [acc[0].0, acc[1].0], "se": [acc[0].1, acc[1].1]}),
            format!("subtract {} (calibrate the accelerometer: robot.toml has no key for its bias)", cols.join(", ")),
        );
    }
}
