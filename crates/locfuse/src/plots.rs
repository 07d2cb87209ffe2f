//! SVG plots of a reproduction: one trajectory like the paper's Fig. 5, the errors over time of
//! one run, and bar charts of Tables 4 and 5.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use locfuse_core::SensorSet;
use locfuse_core::fusion::angle_diff;
use locfuse_sim::Scenario;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::reproduce::{METHODS, Options, Report, SENSOR_ROWS, config};
use crate::run::run_sim_in;
use crate::setup::Method;

const SIZE: (u32, u32) = (900, 640);
const COLORS: [RGBColor; 4] =
    [RGBColor(31, 119, 180), RGBColor(214, 39, 40), RGBColor(44, 160, 44), RGBColor(0, 0, 0)];

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow::anyhow!("plotting: {e}")
}

/// Height of the strip above the charts that holds the title and the legend (px): the legend
/// never covers a curve.
const HEAD_PX: u32 = 64;
/// Margin around each chart (px); the right one leaves room for the last tick label.
const MARGIN_PX: u32 = 12;
const MARGIN_RIGHT_PX: u32 = 36;

/// A tick label: at most three decimals, trailing zeros dropped, never `-0`.
#[expect(clippy::trivially_copy_pass_by_ref, reason = "the signature plotters' label formatters take")]
fn tick(v: &f64) -> String {
    let s = format!("{:.3}", v + 0.0);
    let s = if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.') } else { &s };
    if s == "-0" { "0".to_owned() } else { s.to_owned() }
}

/// How a legend entry is drawn.
#[derive(Clone, Copy)]
enum Key {
    Line,
    Bar,
}

/// Draw `title` and a one-row legend of `items` into `head`, the strip above the charts.
fn head<DB: DrawingBackend>(
    head: &DrawingArea<DB, Shift>,
    title: &str,
    items: &[(&str, RGBColor)],
    key: Key,
) -> Result<()> {
    let (w, _) = head.dim_in_pixel();
    let title_style = TextStyle::from(("sans-serif", 21).into_font()).pos(Pos::new(HPos::Center, VPos::Top));
    head.draw(&Text::new(title.to_owned(), (i32::try_from(w / 2)?, 8), title_style)).map_err(err)?;
    let font = ("sans-serif", 15).into_font();
    // Item widths from the text length: ~8 px per character at 15 px, plus the key and a gap.
    let widths: Vec<i32> =
        items.iter().map(|(n, _)| 30 + 8 * i32::try_from(n.chars().count()).unwrap_or(20) + 24).collect();
    let total: i32 = widths.iter().sum();
    let mut x = (i32::try_from(w)? - total).max(0) / 2;
    let y = 44;
    for ((name, color), width) in items.iter().zip(widths) {
        match key {
            Key::Line => head.draw(&PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3))),
            Key::Bar => head.draw(&Rectangle::new([(x + 4, y - 6), (x + 20, y + 6)], color.filled())),
        }
        .map_err(err)?;
        let style = TextStyle::from(font.clone()).pos(Pos::new(HPos::Left, VPos::Center));
        head.draw(&Text::new((*name).to_owned(), (x + 30, y), style)).map_err(err)?;
        x += width;
    }
    Ok(())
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
    run_sim_in(opts.precision, &cfg, opts.seed, SensorSet::cumulative(1), &mse, |_, o, tr| {
        odo.push((o.pose.position_m.y, o.pose.position_m.x));
        truth.push((tr.position_m.y, tr.position_m.x));
    });
    run_sim_in(opts.precision, &cfg, opts.seed, SensorSet::ALL, &mse, |_, o, _| {
        all.push((o.pose.position_m.y, o.pose.position_m.x));
    });
    let path = dir.join("trajectory.svg");
    let pts = truth.iter().chain(&odo).chain(&all);
    let (mut lo, mut hi) = ((f64::INFINITY, f64::INFINITY), (f64::NEG_INFINITY, f64::NEG_INFINITY));
    for p in pts {
        lo = (lo.0.min(p.0), lo.1.min(p.1));
        hi = (hi.0.max(p.0), hi.1.max(p.1));
    }
    let series = [
        (&truth, "truth", COLORS[3]),
        (&odo, "odometry only", COLORS[1]),
        (&all, "all sensors fused (mse)", COLORS[0]),
    ];
    let title = format!("One random trajectory, 0° slope, {} s (seed {})", opts.duration_s, opts.seed);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (top, body) = root.split_vertically(HEAD_PX);
        let items: Vec<(&str, RGBColor)> = series.iter().map(|(_, n, c)| (*n, *c)).collect();
        head(&top, &title, &items, Key::Line)?;
        let mut c = equal_scale_chart(&body, lo, hi)?;
        c.configure_mesh()
            .x_desc("east y (m)")
            .y_desc("north x (m)")
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(err)?;
        for (data, _, color) in series {
            c.draw_series(LineSeries::new(data.iter().copied(), color.stroke_width(2))).map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    crate::log::write::write_text(&path, &svg)?;
    Ok(path)
}

