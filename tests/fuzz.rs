//! Mutation fuzzing on stable Rust of every parser a file or a pipe reaches:
//! seed inputs are mutated (bit flips, boundary bytes, numbers replaced by
//! extreme ones, slices duplicated, removed or cut) and fed to the library's
//! parsers. No mutant may panic, allocate more than 4× its size plus 256 MiB,
//! or (long run only) take more than 5 s.
//!
//! `cargo test --test fuzz` runs a few hundred mutants per parser. The long
//! run takes a count per parser and a seed from the environment:
//!
//! ```sh
//! FREIGHTSENSE_FUZZ_MUTANTS=100000 FREIGHTSENSE_FUZZ_SEED=2 cargo test --locked --test fuzz no_mutant -- --nocapture
//! FREIGHTSENSE_FUZZ_PIPE_MUTANTS=3000 cargo test --locked --test fuzz the_binarys
//! ```
//!
//! A mutant that fails is left in `target/fuzz-failures/` (the last one run
//! is always `target/fuzz-failures/current.bin`, so an abort leaves it too).

mod common;

use freightsense::io::mcap::{Crcs, Recording, Window};
use freightsense::io::messages::{Codec, Content, Format};
use rand::{Rng, RngExt, SeedableRng};
use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// Counts the bytes allocated and refuses any allocation past the current
/// mutant's budget (which then fails as an allocation error: the process
/// aborts, leaving `current.bin`).
struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
static BUDGET: AtomicUsize = AtomicUsize::new(usize::MAX);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let live = LIVE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
        if live > BUDGET.load(Ordering::Relaxed) {
            LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
            return std::ptr::null_mut();
        }
        PEAK.fetch_max(live, Ordering::Relaxed);
        // SAFETY: forwarded as received.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        // SAFETY: forwarded as received.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// Feeds one mutant to a parser (the bytes, and a scratch folder for parsers that read files).
type Feed = Box<dyn Fn(&[u8], &Path)>;

/// One parser under test: a name, its seed inputs, and how to feed it bytes.
struct Target {
    name: &'static str,
    seeds: Vec<Vec<u8>>,
    run: Feed,
}

/// Numbers a text mutation puts in place of a number.
const EXTREMES: &[&str] = &[
    "0",
    "-1",
    "1000000000000",
    "4294967296",
    "18446744073709551616",
    "-9223372036854775809",
    "1e308",
    "-1e308",
    "NaN",
    "inf",
    "0.0000001",
    "65535",
    "2147483648",
];

