//! `locfuse eval`: an estimate against the truth.
//!
//! ## Matching
//! For every truth sample whose time lies within the estimate's time span, the estimate is
//! interpolated at the truth's time: position linearly, each Euler angle linearly along the
//! shorter way round the circle (Eq. (58)), between the two estimate rows around it (an estimate
//! row at the very same stamp is used as is; of rows with the same stamp, the last). Truth
//! samples outside the span are not compared, nor those in a gap of the estimate (longer than
//! [`MAX_GAP_S`] and than [`GAP_INTERVALS`] of its usual intervals: interpolation across it
//! would make up the poses). Both files are read once, in step and to their ends, so memory
//! does not grow with their length and every row is checked.
//!
//! ## Metrics
//! - `rmse_xyz_m`: Eq. (82); `rmse_roll_rad`, `rmse_pitch_rad`, `rmse_yaw_rad`: the same with
//!   wrapped angle differences; the largest and the final errors of each.
//! - The orientation errors of orientation benchmarks (e.g. Laidig et al., BROAD, 2021): with the
//!   error rotation `q_e = q_est ⊗ q_true⁻¹` expressed in the world frame, the total error is its
//!   angle `2·acos|w|`, the heading error the angle of its twist about the vertical
//!   `2·atan2(|z|, |w|)`, and the inclination error the angle of its remaining swing
//!   `2·acos(√(w² + z²))`; each as an RMSE over the samples.

use std::path::Path;

use locfuse_core::fusion::angle_diff;
use locfuse_core::pose::{Euler, quaternion_from_euler};
use nalgebra::Vector3;
use serde::Serialize;

use crate::log::csvfile::CsvFile;
use crate::log::{LogError, columns};

pub use crate::log::PoseSample;

/// A reader of pose files: truth CSV (`t,x,y,z,roll,pitch,yaw` or `t,roll,pitch,yaw`),
/// estimate CSV (as `locfuse fuse` writes it), or TUM (`t x y z qx qy qz qw`).
pub enum PoseReader {
    /// A CSV file and which column set it has.
    Csv(Box<CsvFile>, usize),
    /// A TUM file.
    Tum(crate::log::tum::TumFile),
}

impl PoseReader {
    /// Open `path` (or `path.gz`, plain or gzip-compressed), telling the format by its first line
    /// (a CSV header starts with `t,`).
    ///
    /// # Errors
    /// A missing or malformed file.
    pub fn open(path: &Path) -> Result<Self, LogError> {
        let path = &crate::log::input::resolve(path);
        let f = crate::log::input::Input::open(path)?;
        let mut first = String::new();
        // Only the first line is read here; a file that is not text fails in the readers.
        let _ = std::io::BufRead::read_line(&mut std::io::BufReader::new(f), &mut first);
        let first = first.trim_start();
        let is_csv = first.starts_with("t,") || first.starts_with("t ,") || first.is_empty();
        if is_csv {
            let (mut f, which) = CsvFile::open(
                path,
                &[columns::TRUTH, columns::TRUTH_ATTITUDE, columns::ESTIMATE, columns::TRUTH_POSITION],
            )?;
            f.allow_empty(which == 2);
            Ok(Self::Csv(Box::new(f), which))
        } else {
            Ok(Self::Tum(crate::log::tum::TumFile::open(path)?))
        }
    }

    /// Whether the file has positions at all.
    pub fn has_position(&self) -> bool {
        !matches!(self, Self::Csv(_, 1))
    }

    /// Whether the file has attitudes (a position-only truth, `t,x,y,z`, has none; its
    /// samples carry a zero attitude that means nothing).
    pub fn has_attitude(&self) -> bool {
        !matches!(self, Self::Csv(_, 3))
    }

    /// The 1-based line of the last sample read.
    pub fn line(&self) -> u64 {
        match self {
            Self::Csv(f, _) => f.line(),
            Self::Tum(f) => f.line(),
        }
    }