/// Axis ranges around the box `lo`–`hi` (x, y) that give both axes the same units per pixel on a
/// plotting area of `px` (width, height) pixels, with a margin of 4 % on the tighter axis.
fn equal_scale(lo: (f64, f64), hi: (f64, f64), px: (u32, u32)) -> ((f64, f64), (f64, f64)) {
    let (w, h) = (f64::from(px.0.max(1)), f64::from(px.1.max(1)));
    let per_px = ((hi.0 - lo.0) / w).max((hi.1 - lo.1) / h).max(1e-6) * 1.08;
    let (half_x, half_y) = (0.5 * per_px * w, 0.5 * per_px * h);
    let mid = (0.5 * (lo.0 + hi.0), 0.5 * (lo.1 + hi.1));
    ((mid.0 - half_x, mid.0 + half_x), (mid.1 - half_y, mid.1 + half_y))
}

/// A trajectory chart on `body` holding the box `lo`–`hi` (east, north) at one scale on both
/// axes: the plotting area's size in pixels, measured on a scratch chart of the same layout,
/// sets the metres per pixel of the wider span for both.
fn equal_scale_chart<DB: DrawingBackend>(
    body: &DrawingArea<DB, Shift>,
    lo: (f64, f64),
    hi: (f64, f64),
) -> Result<ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>> {
    let (px_w, px_h) = {
        let mut scratch = String::new();
        let area = SVGBackend::with_string(&mut scratch, body.dim_in_pixel()).into_drawing_area();
        let c = trajectory_chart(&area, (0.0, 1.0), (0.0, 1.0))?;
        c.plotting_area().dim_in_pixel()
    };
    let (x, y) = equal_scale(lo, hi, (px_w, px_h));
    trajectory_chart(body, x, y)
}

/// The trajectory's chart on `area` with east `x` and north `y` ranges (m).
fn trajectory_chart<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    x: (f64, f64),
    y: (f64, f64),
) -> Result<ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>> {
    ChartBuilder::on(area)
        .margin(MARGIN_PX)
        .margin_right(MARGIN_RIGHT_PX)
        .x_label_area_size(45)
        .y_label_area_size(64)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)
        .map_err(err)
}