/// One mutant of `seed`: one to four edits.
fn mutate(seed: &[u8], rng: &mut impl Rng) -> Vec<u8> {
    let mut b = seed.to_vec();
    for _ in 0..rng.random_range(1..=4) {
        if b.is_empty() {
            b.push(rng.random());
            continue;
        }
        let at = rng.random_range(0..b.len());
        match rng.random_range(0..9) {
            0 => b[at] ^= 1 << rng.random_range(0..8),
            1 => b[at] = [0x00, 0xFF, 0x7F, 0x80, 0x01, 0xFE][rng.random_range(0..6)],
            2 => {
                // A little-endian u32/u64 field at a random place set to a boundary value.
                let v: u64 = [0, 1, u32::MAX as u64, u64::MAX, 1 << 40, 0x7FFF_FFFF][rng.random_range(0..6)];
                let n = if rng.random() { 4 } else { 8 };
                for (k, byte) in v.to_le_bytes()[..n].iter().enumerate() {
                    if let Some(x) = b.get_mut(at + k) {
                        *x = *byte;
                    }
                }
            }
            3 => {
                // A number in text replaced by an extreme one.
                let start = (at..b.len()).find(|&k| b[k].is_ascii_digit());
                if let Some(s) = start {
                    let end = (s..b.len()).find(|&k| !(b[k].is_ascii_digit() || b[k] == b'.')).unwrap_or(b.len());
                    let with = EXTREMES[rng.random_range(0..EXTREMES.len())].as_bytes();
                    b.splice(s..end, with.iter().copied());
                }
            }
            4 => b.truncate(at),
            5 => {
                let end = (at + rng.random_range(1..64)).min(b.len());
                b.drain(at..end);
            }
            6 => {
                // A slice duplicated in place.
                let end = (at + rng.random_range(1..256)).min(b.len());
                let copy = b[at..end].to_vec();
                b.splice(at..at, copy);
            }
            7 => {
                // A slice from elsewhere in the seed written over this place.
                let from = rng.random_range(0..seed.len().max(1));
                let n = rng.random_range(1..32).min(seed.len() - from.min(seed.len()));
                for k in 0..n {
                    if let Some(x) = b.get_mut(at + k) {
                        *x = seed[from + k];
                    }
                }
            }
            _ => b.insert(at, rng.random()),
        }
    }
    b
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A small depth/colour/intrinsics/points recording in `dialect`.
fn recording(dir: &Path, dialect: freightsense::io::mcap_write::Dialect) -> Vec<u8> {
    use freightsense::io::mcap_write::{ChunkCompression, McapWriter, WriterOptions};
    let p = dir.join("seed.mcap");
    let options = WriterOptions { compression: ChunkCompression::Zstd, dialect, chunk_bytes: 4096 };
    let mut w = McapWriter::create_with(&p, &options).unwrap();
    let cam = freightsense::camera::CameraModel::pinhole(16, 12, 12.0, 12.0, 7.5, 5.5);
    let depth = freightsense::depth::DepthImage {
        width: 16,
        height: 12,
        data: (0..192).map(|k| 800 + k as u16).collect(),
        scale: 0.001,
    };
    let rgb = image::RgbImage::from_fn(16, 12, |x, y| image::Rgb([x as u8 * 9, y as u8 * 9, 77]));
    for t in [10u64, 20] {
        w.camera_info("/c/info", t, "cam", &cam).unwrap();
        w.depth("/c/depth", t, "cam", &depth).unwrap();
        w.colour("/c/rgb", t, "cam", &rgb).unwrap();
        w.points("/c/points", t, "cam", &[[0.1, 0.2, 1.0], [0.3, -0.2, 1.2]]).unwrap();
    }
    w.finish().unwrap();
    std::fs::read(&p).unwrap()
}

/// Every message of every channel of a recording, decoded by its format.
fn read_recording(path: &Path) {
    let _ = freightsense::io::mcap::recording_info(path, Crcs::Verify);
    let _ = freightsense::io::mcap::recording_info(path, Crcs::Skip);
    for crcs in [Crcs::Verify, Crcs::Skip] {
        let Ok(rec) = Recording::open_with(path, crcs) else { return };
        let channels = rec.channels().to_vec();
        for c in &channels {
            let Ok(format) = c.format() else { continue };
            let Ok(messages) = rec.messages(c, &Window::default()) else { continue };
            for m in messages.take(16).flatten() {
                if let Ok(bytes) = m.data.as_deref() {
                    decode_all(format, bytes);
                }
            }
        }
        let _ = rec.camera_info(None);
    }
}

/// Each decoder that could be handed a message of this format.
fn decode_all(format: Format, bytes: &[u8]) {
    use freightsense::io::messages::{decode_camera_info, decode_colour, decode_depth, decode_points, image_header};
    let _ = decode_colour(format, bytes);
    let _ = decode_depth(format, bytes, 0.001);
    let _ = decode_camera_info(format, bytes);
    let _ = decode_points(format, bytes);
    let _ = image_header(format, bytes);
}

/// The messages of a seed recording, as (format, bytes).
fn messages_of(recording: &[u8], dir: &Path) -> Vec<(Format, Vec<u8>)> {
    let p = dir.join("messages.mcap");
    std::fs::write(&p, recording).unwrap();
    let rec = Recording::open(&p).unwrap();
    let mut out = Vec::new();
    for c in rec.channels().to_vec() {
        let format = c.format().unwrap();
        for m in rec.messages(&c, &Window::default()).unwrap() {
            out.push((format, m.unwrap().data.unwrap()));
        }
    }
    out
}

/// Hand-encoded protobuf fields (foxglove's `.proto` field numbers).
fn pb_fixed32(tag: u8, v: u32) -> Vec<u8> {
    let mut b = vec![(tag << 3) | 5];
    b.extend(v.to_le_bytes());
    b
}

fn pb_bytes(tag: u8, v: &[u8]) -> Vec<u8> {
    let mut b = vec![(tag << 3) | 2];
    let mut n = v.len();
    while n >= 0x80 {
        b.push((n as u8) | 0x80);
        n >>= 7;
    }
    b.push(n as u8);
    b.extend(v);
    b
}

fn ply(format: &str, points: usize) -> Vec<u8> {
    let mut b = format!(
        "ply\nformat {format} 1.0\ncomment fuzz seed\nelement vertex {points}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    .into_bytes();
    for k in 0..points {
        let p = [k as f32 * 0.01, -(k as f32) * 0.02, 1.0 + k as f32 * 0.001];
        match format {
            "ascii" => b.extend(format!("{} {} {} {} {} {}\n", p[0], p[1], p[2], k % 255, 7, 200).into_bytes()),
            "binary_little_endian" => {
                p.iter().for_each(|c| b.extend(c.to_le_bytes()));
                b.extend([k as u8, 7, 200]);
            }
            _ => {
                p.iter().for_each(|c| b.extend(c.to_be_bytes()));
                b.extend([k as u8, 7, 200]);
            }
        }
    }
    b
}

fn encoded(img: image::DynamicImage, format: image::ImageFormat) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, format).unwrap();
    out.into_inner()
}