    /// The next sample.
    ///
    /// # Errors
    /// A malformed row.
    pub fn next_sample(&mut self) -> Result<Option<PoseSample>, LogError> {
        match self {
            Self::Csv(f, which) => {
                let Some(r) = f.next_row()? else { return Ok(None) };
                let v = r.values;
                let (position, attitude) = if *which == 1 {
                    (None, Euler::new(v[0], v[1], v[2]))
                } else if *which == 3 {
                    (Some(Vector3::new(v[0], v[1], v[2])), Euler::new(0.0, 0.0, 0.0))
                } else {
                    let p = Vector3::new(v[0], v[1], v[2]);
                    (p.iter().all(|c| c.is_finite()).then_some(p), Euler::new(v[3], v[4], v[5]))
                };
                let angles = [attitude.roll_rad, attitude.pitch_rad, attitude.yaw_rad];
                if angles.iter().any(|a| !a.is_finite()) {
                    return Err(f.row_error("the attitude columns must not be empty".into()));
                }
                // An angle beyond ±100 rad is not one in radians: its errors would be noise, and
                // the metrics would disagree (yaw's by the wrapped difference, the total's by the
                // rotation).
                for (k, &a) in angles.iter().enumerate() {
                    crate::log::plausible_angle(a, if *which == 1 { 1 + k } else { 4 + k }, &**f)?;
                }
                for (k, &c) in position.iter().flatten().enumerate() {
                    if let Some(reason) = crate::log::implausible_position(c) {
                        return Err(f.field_error(1 + k, reason));
                    }
                }
                Ok(Some(PoseSample { t_nanos: r.t_nanos, position, attitude }))
            }
            Self::Tum(f) => f.next_sample(),
        }
    }
}

/// The longest interval between two estimate rows across which the estimate is always
/// interpolated (s); a longer one is a gap if it is also more than [`GAP_INTERVALS`] of the
/// estimate's usual intervals (the upper quartile of the last [`RECENT_INTERVALS`] and the next):
/// truth samples in a gap are not compared. So an estimate at 1 Hz, with jitter, or of keyframes
/// every 2 s is interpolated; a 200 Hz estimate with a pause of 1.5 s, or two rows 20 s apart, is
/// not.
pub const MAX_GAP_S: f64 = 1.0;
/// See [`MAX_GAP_S`].
pub const GAP_INTERVALS: f64 = 5.0;
/// See [`MAX_GAP_S`].
pub const RECENT_INTERVALS: usize = 8;

/// The result of an evaluation (the `--json` object).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Metrics {
    /// Truth samples compared (those within the estimate's time span and not in a gap of it).
    pub samples: u64,
    /// Truth samples in the file.
    pub truth_samples: u64,
    /// Truth samples within the estimate's time span that fall in a gap of the estimate (see
    /// [`MAX_GAP_S`]), not compared.
    pub samples_in_gaps: u64,
    /// The share of the truth's time span (its first to its last sample) that the compared
    /// samples cover: the intervals between consecutive truth samples that were both compared
    /// (0–1); below 0.5 the evaluation is refused.
    pub overlap_fraction: f64,
    /// Eq. (82) (m); `null` without position truth or estimate.
    pub rmse_xyz_m: Option<f64>,
    /// RMSE of roll (rad).
    pub rmse_roll_rad: f64,
    /// RMSE of pitch (rad).
    pub rmse_pitch_rad: f64,
    /// RMSE of yaw (rad).
    pub rmse_yaw_rad: f64,
    /// RMSE of the total orientation error (rad).
    pub total_rmse_rad: f64,
    /// RMSE of the heading error (rad).
    pub heading_rmse_rad: f64,
    /// RMSE of the inclination error (rad).
    pub inclination_rmse_rad: f64,
    /// Largest position error (m).
    pub max_xyz_m: Option<f64>,
    /// Largest roll, pitch and yaw errors (rad).
    pub max_roll_pitch_yaw_rad: [f64; 3],
    /// Largest total orientation error (rad).
    pub max_total_rad: f64,
    /// Position error at the last sample (m).
    pub final_xyz_m: Option<f64>,
    /// Roll, pitch and yaw errors at the last sample (rad, signed: estimate − truth).
    pub final_roll_pitch_yaw_rad: [f64; 3],
    /// Total orientation error at the last sample (rad).
    pub final_total_rad: f64,
}