/// Position and heading errors over time of the first trajectory at 0°, every sensor on.
fn errors_over_time(dir: &Path, opts: &Options) -> Result<PathBuf> {
    let cfg = config(Scenario::Flat, opts).map_err(err)?;
    let mut series: Vec<Vec<(f64, f64, f64)>> = vec![Vec::new(); METHODS.len()];
    run_sim_in(opts.precision, &cfg, opts.seed, SensorSet::ALL, &METHODS, |i, o, tr| {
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
        let (top, body) = root.split_vertically(HEAD_PX);
        let items: Vec<(&str, RGBColor)> = METHODS.iter().zip(COLORS).map(|(m, c)| (m.name(), c)).collect();
        head(&top, "Errors over time, 0° slope, all sensors (first trajectory)", &items, Key::Line)?;
        let (upper, lower) = body.split_vertically((SIZE.1 - HEAD_PX) / 2);
        for (panel, area, unit) in
            [(0usize, upper, "position error (mm)"), (1, lower, "heading error (mrad)")]
        {
            let ymax =
                series.iter().flatten().map(|p| if panel == 0 { p.1 } else { p.2 }).fold(1.0, f64::max)
                    * 1.05;
            let mut c = ChartBuilder::on(&area)
                .margin(MARGIN_PX)
                .margin_right(MARGIN_RIGHT_PX)
                .x_label_area_size(40)
                .y_label_area_size(64)
                .build_cartesian_2d(0.0..opts.duration_s, 0.0..ymax)
                .map_err(err)?;
            c.configure_mesh()
                .x_desc("time (s)")
                .y_desc(unit)
                .x_label_formatter(&tick)
                .y_label_formatter(&tick)
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(err)?;
            for (i, color) in COLORS.iter().enumerate().take(METHODS.len()) {
                c.draw_series(LineSeries::new(
                    series[i].iter().map(|p| (p.0, if panel == 0 { p.1 } else { p.2 })),
                    color.stroke_width(1),
                ))
                .map_err(err)?;
            }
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
        // Per sensor row: ekf, mse-paper, mse (ours) and the paper's EKF and method.
        let names = ["ekf", "mse-paper", "mse", "paper: EKF", "paper: method"];
        let colors = [COLORS[0], COLORS[1], COLORS[2], RGBColor(158, 202, 225), RGBColor(252, 174, 145)];
        let (strip, body) = root.split_vertically(HEAD_PX);
        let items: Vec<(&str, RGBColor)> = names.iter().copied().zip(colors).collect();
        let title = format!("Table {} (slope {}°): RMSE, ours and the paper's", 4 + index, t.slope_deg);
        head(&strip, &title, &items, Key::Bar)?;
        let (top, bottom) = body.split_vertically((SIZE.1 - HEAD_PX) / 2);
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
            let ymax = groups.iter().flatten().fold(1.0f64, |a, b| a.max(*b)) * 1.08;
            let mut c = ChartBuilder::on(&area)
                .margin(MARGIN_PX)
                .margin_right(MARGIN_RIGHT_PX)
                .x_label_area_size(40)
                .y_label_area_size(64)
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
                .y_label_formatter(&tick)
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(err)?;
            for (j, color) in colors.iter().enumerate() {
                let w = 0.16;
                c.draw_series(groups.iter().enumerate().map(|(k, g)| {
                    let x0 = k as f64 - 0.4 + w * j as f64;
                    Rectangle::new([(x0, 0.0), (x0 + w * 0.9, g[j])], color.filled())
                }))
                .map_err(err)?;
            }
        }
        root.present().map_err(err)?;
    }
    crate::log::write::write_text(&path, &svg)?;
    Ok(path)
}

/// An SVG of tracks on a reference track, north up, equal scale: `reference` in black, each
/// of `tracks` in its colour, with its name in the legend (`locfuse plot-fit`).
///
/// # Errors
/// A write error.
pub fn tracks_svg(
    path: &Path,
    title: &str,
    reference: (&str, &[[f64; 2]]),
    tracks: &[(String, Vec<[f64; 2]>)],
) -> Result<PathBuf> {
    let (mut lo, mut hi) = ((f64::INFINITY, f64::INFINITY), (f64::NEG_INFINITY, f64::NEG_INFINITY));
    for p in reference.1.iter().chain(tracks.iter().flat_map(|t| t.1.iter())) {
        lo = (lo.0.min(p[1]), lo.1.min(p[0]));
        hi = (hi.0.max(p[1]), hi.1.max(p[0]));
    }
    if !lo.0.is_finite() {
        (lo, hi) = ((0.0, 0.0), (1.0, 1.0));
    }
    let colors = [COLORS[1], COLORS[0], COLORS[2], RGBColor(148, 103, 189), RGBColor(255, 127, 14)];
    let mut items: Vec<(&str, RGBColor)> = vec![(reference.0, COLORS[3])];
    items.extend(tracks.iter().zip(colors.iter().cycle()).map(|(t, c)| (t.0.as_str(), *c)));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (top, body) = root.split_vertically(HEAD_PX);
        head(&top, title, &items, Key::Line)?;
        let mut c = equal_scale_chart(&body, lo, hi)?;
        c.configure_mesh()
            .x_desc("east (m)")
            .y_desc("north (m)")
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(err)?;
        c.draw_series(reference.1.iter().map(|p| Circle::new((p[1], p[0]), 2, COLORS[3].filled())))
            .map_err(err)?;
        for ((_, t), color) in tracks.iter().zip(colors.iter().cycle()) {
            c.draw_series(LineSeries::new(t.iter().map(|p| (p[1], p[0])), color.stroke_width(2)))
                .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    crate::log::write::write_text(path, &svg)?;
    Ok(path.to_path_buf())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_short_and_never_negative_zero() {
        for (v, text) in
            [(-0.0, "0"), (-1e-9, "0"), (100.0, "100"), (0.05, "0.05"), (-0.15, "-0.15"), (2.5, "2.5")]
        {
            assert_eq!(tick(&v), text, "{v}");
        }
    }

    #[test]
    fn the_trajectory_has_one_scale_on_both_axes_and_holds_the_data() {
        let (lo, hi) = ((-0.1, -0.15), (0.35, 0.2));
        for px in [(780, 500), (300, 900), (1, 1)] {
            let (x, y) = equal_scale(lo, hi, px);
            let per_px = ((x.1 - x.0) / f64::from(px.0), (y.1 - y.0) / f64::from(px.1));
            assert!((per_px.0 - per_px.1).abs() <= 1e-12 * per_px.0, "{px:?}: {per_px:?}");
            assert!(x.0 < lo.0 && x.1 > hi.0 && y.0 < lo.1 && y.1 > hi.1, "{px:?}: {x:?} {y:?}");
        }
    }
}
