//! SVG plots of a reproduction: one trajectory like the paper's Fig. 5, the errors over time of
//! one run, and bar charts of Tables 4 and 5.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use locfuse_core::SensorSet;
use locfuse_core::fusion::angle_diff;
use locfuse_sim::Scenario;
use plotters::prelude::*;

use crate::reproduce::{METHODS, Options, Report, SENSOR_ROWS, config};
use crate::run::run_sim;
use crate::setup::Method;

const SIZE: (u32, u32) = (900, 640);
const COLORS: [RGBColor; 4] =
    [RGBColor(31, 119, 180), RGBColor(214, 39, 40), RGBColor(44, 160, 44), RGBColor(0, 0, 0)];

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow::anyhow!("plotting: {e}")
}

/// Write every plot into `dir` (created if missing); returns the files.
///
/// # Errors
/// A file that cannot be written, or an override the simulator refuses.
pub fn write_all(dir: &Path, report: &Report, opts: &Options) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    let mut files = vec![trajectory(dir, opts)?, errors_over_time(dir, opts)?];
    for (i, t) in report.tables.iter().enumerate() {
        files.push(bars(dir, i, t)?);
    }
    Ok(files)
}

/// One run (the first trajectory at 0°): truth, odometry only, every sensor fused.
fn trajectory(dir: &Path, opts: &Options) -> Result<PathBuf> {
    let cfg = config(Scenario::Flat, opts).map_err(err)?;
    let mut truth: Vec<(f64, f64)> = Vec::new();
    let mut odo: Vec<(f64, f64)> = Vec::new();
    let mut all: Vec<(f64, f64)> = Vec::new();
    let mse = [Method::Mse(locfuse_core::mse_fusion::Variant::Consistent)];
    run_sim(&cfg, opts.seed, SensorSet::cumulative(1), &mse, |_, o, tr| {
        odo.push((o.pose.position_m.y, o.pose.position_m.x));
        truth.push((tr.position_m.y, tr.position_m.x));
    });
    run_sim(&cfg, opts.seed, SensorSet::ALL, &mse, |_, o, _| {
        all.push((o.pose.position_m.y, o.pose.position_m.x));
    });
    let path = dir.join("trajectory.svg");
    let pts = truth.iter().chain(&odo).chain(&all);
    let (mut lo, mut hi) = ((f64::INFINITY, f64::INFINITY), (f64::NEG_INFINITY, f64::NEG_INFINITY));
    for p in pts {
        lo = (lo.0.min(p.0), lo.1.min(p.1));
        hi = (hi.0.max(p.0), hi.1.max(p.1));
    }
    let pad = 0.05 * (hi.0 - lo.0).max(hi.1 - lo.1).max(0.01);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut c = ChartBuilder::on(&root)
            .caption(
                format!("One random trajectory, 0° slope, {} s (seed {})", opts.duration_s, opts.seed),
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d((lo.0 - pad)..(hi.0 + pad), (lo.1 - pad)..(hi.1 + pad))
            .map_err(err)?;
        c.configure_mesh()
            .x_desc("east y (m)")
            .y_desc("north x (m)")
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(err)?;
        for (data, name, color) in [
            (&truth, "truth", COLORS[3]),
            (&odo, "odometry only", COLORS[1]),
            (&all, "all sensors fused (mse)", COLORS[0]),
        ] {
            c.draw_series(LineSeries::new(data.iter().copied(), color.stroke_width(2)))
                .map_err(err)?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        }
        c.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    crate::log::write::write_text(&path, &svg)?;
    Ok(path)
}

/// Position and heading errors over time of the first trajectory at 0°, every sensor on.
fn errors_over_time(dir: &Path, opts: &Options) -> Result<PathBuf> {
    let cfg = config(Scenario::Flat, opts).map_err(err)?;
    let mut series: Vec<Vec<(f64, f64, f64)>> = vec![Vec::new(); METHODS.len()];
    run_sim(&cfg, opts.seed, SensorSet::ALL, &METHODS, |i, o, tr| {
        let t = o.t_nanos as f64 * 1e-9;
        let ep = 1e3 * (o.pose.position_m - tr.position_m).norm();
        let ey = 1e3 * angle_diff(o.pose.attitude.yaw_rad, tr.attitude.yaw_rad).abs();
        series[i].push((t, ep, ey));
    });
    let path = dir.join("errors.svg");
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (top, bottom) = root.split_vertically(SIZE.1 / 2);
        for (panel, area, unit) in [(0usize, top, "position error (mm)"), (1, bottom, "heading error (mrad)")]
        {
            let ymax =
                series.iter().flatten().map(|p| if panel == 0 { p.1 } else { p.2 }).fold(1.0, f64::max)
                    * 1.05;
            let mut c = ChartBuilder::on(&area)
                .caption(
                    if panel == 0 {
                        "Errors over time, 0° slope, all sensors (first trajectory)"
                    } else {
                        ""
                    },
                    ("sans-serif", 20),
                )
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..opts.duration_s, 0.0..ymax)
                .map_err(err)?;
            c.configure_mesh()
                .x_desc("time (s)")
                .y_desc(unit)
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(err)?;
            for (i, m) in METHODS.iter().enumerate() {
                let color = COLORS[i];
                c.draw_series(LineSeries::new(
                    series[i].iter().map(|p| (p.0, if panel == 0 { p.1 } else { p.2 })),
                    color.stroke_width(1),
                ))
                .map_err(err)?
                .label(m.name())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
            }
            c.configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 14))
                .draw()
                .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    crate::log::write::write_text(&path, &svg)?;
    Ok(path)
}

