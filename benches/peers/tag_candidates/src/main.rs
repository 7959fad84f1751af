//! Candidate AprilTag detectors on the same images: the real photos with the
//! reference library's detections (parity), and generated scenes with truth
//! (recall, false positives, corner error, time per image, one thread).

use kornia_apriltag::{AprilTagDecoder, DecodeTagsConfig, family::TagFamilyKind};
use kornia_image::{Image, ImageSize};
use serde_json::Value;
use std::path::Path;
use std::time::Instant;

type Quad = [[f64; 2]; 4];
type Found = Vec<(String, u32, Quad)>;

/// Largest corner distance under the best of the eight corner orderings
/// (kornia starts at another corner and winds the other way).
fn quad_err(a: &Quad, b: &Quad) -> f64 {
    let mut best = f64::MAX;
    for s in 0..4 {
        for dir in [1i32, -1] {
            let m = (0..4)
                .map(|i| {
                    let j = (s as i32 + dir * i as i32).rem_euclid(4) as usize;
                    (a[i][0] - b[j][0]).hypot(a[i][1] - b[j][1])
                })
                .fold(0.0, f64::max);
            best = best.min(m);
        }
    }
    best
}

fn bt601(img: &image::RgbImage) -> Vec<u8> {
    img.as_raw()
        .chunks_exact(3)
        .map(|p| ((p[0] as u32 * 4899 + p[1] as u32 * 9617 + p[2] as u32 * 1868 + 8192) >> 14) as u8)
        .collect()
}

trait Candidate {
    fn name(&self) -> &'static str;
    /// Detections with corners in the reference library's convention (pixel centres at i + 0.5).
    fn detect(&mut self, gray: &[u8], w: usize, h: usize) -> Found;
}

#[cfg(feature = "c32")]
struct C32 {
    det: apriltag::Detector,
    family: String,
}

#[cfg(feature = "c32")]
impl C32 {
    fn new(family: &str) -> Self {
        let f: apriltag::Family = family.parse().unwrap();
        let mut det = apriltag::DetectorBuilder::new().add_family_bits(f, 2).build().unwrap();
        det.set_decimation(1.0);
        det.set_sigma(0.0);
        det.set_refine_edges(true);
        det.set_shapening(0.25);
        det.set_thread_number(1);
        C32 { det, family: family.into() }
    }
}

#[cfg(feature = "c32")]
impl Candidate for C32 {
    fn name(&self) -> &'static str {
        "apriltag 0.4 (C 3.2.0)"
    }
    fn detect(&mut self, gray: &[u8], w: usize, h: usize) -> Found {
        let mut im = apriltag::Image::zeros_with_stride(w, h, w).unwrap();
        im.as_slice_mut().copy_from_slice(gray);
        self.det.detect(&im).iter().map(|d| (self.family.clone(), d.id() as u32, d.corners())).collect()
    }
}

#[cfg(feature = "c345")]
struct C345 {
    td: *mut apriltag_sys::apriltag_detector_t,
    family: String,
}

#[cfg(feature = "c345")]
impl C345 {
    fn new(family: &str) -> Self {
        unsafe {
            let td = apriltag_sys::apriltag_detector_create();
            let fam = match family {
                "tag36h11" => apriltag_sys::tag36h11_create(),
                "tagStandard41h12" => apriltag_sys::tagStandard41h12_create(),
                other => panic!("family {other} not wired here"),
            };
            apriltag_sys::apriltag_detector_add_family_bits(td, fam, 2);
            (*td).quad_decimate = 1.0;
            (*td).quad_sigma = 0.0;
            (*td).refine_edges = true;
            (*td).decode_sharpening = 0.25;
            (*td).nthreads = 1;
            C345 { td, family: family.into() }
        }
    }
}

#[cfg(feature = "c345")]
impl Candidate for C345 {
    fn name(&self) -> &'static str {
        "apriltag-sys 0.4 (C 3.4.5)"
    }
    fn detect(&mut self, gray: &[u8], w: usize, h: usize) -> Found {
        unsafe {
            let mut im = apriltag_sys::image_u8 {
                width: w as i32,
                height: h as i32,
                stride: w as i32,
                buf: gray.as_ptr() as *mut u8,
            };
            let za = apriltag_sys::apriltag_detector_detect(self.td, &mut im);
            let items = (*za).data as *const *mut apriltag_sys::apriltag_detection_t;
            let out = (0..(*za).size as usize)
                .map(|i| {
                    let d = &**items.add(i);
                    (self.family.clone(), d.id as u32, d.p)
                })
                .collect();
            apriltag_sys::apriltag_detections_destroy(za);
            out
        }
    }
}

struct Kornia {
    family: String,
    kind: TagFamilyKind,
}

impl Candidate for Kornia {
    fn name(&self) -> &'static str {
        "kornia-apriltag 0.2"
    }
    fn detect(&mut self, gray: &[u8], w: usize, h: usize) -> Found {
        let mut cfg = DecodeTagsConfig::new(vec![self.kind.clone()]).unwrap();
        // Full resolution and the classic threshold, as the C library is run.
        cfg.downscale_factor = 1;
        cfg.threshold_split = 0.5;
        let size = ImageSize { width: w, height: h };
        let mut dec = AprilTagDecoder::new(cfg, size).unwrap();
        let img = Image::<u8, 1>::from_size_slice(size, gray).unwrap();
        dec.decode(&img)
            .unwrap()
            .iter()
            .map(|d| {
                let q = &d.quad.corners;
                // kornia's pixel centres are at integers; the reference's at i + 0.5.
                let c = |i: usize| [q[i].x as f64 + 0.5, q[i].y as f64 + 0.5];
                (self.family.clone(), d.id as u32, [c(0), c(1), c(2), c(3)])
            })
            .collect()
    }
}

