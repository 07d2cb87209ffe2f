//! Camera frames of ceiling marks: a grey image rendered through the pinhole model of
//! [`locfuse_core::camera`] from the true 6-DoF pose.
//!
//! Each pixel is the mean of `S × S` sub-pixel samples (supersampling). A sample's ray, through
//! the distortion model, from the camera's true pose, meets the ceiling plane; the point's mark
//! coordinates ([`locfuse_core::camera::mark_coordinates`]) pick the tag cell it falls in, or
//! the bare ceiling. Then an optional Gaussian blur, then Gaussian pixel noise, each from the
//! renderer's own seeded stream. Tags cut by the image's edge are drawn as far as they are in
//! view.

use locfuse_core::camera::{PinholeCamera, mark_coordinates};
use locfuse_core::landmark::Mark;
use locfuse_core::pose::{Euler, rotation_from_euler};
use nalgebra::Vector3;
use rand::RngExt;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// A printed tag as grey cells: `cells × cells`, row-major from its top-left corner, its
/// black square `black_cells` wide in the middle (tag36h11: 10 cells with the white margin,
/// 8 for the black square).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TagImage {
    /// Cells per side, margin included.
    pub cells: usize,
    /// Cells per side of the black square (the tag size of `mark_size_m`).
    pub black_cells: usize,
    /// Grey level of each cell (0 black, 255 white), row-major.
    pub grey: Vec<u8>,
}

/// How frames look beyond the geometry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderParams {
    /// Sub-pixel samples per pixel side (≥ 1). Default 3.
    pub supersample: usize,
    /// Grey level of the bare ceiling. Default 150.
    pub ceiling_grey: f64,
    /// RMS of the Gaussian pixel noise (grey levels). Default 2.
    pub noise_rms: f64,
    /// Standard deviation of the Gaussian blur (px); 0: none. Default 0.
    pub blur_px: f64,
}

impl Default for RenderParams {
    fn default() -> Self {
        Self { supersample: 3, ceiling_grey: 150.0, noise_rms: 2.0, blur_px: 0.0 }
    }
}

/// Renders frames of a camera; deterministic from its seed.
#[derive(Clone, Debug)]
pub struct Renderer {
    cam: PinholeCamera,
    tags: Vec<(Mark, TagImage)>,
    params: RenderParams,
    /// Normalized image coordinates `(X/Z, Y/Z)` of every sub-pixel sample (NaN outside the
    /// distortion model's range), row-major by pixel, then by sample.
    rays: Vec<[f64; 2]>,
    rng: ChaCha8Rng,
}

/// A grey image, row-major.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GreyImage {
    /// Width (px).
    pub width_px: u32,
    /// Height (px).
    pub height_px: u32,
    /// One byte per pixel, row-major from the top-left.
    pub data: Vec<u8>,
}

impl Renderer {
    /// A renderer of `cam` looking at `tags` (each mark with its printed pattern), its noise
    /// from `seed`.
    pub fn new(cam: PinholeCamera, tags: Vec<(Mark, TagImage)>, params: RenderParams, seed: u64) -> Self {
        let s = params.supersample.max(1);
        let (w, h) = (cam.width_px as usize, cam.height_px as usize);
        let mut rays = Vec::with_capacity(w * h * s * s);
        for j in 0..h {
            for i in 0..w {
                for sj in 0..s {
                    for si in 0..s {
                        // Sample centres spread evenly over the pixel [i − ½, i + ½].
                        let u = i as f64 - 0.5 + (si as f64 + 0.5) / s as f64;
                        let v = j as f64 - 0.5 + (sj as f64 + 0.5) / s as f64;
                        rays.push(cam.normalized_from_pixel(u, v).map_or([f64::NAN; 2], |(x, y)| [x, y]));
                    }
                }
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(RENDER_STREAM);
        Self { cam, tags, params: RenderParams { supersample: s, ..params }, rays, rng }
    }

    /// The frame seen from the body pose `attitude`, `position_m` (world NED).
    pub fn render(&mut self, attitude: Euler, position_m: &Vector3<f64>) -> GreyImage {
        let world_from_body = rotation_from_euler(attitude);
        let world_from_camera = world_from_body * self.cam.body_from_camera();
        let origin = position_m + world_from_body * self.cam.position_m;
        let ceiling_z = -self.cam.ceiling_height_m;
        let candidates = self.candidates(&world_from_camera, &origin);
        let (w, h) = (self.cam.width_px as usize, self.cam.height_px as usize);
        let s2 = self.params.supersample * self.params.supersample;
        let mut img = vec![0.0f64; w * h];
        for (k, px) in img.iter_mut().enumerate() {
            let mut sum = 0.0;
            for r in &self.rays[k * s2..(k + 1) * s2] {
                sum += self.sample(r, &world_from_camera, &origin, ceiling_z, &candidates);
            }
            *px = sum / s2 as f64;
        }
        if self.params.blur_px > 0.0 {
            blur(&mut img, w, h, self.params.blur_px);
        }
        let noise = self.params.noise_rms;
        let data = img
            .iter()
            .map(|&g| {
                let n: f64 =
                    if noise > 0.0 { noise * self.rng.sample::<f64, _>(StandardNormal) } else { 0.0 };
                #[expect(
                    clippy::cast_possible_truncation,
                    clippy::cast_sign_loss,
                    reason = "clamped to 0–255"
                )]
                let b = libm::round((g + n).clamp(0.0, 255.0)) as u8;
                b
            })
            .collect();
        GreyImage { width_px: self.cam.width_px, height_px: self.cam.height_px, data }
    }