fn file(dir: &Path, name: &str) -> PathBuf {
    dir.join(name)
}

fn targets(dir: &Path) -> Vec<Target> {
    use freightsense::io::mcap_write::Dialect;
    let read = |p: &str| std::fs::read(common::data(p)).unwrap();
    let keep_all = |p: &[f32; 3]| Some(*p);
    let ros = recording(dir, Dialect::Ros2);
    let fox = recording(dir, Dialect::FoxgloveJson);
    let ros_messages: Vec<Vec<u8>> = messages_of(&ros, dir).into_iter().map(|m| m.1).collect();
    let fox_messages: Vec<Vec<u8>> = messages_of(&fox, dir).into_iter().map(|m| m.1).collect();
    let rgb = image::DynamicImage::ImageRgb8(image::RgbImage::from_fn(24, 16, |x, y| {
        image::Rgb([x as u8 * 10, y as u8 * 15, 99])
    }));
    let depth = image::DynamicImage::ImageLuma16(image::ImageBuffer::from_fn(24, 16, |x, y| {
        image::Luma([1000 + (x * y) as u16])
    }));
    let pixels: Vec<u8> = (0..8u16).flat_map(|v| (900 + v).to_le_bytes()).collect();
    let field = |name: &[u8], offset| [pb_bytes(1, name), pb_fixed32(2, offset), vec![3 << 3, 7]].concat();
    let cloud_data: Vec<u8> =
        [[0.5f32, -1.0, 2.0], [0.1, 0.2, 0.3]].iter().flatten().flat_map(|c| c.to_le_bytes()).collect();
    let k: Vec<u8> =
        [600.0f64, 0.0, 320.0, 0.0, 601.0, 240.0, 0.0, 0.0, 1.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    let d: Vec<u8> = [0.1f64, 0.0, 0.0, 0.0, 0.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    let protobuf = vec![
        [
            pb_fixed32(2, 4),
            pb_fixed32(3, 2),
            pb_bytes(4, b"mono16"),
            pb_fixed32(5, 8),
            pb_bytes(6, &pixels),
            pb_bytes(7, b"cam"),
        ]
        .concat(),
        [
            pb_bytes(2, b"cam"),
            pb_fixed32(4, 12),
            pb_bytes(5, &field(b"x", 0)),
            pb_bytes(5, &field(b"y", 4)),
            pb_bytes(5, &field(b"z", 8)),
            pb_bytes(6, &cloud_data),
        ]
        .concat(),
        [pb_fixed32(2, 640), pb_fixed32(3, 480), pb_bytes(4, b"plumb_bob"), pb_bytes(5, &d), pb_bytes(6, &k)].concat(),
        [pb_bytes(2, b"cam"), pb_bytes(3, b"png"), pb_bytes(4, &encoded(depth.clone(), image::ImageFormat::Png))]
            .concat(),
    ];
    let detections = br#"{"schema":"freightsense.detections.v1","detections":[{"class":"basket","score":0.9,"bbox_px":[10,20,200,180]},{"class":"orange","score":0.5,"bbox_px":[300,40,340,80]}]}"#.to_vec();
    let jsonl = br#"{"schema":"freightsense.cloud-obb.v1","pose_frame":"platform","center_m":[0.1,0.2,0.1],"yaw_deg":12.5,"size_m":[0.3,0.2,0.1],"frame":"0"}
{"schema":"freightsense.fuse.v1","pose_frame":"platform","center_m":[0,0,0.2],"yaw_deg":-3,"size_m":[0.4,0.3,0.2]}
{"schema":"freightsense.plan-wheels.v1","wheels":[{"id":80,"module":8,"speed_rpm":12.5,"duration_s":1.2}]}
"#
    .to_vec();
    let tum: Vec<u8> = std::fs::read_to_string(common::data("real/vo/freiburg1_xyz-groundtruth.txt"))
        .unwrap()
        .lines()
        .take(40)
        .collect::<Vec<_>>()
        .join("\n")
        .into_bytes();
    let yaml = b"image_width: 640\nimage_height: 480\ncamera_name: d455\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [500, 0, 319.5, 0, 500, 239.5, 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0.1, -0.05, 0, 0, 0]\n".to_vec();
    let carts =
        br#"{"carts": [{"id": 3, "family": "tag36h11", "name": "cart A", "dx_m": 0.0, "dy_m": 0.2, "dz_m": 0.5}]}"#
            .to_vec();
    let classes = vec!["basket".to_string(), "full_basket".to_string(), "orange".to_string()];
    vec![
        Target {
            name: "ply (ascii, binary LE/BE) through the cloud-obb reader",
            seeds: vec![ply("ascii", 12), ply("binary_little_endian", 12), ply("binary_big_endian", 12)],
            run: Box::new(move |b, dir| {
                let p = file(dir, "m.ply");
                std::fs::write(&p, b).unwrap();
                let _ = freightsense::io::ply::read_ply_filtered(&p, &keep_all);
                let _ = freightsense::io::ply::read_ply(&p);
                let _ = freightsense::io::ply::parse_ply(&mut std::io::Cursor::new(b));
            }),
        },
        Target {
            name: "png/jpeg colour and depth",
            seeds: vec![
                encoded(rgb.clone(), image::ImageFormat::Png),
                encoded(rgb.clone(), image::ImageFormat::Jpeg),
                encoded(depth, image::ImageFormat::Png),
            ],
            run: Box::new(move |b, dir| {
                let p = file(dir, "m.img");
                std::fs::write(&p, b).unwrap();
                let _ = freightsense::io::image::load_rgb(&p);
                let _ = freightsense::io::image::load_gray(&p);
                let _ = freightsense::io::image::load_depth(&p, 0.001);
            }),
        },
        Target {
            name: "rig.json and CameraInfo YAML",
            seeds: vec![
                read("synth/boxes_0007.rig.json"),
                read("real/box_floor/rig.json"),
                read("synth/tags_9005.rig.json"),
                yaml,
            ],
            run: Box::new(|b, _| {
                let _ = freightsense::io::rig::Rig::from_json(&text(b));
                let _ = freightsense::io::rig::camera_info_from_yaml(&text(b));
            }),
        },
        Target {
            name: "platform, tag map, tag sizes, carts JSON",
            seeds: vec![read("platform/paper.json"), read("synth/tags_9005.tagmap.json"), carts],
            run: Box::new(|b, _| {
                let t = text(b);
                let _ = freightsense::plan_wheels::Platform::from_json(&t);
                let _ = freightsense::tag_pose::map::TagMap::from_json(&t);
                let _ = freightsense::tag_pose::map::sizes_from_json(&t);
                let _ = freightsense::tag_pose::map::carts_from_json(&t);
            }),
        },
        Target {
            name: "detections JSON and YOLO text",
            seeds: vec![detections, b"0 0.5 0.5 0.2 0.1\n2 0.25 0.75 0.05 0.05 0.9\n".to_vec()],
            run: Box::new(move |b, _| {
                let _ = freightsense::io::detections::parse_detections(&text(b), Path::new("d"), 1280, 720, &classes);
            }),
        },
        Target {
            name: "TUM trajectories",
            seeds: vec![tum],
            run: Box::new(|b, _| {
                let _ = freightsense::vo_odometry::trajectory::read_tum(&text(b), Path::new("t"));
            }),
        },
        Target {
            name: "upstream JSON Lines",
            seeds: vec![jsonl],
            run: Box::new(|b, dir| {
                let p = file(dir, "m.jsonl");
                std::fs::write(&p, b).unwrap();
                if let Ok(values) = freightsense::io::json::read_values(&p) {
                    for v in &values {
                        let _ = freightsense::io::detections::from_json(v, &p);
                    }
                }
            }),
        },
        Target {
            name: "MCAP files (ROS 2 CDR and Foxglove JSON), every message decoded",
            seeds: vec![ros, fox],
            run: Box::new(|b, dir| {
                let p = file(dir, "m.mcap");
                std::fs::write(&p, b).unwrap();
                read_recording(&p);
            }),
        },
        Target {
            name: "ROS 2 CDR messages",
            seeds: ros_messages,
            run: Box::new(|b, _| {
                for content in [Content::Image, Content::CompressedImage, Content::CameraInfo, Content::PointCloud] {
                    decode_all(Format { content, codec: Codec::Cdr }, b);
                }
            }),
        },
        Target {
            name: "Foxglove JSON messages",
            seeds: fox_messages,
            run: Box::new(|b, _| {
                for content in [Content::Image, Content::CompressedImage, Content::CameraInfo, Content::PointCloud] {
                    decode_all(Format { content, codec: Codec::Json }, b);
                }
            }),
        },
        Target {
            name: "Foxglove protobuf messages",
            seeds: protobuf,
            run: Box::new(|b, _| {
                for content in [Content::Image, Content::CompressedImage, Content::CameraInfo, Content::PointCloud] {
                    decode_all(Format { content, codec: Codec::Protobuf }, b);
                }
            }),
        },
    ]
}

/// What one target's run found.
#[derive(Default)]
struct Tally {
    mutants: usize,
    panics: Vec<PathBuf>,
    slowest: Duration,
    most_bytes: usize,
}

#[test]
fn no_mutant_of_any_input_panics_or_allocates_without_bound() {
    let n: usize = std::env::var("FREIGHTSENSE_FUZZ_MUTANTS").ok().and_then(|s| s.parse().ok()).unwrap_or(300);
    let seed: u64 = std::env::var("FREIGHTSENSE_FUZZ_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(0);
    let long = n > 300;
    let work = tempfile::tempdir().unwrap();
    let failures = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/fuzz-failures");
    std::fs::create_dir_all(&failures).unwrap();
    let current = failures.join("current.bin");
    // A mutant's panic is counted, not printed.
    std::panic::set_hook(Box::new(|_| {}));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut report = Vec::new();
    let started = Instant::now();
    for target in targets(work.path()) {
        let mut tally = Tally::default();
        for k in 0..n {
            let s = &target.seeds[k % target.seeds.len()];
            let m = mutate(s, &mut rng);
            std::fs::write(&current, &m).unwrap();
            let before = LIVE.load(Ordering::Relaxed);
            PEAK.store(before, Ordering::Relaxed);
            BUDGET.store(before + 4 * m.len() + (256 << 20), Ordering::Relaxed);
            let t0 = Instant::now();
            let ok = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| (target.run)(&m, work.path()))).is_ok();
            let took = t0.elapsed();
            BUDGET.store(usize::MAX, Ordering::Relaxed);
            tally.mutants += 1;
            tally.slowest = tally.slowest.max(took);
            tally.most_bytes = tally.most_bytes.max(PEAK.load(Ordering::Relaxed).saturating_sub(before));
            if !ok {
                let p = failures.join(format!("{}-{k}.bin", target.name.split_whitespace().next().unwrap_or("x")));
                std::fs::write(&p, &m).unwrap();
                tally.panics.push(p);
            }
            if long {
                assert!(
                    took < Duration::from_secs(5),
                    "{}: mutant {k} took {took:?} (left in {})",
                    target.name,
                    current.display()
                );
            }
        }
        report.push((target.name, tally));
    }
    let _ = std::panic::take_hook();
    let mut total = 0;
    for (name, t) in &report {
        total += t.mutants;
        println!(
            "{name}: {} mutants, {} panics, slowest {:.1} ms, most allocated {:.1} MiB",
            t.mutants,
            t.panics.len(),
            t.slowest.as_secs_f64() * 1e3,
            t.most_bytes as f64 / (1 << 20) as f64
        );
    }
    println!("{total} mutants in {:.1} s (seed {seed})", started.elapsed().as_secs_f64());
    let panicked: Vec<String> =
        report.iter().flat_map(|(name, t)| t.panics.iter().map(move |p| format!("{name}: {}", p.display()))).collect();
    assert!(panicked.is_empty(), "mutants that panicked:\n{}", panicked.join("\n"));
}

/// The JSON Lines consumers that live in the binary (plan poses, `send`'s
/// frames, `fuse`'s and `hough-angle`'s upstream results), fed mutants
/// through a pipe: every run ends in exit 0, 1 or 2, never a panic.
#[test]
fn the_binarys_json_lines_consumers_take_any_mutant() {
    let n: usize = std::env::var("FREIGHTSENSE_FUZZ_PIPE_MUTANTS").ok().and_then(|s| s.parse().ok()).unwrap_or(60);
    let seed = br#"{"schema":"freightsense.cloud-obb.v1","pose_frame":"platform","center_m":[0.1,0.2,0.1],"yaw_deg":12.5,"size_m":[0.3,0.2,0.1],"boxes":[{"center_m":[0.1,0.2,0.1],"yaw_deg":12.5,"size_m":[0.3,0.2,0.1]}],"camera_to_platform":[[1,0,0,0],[0,-1,0,0],[0,0,-1,1],[0,0,0,1]],"frame":"5","timestamp_ns":5}
{"schema":"freightsense.plan-wheels.v1","wheels":[{"id":80,"module":8,"speed_rpm":12.5,"duration_s":1.2},{"id":81,"module":8,"speed_rpm":-3,"duration_s":0}]}
{"schema":"freightsense.hough-angle.v1","images":[{"box":0,"yaw_deg":12.4,"sides":[]}]}
"#;
    let platform = common::arg("platform/paper.json");
    let (rgb, rig) = (common::arg("synth/boxes_0007.rgb.png"), common::arg("synth/boxes_0007.rig.json"));
    let runs: [&[&str]; 4] = [
        &["send", "--dry-run", "-"],
        &["plan-wheels", "--platform", &platform, "--poses", "-", "--target-yaw-deg", "0"],
        &["fuse", "--obb", "-", "--hough", "-"],
        &["hough-angle", "--rgb", &rgb, "--rig", &rig, "--roi-from", "-"],
    ];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for k in 0..n {
        let m = mutate(seed, &mut rng);
        for args in runs {
            let r = common::run(args, Some(&m));
            assert!(
                matches!(r.code, 0..=2) && !r.stderr.contains("panicked"),
                "{args:?} on mutant {k} ({}): exit {}: {}",
                String::from_utf8_lossy(&m),
                r.code,
                r.stderr
            );
        }
    }
}
