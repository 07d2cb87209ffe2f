//! The statistics of `locfuse check`: cumulative integrals read at any time, least squares
//! with a heteroscedasticity- and autocorrelation-consistent covariance, robust summaries.

use nalgebra::{DMatrix, DVector, Vector3};

/// The cumulative integral of a sampled signal (trapezoid rule), read at any time by linear
/// interpolation.
pub struct Cumulative {
    t_s: Vec<f64>,
    cum: Vec<Vector3<f64>>,
}

impl Cumulative {
    /// From samples `(t, value)` in time order; a gap longer than `max_gap_s` is bridged by
    /// holding the last value (so that a gap contributes nothing invented).
    pub fn new(t_s: &[f64], v: &[Vector3<f64>], max_gap_s: f64) -> Self {
        let mut cum = Vec::with_capacity(t_s.len());
        let mut acc = Vector3::zeros();
        for i in 0..t_s.len() {
            if i > 0 {
                let dt = t_s[i] - t_s[i - 1];
                if dt > 0.0 && dt <= max_gap_s {
                    acc += 0.5 * dt * (v[i] + v[i - 1]);
                }
            }
            cum.push(acc);
        }
        Self { t_s: t_s.to_vec(), cum }
    }

    /// From samples of a cumulative quantity itself (e.g. wheel distances).
    pub fn from_cumulative(t_s: &[f64], cum: Vec<Vector3<f64>>) -> Self {
        Self { t_s: t_s.to_vec(), cum }
    }

    /// The integral at `t` (s); `None` outside the samples' span.
    pub fn at(&self, t: f64) -> Option<Vector3<f64>> {
        let n = self.t_s.len();
        if n < 2 || !(self.t_s[0]..=self.t_s[n - 1]).contains(&t) {
            return None;
        }
        let i = self.t_s.partition_point(|&x| x <= t).clamp(1, n - 1);
        let (t0, t1) = (self.t_s[i - 1], self.t_s[i]);
        let w = if t1 > t0 { (t - t0) / (t1 - t0) } else { 1.0 };
        Some(self.cum[i - 1] + w * (self.cum[i] - self.cum[i - 1]))
    }

    /// The increment over `[a, b]`.
    pub fn delta(&self, a: f64, b: f64) -> Option<Vector3<f64>> {
        Some(self.at(b)? - self.at(a)?)
    }
}

/// A least-squares fit with its covariance.
pub struct Fit {
    /// The coefficients.
    pub beta: DVector<f64>,
    /// Their covariance (Newey–West, Bartlett weights).
    pub cov: DMatrix<f64>,
    /// Observations used.
    pub n: usize,
    /// Correlation of the fitted values with the data (R, sign of the first non-constant
    /// coefficient not included).
    pub r2: f64,
}

impl Fit {
    /// Standard error of coefficient `i`.
    pub fn se(&self, i: usize) -> f64 {
        self.cov[(i, i)].max(0.0).sqrt()
    }
    /// `β_i / se_i` (0 when the standard error is 0).
    pub fn t(&self, i: usize) -> f64 {
        let s = self.se(i);
        if s > 0.0 { self.beta[i] / s } else { 0.0 }
    }
}

/// Lag of the Newey–West covariance (observations): the slip and the sensors' filters make
/// neighbouring residuals correlated over a few samples.
pub const HAC_LAG: usize = 5;

/// Ordinary least squares `y ≈ X·β` over rows `(x, y)` with the Newey–West covariance of
/// `lag` (Newey & West, Econometrica 55 (1987) 703–708); `None` when the design is singular or
/// there are fewer rows than twice the coefficients.
pub fn ols(rows: &[(Vec<f64>, f64)], lag: usize) -> Option<Fit> {
    let n = rows.len();
    let k = rows.first()?.0.len();
    if k == 0 || n < 2 * k + 2 {
        return None;
    }
    let x = DMatrix::from_fn(n, k, |i, j| rows[i].0[j]);
    let y = DVector::from_fn(n, |i, _| rows[i].1);
    let xtx = x.transpose() * &x;
    let inv = xtx.clone().try_inverse()?;
    let beta = &inv * (x.transpose() * &y);
    let e = &y - &x * &beta;
    if !beta.iter().all(|b| b.is_finite()) {
        return None;
    }
    let mut s = DMatrix::<f64>::zeros(k, k);
    // Row i of g is the score x_i·e_i; the sums of their outer products are formed entry by entry
    // in place (one allocation, not one per row and lag: the quick checks before `fuse` call this
    // hundreds of thousands of times).
    let g = DMatrix::from_fn(n, k, |i, j| x[(i, j)] * e[i]);
    let mut m = DMatrix::<f64>::zeros(k, k);
    for l in 0..=lag.min(n - 1) {
        let w = 1.0 - l as f64 / (lag as f64 + 1.0);
        m.fill(0.0);
        for i in l..n {
            for b in 0..k {
                let gb = g[(i - l, b)];
                for a in 0..k {
                    m[(a, b)] += g[(i, a)] * gb;
                }
            }
        }
        if l == 0 {
            s += &m;
        } else {
            s += w * (&m + m.transpose());
        }
    }
    let cov = &inv * s * &inv;
    let ybar = y.mean();
    let sst: f64 = y.iter().map(|v| (v - ybar).powi(2)).sum();
    let sse: f64 = e.iter().map(|v| v * v).sum();
    let r2 = if sst > 0.0 { 1.0 - sse / sst } else { 0.0 };
    Some(Fit { beta, cov, n, r2 })
}

