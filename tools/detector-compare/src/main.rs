use kornia_apriltag::{AprilTagDecoder, DecodeTagsConfig, family::{TagFamily, TagFamilyKind}};
use kornia_image::{Image, ImageSize};
use locfuse_core::camera::{PinholeCamera, mark_point};
use locfuse_core::landmark::Mark;
use locfuse_core::pose::{Euler, rotation_from_euler};
use locfuse_sim::camera::{Renderer, RenderParams, TagImage};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use std::time::Instant;

fn tag(fam: &TagFamily, id: usize) -> TagImage {
    let code = fam.code_data[id] as u64;
    let mut grey = vec![255u8; 100];
    for r in 1..9 { for c in 1..9 { grey[r * 10 + c] = 0; } }
    for i in 0..fam.nbits {
        if code & (1u64 << (fam.nbits - 1 - i)) != 0 {
            let (x, y) = (fam.bit_x[i] as usize + 1, fam.bit_y[i] as usize + 1);
            grey[y * 10 + x] = 255;
        }
    }
    TagImage { cells: 10, black_cells: 8, grey }
}

fn wrap(a: f64) -> f64 { let mut a = a; while a > std::f64::consts::PI { a -= 2.0*std::f64::consts::PI } while a < -std::f64::consts::PI { a += 2.0*std::f64::consts::PI } a }

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let noise: f64 = args.get(1).map_or(0.0, |s| s.parse().unwrap());
    let n: usize = args.get(2).map_or(50, |s| s.parse().unwrap());
    let size: f64 = args.get(3).map_or(0.25, |s| s.parse().unwrap());
    let dec: usize = args.get(4).map_or(2, |s| s.parse().unwrap());
    let shift: f64 = args.get(5).map_or(0.5, |s| s.parse().unwrap());
    let cam = PinholeCamera { width_px: 640, height_px: 480, focal_px: 240.0 / (30f64.to_radians().tan()), cx_px: 319.5, cy_px: 239.5, k1: 0.0, k2: 0.0,
        position_m: Vector3::zeros(), mount: Euler::new(std::f64::consts::PI, 0.0, 0.0), ceiling_height_m: 2.0, mark_size_m: size };
    let fam = TagFamily::tag36_h11().unwrap();
    let mark = Mark { id: 7, x_m: 0.0, y_m: 0.0, yaw_rad: 0.3 };
    let mut rend = Renderer::new(cam, vec![(mark, tag(&fam, 7))], RenderParams { noise_rms: noise, ..Default::default() }, 1);
    let mut kc = DecodeTagsConfig::new(vec![TagFamilyKind::Tag36H11]).unwrap(); kc.downscale_factor = dec; let mut kd = AprilTagDecoder::new(kc, ImageSize { width: 640, height: 480 }).unwrap();
    let mut ad = apriltag::Detector::builder().add_family_bits(apriltag::Family::tag_36h11(), 1).build().unwrap(); ad.set_decimation(dec as f32); if let Ok(s) = std::env::var("SIGMA") { ad.set_sigma(s.parse().unwrap()); }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let (mut nk, mut na, mut nf) = (0, 0, 0);
    let (mut ek, mut ea, mut pk, mut pa) = (0.0, 0.0, 0.0, 0.0);
    let (mut tk, mut ta) = (0.0, 0.0);
    for k in 0..n {
        let att = if k == 0 { Euler::new(0.0, 0.0, 0.3) } else { Euler::new(rng.random_range(-0.15..0.15), rng.random_range(-0.15..0.15), rng.random_range(-3.1..3.1)) };
        let pos = if k == 0 { Vector3::zeros() } else { Vector3::new(rng.random_range(-0.6..0.6), rng.random_range(-0.6..0.6), 0.0) };
        let r = rotation_from_euler(att);
        let full = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)].iter().all(|(a, b)| {
            cam.pixel_of_world_point(&r, &pos, &mark_point(&mark, a * size / 2.0, b * size / 2.0, 2.0)).is_some_and(|(u, v)| cam.in_image(u, v))
        });
        if !full { continue; }
        nf += 1;
        let truth = cam.detection_of_mark(att, &pos, &mark).unwrap();
        let img = rend.render(att, &pos);
        let t0 = Instant::now();
        let kimg = Image::<u8, 1>::new(ImageSize { width: 640, height: 480 }, img.data.clone()).unwrap();
        kd.clear();
        let dets = kd.decode(&kimg).unwrap();
        tk += t0.elapsed().as_secs_f64();
        if let Some(d) = dets.iter().find(|d| d.id == 7) {
            nk += 1;
            let c = d.quad.homography_project(0.0, 0.0);
            let p1 = d.quad.homography_project(0.01, 0.0); let p0 = d.quad.homography_project(-0.01, 0.0);
            let psi = ((p1.y - p0.y) as f64).atan2((p1.x - p0.x) as f64);
            if k == 0 { println!("kornia: centre {:?} {:?} psi {} truth {:?} corners {:?}", c, d.center, psi, truth, d.quad.corners); }
            ek += (c.x as f64 - shift - truth.u_px).powi(2) + (c.y as f64 - shift - truth.v_px).powi(2);
            pk += wrap(psi - truth.psi_rad).powi(2);
        }
        let t0 = Instant::now();
        let mut aimg = apriltag::Image::zeros_with_alignment(640, 480, 96).unwrap();
        let stride = aimg.stride();
        { let s = aimg.as_slice_mut(); for j in 0..480 { s[j*stride..j*stride+640].copy_from_slice(&img.data[j*640..(j+1)*640]); } }
        let dets = ad.detect(&aimg);
        ta += t0.elapsed().as_secs_f64();
        if let Some(d) = dets.iter().find(|d| d.id() == 7) {
            na += 1;
            let c = d.center(); let q = d.corners();
            if k == 0 { println!("apriltag: centre {:?} corners {:?}", c, q); }
            // psi from corners: mid(q1,q2) - mid(q0,q3)
            let psi = ((q[1][1] + q[2][1]) - (q[0][1] + q[3][1])).atan2((q[1][0] + q[2][0]) - (q[0][0] + q[3][0]));
            if k == 0 { println!("apriltag psi {psi}"); }
            ea += (c[0] - shift - truth.u_px).powi(2) + (c[1] - shift - truth.v_px).powi(2);
            pa += wrap(psi - truth.psi_rad).powi(2);
        }
    }
    let f = nf as f64;
    println!("frames fully in view {nf}; kornia {nk} ({:.1}%) centre rms {:.3} px angle rms {:.3} deg {:.2} ms/frame", 100.0*nk as f64/f, (ek/nk as f64).sqrt(), (pk/nk as f64).sqrt().to_degrees(), 1e3*tk/f);
    println!("apriltag {na} ({:.1}%) centre rms {:.3} px angle rms {:.3} deg {:.2} ms/frame", 100.0*na as f64/f, (ea/na as f64).sqrt(), (pa/na as f64).sqrt().to_degrees(), 1e3*ta/f);
}