/// Bars of one table: position and heading RMSE per sensor set, our three methods and the
/// paper's two.
fn bars(dir: &Path, index: usize, t: &crate::reproduce::Table) -> Result<PathBuf> {
    let path = dir.join(format!("table{}.svg", 4 + index));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (top, bottom) = root.split_vertically(SIZE.1 / 2);
        // Per sensor row: ekf, mse-paper, mse (ours) and the paper's EKF and method.
        let names = ["ekf", "mse-paper", "mse", "paper: EKF", "paper: method"];
        let colors = [COLORS[0], COLORS[1], COLORS[2], RGBColor(158, 202, 225), RGBColor(252, 174, 145)];
        for (panel, area) in [(0usize, top), (1, bottom)] {
            let value = |r: &crate::reproduce::Row| if panel == 0 { r.rmse_xyz_mm } else { r.rmse_yaw_mrad };
            let paper = |r: &crate::reproduce::Row| if panel == 0 { r.paper[0] } else { r.paper[3] };
            let mut groups: Vec<[f64; 5]> = Vec::new();
            for (k, _) in SENSOR_ROWS.iter().enumerate() {
                let rows = &t.rows[k * METHODS.len()..(k + 1) * METHODS.len()];
                groups.push([
                    value(&rows[0]),
                    value(&rows[1]),
                    value(&rows[2]),
                    paper(&rows[0]),
                    paper(&rows[1]),
                ]);
            }
            let ymax = groups.iter().flatten().fold(1.0f64, |a, b| a.max(*b)) * 1.5;
            let mut c = ChartBuilder::on(&area)
                .caption(
                    if panel == 0 {
                        format!("Table {} (slope {}°): RMSE, ours and the paper's", 4 + index, t.slope_deg)
                    } else {
                        String::new()
                    },
                    ("sans-serif", 20),
                )
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d(-0.5..4.5f64, 0.0..ymax)
                .map_err(err)?;
            c.configure_mesh()
                .disable_x_mesh()
                .x_labels(5)
                .x_label_formatter(&|x| {
                    let k = x.round();
                    #[expect(
                        clippy::cast_possible_truncation,
                        clippy::cast_sign_loss,
                        reason = "0..5, checked"
                    )]
                    let label = ((x - k).abs() < 1e-6 && (0.0..5.0).contains(&k))
                        .then(|| SENSOR_ROWS[k as usize].to_string());
                    label.unwrap_or_default()
                })
                .y_desc(if panel == 0 { "position RMSE (mm)" } else { "heading RMSE (mrad)" })
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(err)?;
            for (j, (name, color)) in names.iter().zip(colors).enumerate() {
                let w = 0.16;
                c.draw_series(groups.iter().enumerate().map(|(k, g)| {
                    let x0 = k as f64 - 0.4 + w * j as f64;
                    Rectangle::new([(x0, 0.0), (x0 + w * 0.9, g[j])], color.filled())
                }))
                .map_err(err)?
                .label(*name)
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled()));
            }
            c.configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 13))
                .draw()
                .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    crate::log::write::write_text(&path, &svg)?;
    Ok(path)
}