/// Orientation errors `(total, heading, inclination)` of `est` against `truth` (rad).
pub fn orientation_errors(est: Euler, truth: Euler) -> (f64, f64, f64) {
    let qe = quaternion_from_euler(est) * quaternion_from_euler(truth).inverse();
    let (w, z) = (qe.w.abs(), qe.k.abs());
    let total = 2.0 * w.min(1.0).acos();
    let heading = 2.0 * z.atan2(w);
    let inclination = 2.0 * (w * w + z * z).sqrt().min(1.0).acos();
    (total, heading, inclination)
}

/// Interpolate between two estimate samples at `t` (module docs).
fn interpolate(a: &PoseSample, b: &PoseSample, t: i64) -> PoseSample {
    if b.t_nanos == a.t_nanos || t == a.t_nanos {
        return *a;
    }
    if t == b.t_nanos {
        return *b;
    }
    let f = (t - a.t_nanos) as f64 / (b.t_nanos - a.t_nanos) as f64;
    let ang = |x: f64, y: f64| locfuse_core::fusion::wrap_angle(x + f * angle_diff(y, x));
    PoseSample {
        t_nanos: t,
        position: a.position.zip(b.position).map(|(p, q)| p + (q - p) * f),
        attitude: Euler::new(
            ang(a.attitude.roll_rad, b.attitude.roll_rad),
            ang(a.attitude.pitch_rad, b.attitude.pitch_rad),
            ang(a.attitude.yaw_rad, b.attitude.yaw_rad),
        ),
    }
}

/// Plain `eval` needs attitudes: a position-only reference goes to `--fit-2d`.
fn refuse_position_only(truth: &PoseReader, truth_path: &Path) -> Result<(), LogError> {
    if truth.has_attitude() {
        return Ok(());
    }
    Err(LogError::Row {
        path: truth_path.to_path_buf(),
        line: 1,
        reason: "a position-only reference (t,x,y,z, e.g. GNSS): compare with `locfuse eval --fit-2d`".into(),
    })
}

/// Where the estimate stands at a reference stamp.
enum At {
    /// Before the estimate's first row.
    Before,
    /// Interpolated between the two rows around the stamp.
    Pose(PoseSample),
    /// Between two rows a gap apart (see [`MAX_GAP_S`]).
    Gap,
    /// After its last row.
    After,
}

/// The estimate's rows read forward and interpolated at increasing stamps.
struct EstimateCursor {
    reader: PoseReader,
    a: Option<PoseSample>,
    b: Option<PoseSample>,
    /// The row read after `b` to see whether it repeats `b`'s stamp.
    ahead: Option<PoseSample>,
    /// The last intervals between rows (ns), for what a gap is ([`MAX_GAP_S`]).
    recent: [i64; RECENT_INTERVALS],
    n_recent: usize,
}

impl EstimateCursor {
    fn new(reader: PoseReader) -> Result<Self, LogError> {
        let mut c =
            Self { reader, a: None, b: None, ahead: None, recent: [0; RECENT_INTERVALS], n_recent: 0 };
        c.a = c.next_stamp()?;
        c.b = c.next_stamp()?;
        Ok(c)
    }

    /// The next row of a later stamp than `b`'s: of rows with the same stamp (an estimate
    /// written per step, `fuse --live`), the last supersedes the others.
    fn next_stamp(&mut self) -> Result<Option<PoseSample>, LogError> {
        let Some(mut row) = (match self.ahead.take() {
            Some(r) => Some(r),
            None => self.reader.next_sample()?,
        }) else {
            return Ok(None);
        };
        loop {
            match self.reader.next_sample()? {
                Some(n) if n.t_nanos == row.t_nanos => row = n,
                next => {
                    self.ahead = next;
                    return Ok(Some(row));
                }
            }
        }
    }