    /// The grey level of one sample ray.
    fn sample(
        &self,
        r: &[f64; 2],
        world_from_camera: &nalgebra::Matrix3<f64>,
        origin: &Vector3<f64>,
        ceiling_z: f64,
        candidates: &[usize],
    ) -> f64 {
        let ceiling = self.params.ceiling_grey;
        if r[0].is_nan() {
            return ceiling;
        }
        let ray = world_from_camera * Vector3::new(r[0], r[1], 1.0);
        if ray.z >= 0.0 {
            return ceiling;
        }
        let lambda = (ceiling_z - origin.z) / ray.z;
        if lambda <= 0.0 {
            return ceiling;
        }
        let p = origin + lambda * ray;
        for &t in candidates {
            let (mark, tag) = &self.tags[t];
            let cell_m = self.cam.mark_size_m / tag.black_cells as f64;
            let (a, b) = mark_coordinates(mark, &p);
            let half = 0.5 * tag.cells as f64;
            let (col, row) = (libm::floor(a / cell_m + half), libm::floor(b / cell_m + half));
            let n = tag.cells as f64;
            if (0.0..n).contains(&col) && (0.0..n).contains(&row) {
                #[expect(
                    clippy::cast_possible_truncation,
                    clippy::cast_sign_loss,
                    reason = "checked in 0..cells"
                )]
                let k = row as usize * tag.cells + col as usize;
                return f64::from(tag.grey[k]);
            }
        }
        ceiling
    }

    /// The tags that may be in view: those within the footprint of the image's border rays
    /// (plus a tag's half diagonal) of the point above the camera.
    fn candidates(&self, world_from_camera: &nalgebra::Matrix3<f64>, origin: &Vector3<f64>) -> Vec<usize> {
        let ceiling_z = -self.cam.ceiling_height_m;
        let s = self.params.supersample;
        let (w, h) = (self.cam.width_px as usize, self.cam.height_px as usize);
        let mut reach_m: f64 = 0.0;
        let step = 8;
        let border = (0..w)
            .step_by(step)
            .flat_map(|i| [(i, 0), (i, h - 1)])
            .chain((0..h).step_by(step).flat_map(|j| [(0, j), (w - 1, j)]));
        let mut unbounded = false;
        for (i, j) in border.chain([(w - 1, h - 1)]) {
            let r = self.rays[(j * w + i) * s * s];
            let ray = world_from_camera * Vector3::new(r[0], r[1], 1.0);
            if r[0].is_nan() || ray.z >= 0.0 {
                unbounded = true;
                continue;
            }
            let lambda = (ceiling_z - origin.z) / ray.z;
            reach_m = reach_m.max(lambda * ray.x.hypot(ray.y));
        }
        let above = origin.xy();
        self.tags
            .iter()
            .enumerate()
            .filter(|(_, (m, t))| {
                let half_diag_m = self.cam.mark_size_m * t.cells as f64 / t.black_cells as f64
                    * core::f64::consts::FRAC_1_SQRT_2;
                unbounded || (m.x_m - above.x).hypot(m.y_m - above.y) <= reach_m + half_diag_m
            })
            .map(|(k, _)| k)
            .collect()
    }
}

/// The renderer's noise stream (apart from the simulator's streams of the same seed).
const RENDER_STREAM: u64 = 101;