fn candidates(family: &str) -> Vec<Box<dyn Candidate>> {
    let kind = match family {
        "tag36h11" => TagFamilyKind::Tag36H11,
        "tagStandard41h12" => TagFamilyKind::TagStandard41H12,
        other => panic!("family {other} not wired here"),
    };
    let mut v: Vec<Box<dyn Candidate>> = Vec::new();
    #[cfg(feature = "c32")]
    v.push(Box::new(C32::new(family)));
    #[cfg(feature = "c345")]
    v.push(Box::new(C345::new(family)));
    v.push(Box::new(Kornia { family: family.into(), kind }));
    v
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../testdata/apriltag");
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("reference_detections.json")).unwrap()).unwrap();
    println!("## Real photos against the reference library (tag36h11, 64 tags)\n");
    println!("| candidate | tags matched | missed | extra | worst corner |");
    println!("|---|---|---|---|---|");
    let names: Vec<&'static str> = candidates("tag36h11").iter().map(|c| c.name()).collect();
    for k in 0..names.len() {
        let (mut matched, mut missed, mut extra, mut worst) = (0, 0, 0, 0.0f64);
        for (name, v) in r["images"].as_object().unwrap() {
            let img = image::open(root.join(name)).unwrap().to_rgb8();
            let (w, h) = (img.width() as usize, img.height() as usize);
            let found = candidates("tag36h11").remove(k).detect(&bt601(&img), w, h);
            let mut used = vec![false; found.len()];
            for t in v["tags"].as_array().unwrap() {
                let c: Quad = serde_json::from_value(t["corners_px"].clone()).unwrap();
                let id = t["id"].as_u64().unwrap() as u32;
                let best = found
                    .iter()
                    .enumerate()
                    .filter(|(_, d)| d.1 == id)
                    .map(|(i, d)| (i, quad_err(&c, &d.2)))
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                match best {
                    Some((i, e)) if e < 3.0 => {
                        used[i] = true;
                        matched += 1;
                        worst = worst.max(e);
                    }
                    _ => missed += 1,
                }
            }
            extra += used.iter().filter(|u| !**u).count();
        }
        println!("| {} | {matched} | {missed} | {extra} | {worst:.3} px |", names[k]);
    }
    let Some(dir) = std::env::args().nth(1) else { return };
    let mut scenes: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.to_string_lossy().ends_with(".truth.json"))
        .collect();
    scenes.sort();
    println!("\n## Generated scenes ({} scenes in {dir}, no hard case; one thread, full resolution)\n", scenes.len());
    println!("| candidate | tags | recall | false positives | corner error p95 | time per image (both families) |");
    println!("|---|---|---|---|---|---|");
    for k in 0..names.len() {
        let (mut tags, mut found_n, mut fp, mut errs, mut ms) = (0, 0, 0, Vec::new(), Vec::new());
        for t in &scenes {
            let truth: Value = serde_json::from_str(&std::fs::read_to_string(t).unwrap()).unwrap();
            if !truth["hard"].is_null() {
                continue;
            }
            let img = image::open(t.to_string_lossy().replace(".truth.json", ".rgb.png")).unwrap().to_rgb8();
            let (w, h) = (img.width() as usize, img.height() as usize);
            let gray = bt601(&img);
            let mut found = Found::new();
            let mut t_ms = 0.0;
            for family in ["tagStandard41h12", "tag36h11"] {
                let mut c = candidates(family).remove(k);
                let t0 = Instant::now();
                found.extend(c.detect(&gray, w, h));
                t_ms += t0.elapsed().as_secs_f64() * 1e3;
            }
            ms.push(t_ms);
            let mut used = vec![false; found.len()];
            for tag in truth["tags"].as_array().unwrap() {
                tags += 1;
                let c: Vec<[f64; 2]> = serde_json::from_value(tag["corners_px"].clone()).unwrap();
                let c: Quad = [0, 1, 2, 3].map(|i| [c[i][0] + 0.5, c[i][1] + 0.5]);
                let id = tag["id"].as_u64().unwrap() as u32;
                let fam = tag["family"].as_str().unwrap();
                if let Some((i, e)) = found
                    .iter()
                    .enumerate()
                    .filter(|(_, d)| d.1 == id && d.0 == fam)
                    .map(|(i, d)| (i, quad_err(&c, &d.2)))
                    .filter(|x| x.1 < 5.0)
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                {
                    used[i] = true;
                    found_n += 1;
                    errs.push(e);
                }
            }
            fp += used.iter().filter(|u| !**u).count();
        }
        errs.sort_by(f64::total_cmp);
        ms.sort_by(f64::total_cmp);
        let p95 = errs.get(((errs.len() as f64) * 0.95) as usize).or(errs.last()).copied().unwrap_or(f64::NAN);
        println!(
            "| {} | {tags} | {:.1} % | {fp} | {p95:.3} px | {:.1} ms (median) |",
            names[k],
            100.0 * found_n as f64 / tags.max(1) as f64,
            ms[ms.len() / 2]
        );
    }
}