    /// The estimate at `t_nanos`, not before the previous call's stamp. `a` stays for the next
    /// stamp (it may fall in the same interval).
    fn at(&mut self, t_nanos: i64) -> Result<At, LogError> {
        while let Some(b) = self.b.as_ref()
            && b.t_nanos < t_nanos
        {
            if let Some(a) = self.a.as_ref() {
                self.recent[self.n_recent % RECENT_INTERVALS] = b.t_nanos - a.t_nanos;
                self.n_recent += 1;
            }
            self.a = self.b.take();
            self.b = self.next_stamp()?;
        }
        let Some(a) = self.a.as_ref() else { return Ok(At::Before) };
        if a.t_nanos > t_nanos {
            return Ok(At::Before);
        }
        // The interval after `b` counts too (the first interval has no earlier one). The upper
        // quartile: one short interval (a row 5 ms after another, prediction and update rows in
        // pairs) must not make the next normal ones gaps, as their least did.
        let next = self.b.as_ref().zip(self.ahead.as_ref()).map(|(b, n)| n.t_nanos - b.t_nanos);
        // On the stack: this runs for every truth sample.
        let mut buf = [0i64; RECENT_INTERVALS + 1];
        let k = self.n_recent.min(RECENT_INTERVALS);
        buf[..k].copy_from_slice(&self.recent[..k]);
        let n = k + usize::from(next.is_some());
        if let Some(d) = next {
            buf[k] = d;
        }
        let usual = &mut buf[..n];
        usual.sort_unstable();
        let usual_s = usual.get(n.saturating_sub(1) * 3 / 4).map(|&d| d as f64 * 1e-9);
        let gap = |d_s: f64| d_s > MAX_GAP_S && usual_s.is_none_or(|u| d_s > GAP_INTERVALS * u);
        Ok(match self.b.as_ref() {
            _ if a.t_nanos == t_nanos => At::Pose(*a),
            Some(b) if b.t_nanos == t_nanos => At::Pose(*b),
            Some(b) if gap((b.t_nanos - a.t_nanos) as f64 * 1e-9) => At::Gap,
            Some(b) => At::Pose(interpolate(a, b, t_nanos)),
            None => At::After,
        })
    }

    /// Read the rows left, so that a malformed one after the reference ends is an error too.
    fn finish(mut self) -> Result<(), LogError> {
        while self.b.is_some() {
            self.b = self.next_stamp()?;
        }
        Ok(())
    }
}