/// Separable Gaussian blur of standard deviation `sigma_px`, edges clamped.
fn blur(img: &mut [f64], w: usize, h: usize, sigma_px: f64) {
    #[expect(clippy::cast_possible_truncation, clippy::cast_sign_loss, reason = "small positive radius")]
    let radius = libm::ceil(3.0 * sigma_px) as usize;
    let kernel: Vec<f64> = (0..=2 * radius)
        .map(|k| {
            let x = k as f64 - radius as f64;
            libm::exp(-0.5 * x * x / (sigma_px * sigma_px))
        })
        .collect();
    let total: f64 = kernel.iter().sum();
    let mut tmp = vec![0.0; img.len()];
    // Index `i + k − radius`, clamped to the image.
    let clamp = |i: usize, k: usize, n: usize| (i + k).saturating_sub(radius).min(n - 1);
    for j in 0..h {
        for i in 0..w {
            let mut acc = 0.0;
            for (k, wk) in kernel.iter().enumerate() {
                let ii = clamp(i, k, w);
                acc += wk * img[j * w + ii];
            }
            tmp[j * w + i] = acc / total;
        }
    }
    for j in 0..h {
        for i in 0..w {
            let mut acc = 0.0;
            for (k, wk) in kernel.iter().enumerate() {
                let jj = clamp(j, k, h);
                acc += wk * tmp[jj * w + i];
            }
            img[j * w + i] = acc / total;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use locfuse_core::camera::mark_point;

    fn cam() -> PinholeCamera {
        PinholeCamera {
            width_px: 64,
            height_px: 48,
            focal_px: 40.0,
            cx_px: 31.5,
            cy_px: 23.5,
            k1: 0.0,
            k2: 0.0,
            position_m: Vector3::zeros(),
            mount: Euler::new(core::f64::consts::PI, 0.0, 0.0),
            ceiling_height_m: 2.0,
            mark_size_m: 0.8,
        }
    }

    /// A tag whose top-left data cell alone is white, to check orientation.
    fn marker_tag() -> TagImage {
        let mut grey = vec![0u8; 100];
        for r in 0..10 {
            for c in 0..10 {
                if r == 0 || r == 9 || c == 0 || c == 9 || (r, c) == (2, 2) {
                    grey[r * 10 + c] = 255;
                }
            }
        }
        TagImage { cells: 10, black_cells: 8, grey }
    }

    #[test]
    fn a_tag_is_drawn_where_the_camera_model_projects_it_upright() {
        let mark = Mark { id: 1, x_m: 0.0, y_m: 0.0, yaw_rad: 0.4 };
        let params = RenderParams { noise_rms: 0.0, supersample: 4, ..RenderParams::default() };
        let mut r = Renderer::new(cam(), vec![(mark, marker_tag())], params, 1);
        let att = Euler::new(0.0, 0.0, 0.4);
        let img = r.render(att, &Vector3::zeros());
        let at = |u: f64, v: f64| {
            #[expect(clippy::cast_possible_truncation, clippy::cast_sign_loss, reason = "test pixels")]
            let (i, j) = (libm::round(u) as usize, libm::round(v) as usize);
            img.data[j * 64 + i]
        };
        let world_from_body = rotation_from_euler(att);
        let px = |a: f64, b: f64| {
            cam()
                .pixel_of_world_point(&world_from_body, &Vector3::zeros(), &mark_point(&mark, a, b, 2.0))
                .unwrap()
        };
        // Cell size 0.1 m = 2 px here; the white data cell (row 2, col 2) lies at a = b = −0.25 m:
        // up and left in the image, as printed.
        let (u, v) = px(-0.25, -0.25);
        assert!(u < 31.5 && v < 23.5);
        assert_eq!(at(u, v), 255);
        // Its mirror images are black: the tag is neither flipped nor turned.
        for (a, b) in [(0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)] {
            let (u, v) = px(a, b);
            assert_eq!(at(u, v), 0, "{a} {b}");
        }
        // The margin is white, the ceiling beyond it grey.
        let (u, v) = px(0.45, 0.0);
        assert_eq!(at(u, v), 255);
        let (u, v) = px(0.0, 0.7);
        assert_eq!(at(u, v), 150);
    }

    #[test]
    fn the_same_seed_gives_the_same_frame() {
        let mark = Mark { id: 1, x_m: 0.1, y_m: 0.0, yaw_rad: 0.0 };
        let params = RenderParams { blur_px: 0.8, ..RenderParams::default() };
        let pose = (Euler::new(0.02, -0.03, 1.0), Vector3::new(0.0, 0.05, 0.0));
        let mut a = Renderer::new(cam(), vec![(mark, marker_tag())], params, 3);
        let mut b = Renderer::new(cam(), vec![(mark, marker_tag())], params, 3);
        let mut c = Renderer::new(cam(), vec![(mark, marker_tag())], params, 4);
        let (fa, fb, fc) = (a.render(pose.0, &pose.1), b.render(pose.0, &pose.1), c.render(pose.0, &pose.1));
        assert_eq!(fa, fb);
        assert_ne!(fa, fc);
    }
}