/// The slope `s` of `d ≈ s·p` over vector observations (through the origin), with its
/// Newey–West standard error; `None` when `p` is all zero.
pub fn vector_slope(obs: &[(Vector3<f64>, Vector3<f64>)], lag: usize) -> Option<(f64, f64)> {
    let spp: f64 = obs.iter().map(|(_, p)| p.norm_squared()).sum();
    if obs.len() < 10 || spp.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
        return None;
    }
    let s = obs.iter().map(|(d, p)| d.dot(p)).sum::<f64>() / spp;
    let g: Vec<f64> = obs.iter().map(|(d, p)| p.dot(&(d - s * p))).collect();
    let mut v = 0.0;
    for l in 0..=lag.min(g.len() - 1) {
        let w = if l == 0 { 1.0 } else { 2.0 * (1.0 - l as f64 / (lag as f64 + 1.0)) };
        v += w * (l..g.len()).map(|i| g[i] * g[i - l]).sum::<f64>();
    }
    let se = v.max(0.0).sqrt() / spp;
    (s.is_finite() && se.is_finite()).then_some((s, se))
}

/// Mean and its Newey–West standard error with `lag` (for a correlated series); `None` for
/// fewer than ten values.
pub fn mean_hac(v: &[f64], lag: usize) -> Option<(f64, f64)> {
    if v.len() < 10 {
        return None;
    }
    let rows: Vec<(Vec<f64>, f64)> = v.iter().map(|x| (vec![1.0], *x)).collect();
    let f = ols(&rows, lag)?;
    Some((f.beta[0], f.se(0)))
}

/// The median (`None` if empty).
pub fn median(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut w = v.to_vec();
    w.sort_by(f64::total_cmp);
    let n = w.len();
    Some(if n % 2 == 1 { w[n / 2] } else { 0.5 * (w[n / 2 - 1] + w[n / 2]) })
}

/// Mean and standard error of the mean (`None` for fewer than two values).
pub fn mean_se(v: &[f64]) -> Option<(f64, f64)> {
    let n = v.len();
    if n < 2 {
        return None;
    }
    let m = v.iter().sum::<f64>() / n as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64;
    Some((m, (var / n as f64).sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ols_recovers_a_line_and_its_error() {
        // y = 2 + 3x with a deterministic ±0.1 alternation.
        let rows: Vec<(Vec<f64>, f64)> = (0..200)
            .map(|i| {
                let x = f64::from(i) * 0.01;
                (vec![1.0, x], 2.0 + 3.0 * x + if i % 2 == 0 { 0.1 } else { -0.1 })
            })
            .collect();
        let f = ols(&rows, HAC_LAG).unwrap();
        assert!((f.beta[0] - 2.0).abs() < 0.05 && (f.beta[1] - 3.0).abs() < 0.05);
        assert!(f.se(1) < 0.05 && f.se(1) > 0.0);
    }

    #[test]
    fn cumulative_integrates_a_constant_and_interpolates() {
        let t: Vec<f64> = (0..11).map(|i| f64::from(i) * 0.1).collect();
        let v = vec![Vector3::new(1.0, 2.0, 0.0); 11];
        let c = Cumulative::new(&t, &v, 1.0);
        let d = c.delta(0.25, 0.75).unwrap();
        assert!((d.x - 0.5).abs() < 1e-12 && (d.y - 1.0).abs() < 1e-12);
        assert!(c.at(1.5).is_none());
    }

    #[test]
    fn median_and_mean() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        let (m, se) = mean_se(&[1.0, 3.0]).unwrap();
        assert!((m - 2.0).abs() < 1e-12 && (se - 1.0).abs() < 1e-12);
    }
}