/// Evaluate the estimate file against the truth file.
///
/// # Errors
/// A malformed file, or no truth sample within the estimate's time span.
pub fn evaluate(truth_path: &Path, estimate_path: &Path) -> Result<Metrics, LogError> {
    let mut truth = PoseReader::open(truth_path)?;
    refuse_position_only(&truth, truth_path)?;
    let mut est = EstimateCursor::new(PoseReader::open(estimate_path)?)?;
    let mut m = Metrics::default();
    let (mut s_xyz, mut s_r, mut s_p, mut s_y, mut s_t, mut s_h, mut s_i) =
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let mut n_xyz = 0u64;
    let mut max_xyz: f64 = 0.0;
    let (mut truth_first, mut truth_last) = (None, None);
    // The stamp of the previous truth sample if it was compared, and the time covered.
    let (mut prev_compared, mut covered_nanos) = (None::<i64>, 0i128);
    // Every truth row is read (and checked), also after the estimate's end.
    while let Some(tr) = truth.next_sample()? {
        m.truth_samples += 1;
        truth_first.get_or_insert(tr.t_nanos);
        truth_last = Some(tr.t_nanos);
        let e = match est.at(tr.t_nanos)? {
            At::Pose(e) => e,
            At::Gap => {
                m.samples_in_gaps += 1;
                prev_compared = None;
                continue;
            }
            At::Before | At::After => {
                prev_compared = None;
                continue;
            }
        };
        m.samples += 1;
        if let Some(p) = prev_compared {
            covered_nanos += i128::from(tr.t_nanos) - i128::from(p);
        }
        prev_compared = Some(tr.t_nanos);
        let d = [
            angle_diff(e.attitude.roll_rad, tr.attitude.roll_rad),
            angle_diff(e.attitude.pitch_rad, tr.attitude.pitch_rad),
            angle_diff(e.attitude.yaw_rad, tr.attitude.yaw_rad),
        ];
        s_r += d[0] * d[0];
        s_p += d[1] * d[1];
        s_y += d[2] * d[2];
        for (mx, v) in m.max_roll_pitch_yaw_rad.iter_mut().zip(d) {
            *mx = mx.max(v.abs());
        }
        let (tot, head, inc) = orientation_errors(e.attitude, tr.attitude);
        s_t += tot * tot;
        s_h += head * head;
        s_i += inc * inc;
        m.max_total_rad = m.max_total_rad.max(tot);
        m.final_roll_pitch_yaw_rad = d;
        m.final_total_rad = tot;
        if let (Some(p), Some(q)) = (e.position, tr.position) {
            let err = (p - q).norm();
            s_xyz += err * err;
            n_xyz += 1;
            max_xyz = max_xyz.max(err);
            m.final_xyz_m = Some(err);
        }
    }
    est.finish()?;
    let refuse = |reason: String| Err(LogError::Path { path: estimate_path.to_path_buf(), reason });
    if m.samples == 0 {
        return refuse(format!("no sample of {} lies within the estimate's time span", truth_path.display()));
    }
    let truth_span =
        truth_first.zip(truth_last).map_or(0.0, |(a, b)| (i128::from(b) - i128::from(a)) as f64 * 1e-9);
    let cmp_span = covered_nanos as f64 * 1e-9;
    m.overlap_fraction = if truth_span > 0.0 { cmp_span / truth_span } else { 1.0 };
    if m.overlap_fraction < MIN_OVERLAP {
        let gaps = if m.samples_in_gaps > 0 {
            format!(
                " ({} more fall in gaps of the estimate, longer than {MAX_GAP_S} s and {GAP_INTERVALS} of its usual \
                 intervals)",
                m.samples_in_gaps
            )
        } else {
            String::new()
        };
        return refuse(format!(
            "only {} of {} samples of {} ({cmp_span:.3} s of its {truth_span:.3} s) are compared{gaps}, less \
             than half: does the estimate cover the truth's time, both stamped in seconds on the same clock?",
            m.samples,
            m.truth_samples,
            truth_path.display()
        ));
    }
    let n = m.samples as f64;
    m.rmse_roll_rad = (s_r / n).sqrt();
    m.rmse_pitch_rad = (s_p / n).sqrt();
    m.rmse_yaw_rad = (s_y / n).sqrt();
    m.total_rmse_rad = (s_t / n).sqrt();
    m.heading_rmse_rad = (s_h / n).sqrt();
    m.inclination_rmse_rad = (s_i / n).sqrt();
    if n_xyz > 0 && truth.has_position() {
        m.rmse_xyz_m = Some((s_xyz / n_xyz as f64).sqrt());
        m.max_xyz_m = Some(max_xyz);
    } else {
        m.final_xyz_m = None;
    }
    check_finite(&m, truth_path, estimate_path)?;
    Ok(m)
}

/// "No position" is `None`; an overflow is an error, never `null` or NaN.
fn check_finite(m: &Metrics, truth_path: &Path, estimate_path: &Path) -> Result<(), LogError> {
    let finite = [
        ("rmse_xyz_m", m.rmse_xyz_m.unwrap_or(0.0)),
        ("max_xyz_m", m.max_xyz_m.unwrap_or(0.0)),
        ("final_xyz_m", m.final_xyz_m.unwrap_or(0.0)),
        ("rmse_roll_rad", m.rmse_roll_rad),
        ("rmse_pitch_rad", m.rmse_pitch_rad),
        ("rmse_yaw_rad", m.rmse_yaw_rad),
        ("total_rmse_rad", m.total_rmse_rad),
        ("heading_rmse_rad", m.heading_rmse_rad),
        ("inclination_rmse_rad", m.inclination_rmse_rad),
    ];
    match finite.iter().find(|(_, v)| !v.is_finite()) {
        Some((name, v)) => Err(LogError::Path {
            path: estimate_path.to_path_buf(),
            reason: format!(
                "{name} is {v}: the errors overflow (positions or angles of absurd size in {} or {})",
                truth_path.display(),
                estimate_path.display()
            ),
        }),
        None => Ok(()),
    }
}

/// The share of the truth's time span the estimate must cover.
pub const MIN_OVERLAP: f64 = 0.5;

/// The fewest positions `--fit-2d` fits a track to: a rotation and a translation fit two points
/// exactly, so a residual of two says nothing.
pub const MIN_FIT_POINTS: usize = 10;

/// The result of a rigid 2-D fit (`locfuse eval --fit-2d`, its `--json` object).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Fit2d {
    /// Reference samples matched (those within the estimate's time span).
    pub samples: u64,
    /// RMS of the horizontal distances after the fit (m).
    pub rms_m: f64,
    /// Largest horizontal distance after the fit (m).
    pub max_m: f64,
    /// The rotation of the fit, estimate → reference, about the vertical (rad, positive
    /// from north towards east).
    pub rotation_rad: f64,
    /// Its translation, north and east (m).
    pub translation_m: [f64; 2],
}

/// The rigid 2-D transform (rotation θ about the vertical, translation t) that best maps the
/// points `est` onto `reference` in the least-squares sense, and the residuals.
///
/// Closed form (the 2-D case of K. S. Arun, T. S. Huang, S. D. Blostein, "Least-squares fitting
/// of two 3-D point sets", IEEE TPAMI 9(5), 1987, 698–700): with both sets centred on their
/// means, `θ = atan2(Σ (a_x·b_y − a_y·b_x), Σ (a_x·b_x + a_y·b_y))`, `a` the estimate and `b` the
/// reference; `t = b̄ − R(θ)·ā`. No scale is fitted.
pub fn fit_rigid_2d(est: &[[f64; 2]], reference: &[[f64; 2]]) -> Fit2d {
    let n = est.len().min(reference.len());
    if n == 0 {
        return Fit2d::default();
    }
    let mean = |p: &[[f64; 2]]| {
        let s = p[..n].iter().fold([0.0, 0.0], |s, q| [s[0] + q[0], s[1] + q[1]]);
        [s[0] / n as f64, s[1] / n as f64]
    };
    let (ma, mb) = (mean(est), mean(reference));
    let (mut sin, mut cos) = (0.0, 0.0);
    for (a, b) in est[..n].iter().zip(&reference[..n]) {
        let (ax, ay, bx, by) = (a[0] - ma[0], a[1] - ma[1], b[0] - mb[0], b[1] - mb[1]);
        sin += ax * by - ay * bx;
        cos += ax * bx + ay * by;
    }
    let th = sin.atan2(cos);
    let (s, c) = th.sin_cos();
    let t = [mb[0] - (c * ma[0] - s * ma[1]), mb[1] - (s * ma[0] + c * ma[1])];
    let (mut sq, mut max): (f64, f64) = (0.0, 0.0);
    for (a, b) in est[..n].iter().zip(&reference[..n]) {
        let p = [c * a[0] - s * a[1] + t[0], s * a[0] + c * a[1] + t[1]];
        let d = (p[0] - b[0]).hypot(p[1] - b[1]);
        sq += d * d;
        max = max.max(d);
    }
    Fit2d { samples: n as u64, rms_m: (sq / n as f64).sqrt(), max_m: max, rotation_rad: th, translation_m: t }
}

/// `locfuse eval --fit-2d`: the estimate's horizontal track interpolated at the reference's
/// stamps (within its span), then [`fit_rigid_2d`].
///
/// # Errors
/// A malformed file, a file without positions, or no reference sample within the estimate's
/// span.
pub fn evaluate_fit_2d(reference_path: &Path, estimate_path: &Path) -> Result<Fit2d, LogError> {
    let mut reference = PoseReader::open(reference_path)?;
    let est = PoseReader::open(estimate_path)?;
    for (r, p) in [(&reference, reference_path), (&est, estimate_path)] {
        if !r.has_position() {
            return Err(LogError::Row {
                path: p.to_path_buf(),
                line: 1,
                reason: "has no position columns".into(),
            });
        }
    }
    let (mut a_pts, mut b_pts) = (Vec::new(), Vec::new());
    let mut est = EstimateCursor::new(est)?;
    let mut n_reference = 0u64;
    // Every reference row is read (and checked), also after the estimate's end.
    while let Some(tr) = reference.next_sample()? {
        n_reference += u64::from(tr.position.is_some());
        let e = match est.at(tr.t_nanos)? {
            At::Pose(e) => e,
            At::Before | At::Gap | At::After => continue,
        };
        if let (Some(p), Some(q)) = (e.position, tr.position) {
            a_pts.push([p.x, p.y]);
            b_pts.push([q.x, q.y]);
        }
    }
    est.finish()?;
    if a_pts.is_empty() {
        return Err(LogError::Row {
            path: estimate_path.to_path_buf(),
            line: 1,
            reason: format!("no sample of {} lies within the estimate's time span", reference_path.display()),
        });
    }
    // A fit to a few points fits them whatever the track (two points exactly).
    if a_pts.len() < MIN_FIT_POINTS || (a_pts.len() as f64) < MIN_OVERLAP * n_reference as f64 {
        return Err(LogError::Row {
            path: estimate_path.to_path_buf(),
            line: 1,
            reason: format!(
                "only {} of the {} positions of {} are compared (within the estimate's time span and not in \
                 a gap of it): a fit needs at least {MIN_FIT_POINTS} and half of them",
                a_pts.len(),
                n_reference,
                reference_path.display()
            ),
        });
    }
    Ok(fit_rigid_2d(&a_pts, &b_pts))
}

/// The horizontal track of a pose file, `[north, east]` per sample with a position (m).
///
/// # Errors
/// A malformed file.
pub fn track_2d(path: &Path) -> Result<Vec<[f64; 2]>, LogError> {
    let mut r = PoseReader::open(path)?;
    let mut v = Vec::new();
    while let Some(s) = r.next_sample()? {
        if let Some(p) = s.position {
            v.push([p.x, p.y]);
        }
    }
    Ok(v)
}

impl Fit2d {
    /// Apply the fitted motion to a point `[north, east]`.
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.rotation_rad.sin_cos();
        [c * p[0] - s * p[1] + self.translation_m[0], s * p[0] + c * p[1] + self.translation_m[1]]
    }
}

#[cfg(test)]
mod fit_tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// A track moved rigidly is fitted back exactly: the RMS is 0 and θ, t are recovered.
        #[test]
        fn rigid_motion_is_recovered(th in -3.1..3.1f64, tx in -100.0..100.0f64, ty in -100.0..100.0f64,
                                     pts in proptest::collection::vec((-50.0..50.0f64, -50.0..50.0f64), 3..40)) {
            let a: Vec<[f64; 2]> = pts.iter().map(|p| [p.0, p.1]).collect();
            prop_assume!(a.iter().any(|p| (p[0] - a[0][0]).hypot(p[1] - a[0][1]) > 1.0));
            let (s, c) = th.sin_cos();
            let b: Vec<[f64; 2]> = a.iter().map(|p| [c * p[0] - s * p[1] + tx, s * p[0] + c * p[1] + ty]).collect();
            let f = fit_rigid_2d(&a, &b);
            prop_assert!(f.rms_m < 1e-9, "{f:?}");
            prop_assert!(angle_diff(f.rotation_rad, th).abs() < 1e-9);
            prop_assert!((f.translation_m[0] - tx).abs() < 1e-7 && (f.translation_m[1] - ty).abs() < 1e-7);
        }
    }

    /// Closed form: ±(1, 0) fitted onto ±(1, e) turns by atan(e) and leaves each point
    /// `√(1 + e²) − 1` away.
    #[test]
    fn closed_form_residual() {
        let e: f64 = 0.3;
        let f = fit_rigid_2d(&[[1.0, 0.0], [-1.0, 0.0]], &[[1.0, e], [-1.0, -e]]);
        assert!((f.rotation_rad - e.atan()).abs() < 1e-12);
        assert!((f.rms_m - ((1.0 + e * e).sqrt() - 1.0)).abs() < 1e-12, "{f:?}");
        // A constant offset of 2 m on one of four points (not removable by a rigid motion).
        let a = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]];
        let mut b = a;
        b[0][0] += 2.0;
        let f = fit_rigid_2d(&a, &b);
        assert!(f.rms_m > 0.5 && f.rms_m < 1.0, "{f:?}");
    }
}
