//! Frame folders (`--frames DIR`) as the contract defines them: images named
//! by their timestamps in nanoseconds, or listed in an index file
//! (`timestamp_s filename` per line, TUM style), which is authoritative.

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// One frame of a folder.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameFile {
    /// The image.
    pub path: PathBuf,
    /// The file name without extension (how other per-frame files are matched).
    pub name: String,
    /// Its time, when the name or the index gives one.
    pub timestamp_ns: Option<u64>,
}

/// The frames of `dir`, in time order, from `index` (for example
/// `frames.txt`) when it exists, else the `.png`/`.jpg` files whose names are
/// all digits.
pub fn list_frames(dir: &Path, index: &str) -> Result<Vec<FrameFile>> {
    let index_path = dir.join(index);
    let mut frames = Vec::new();
    if index_path.is_file() {
        let text = std::fs::read_to_string(&index_path).map_err(|e| Error::io(&index_path, e))?;
        for (n, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let mut f = line.split_whitespace();
            let (Some(t), Some(file)) = (f.next(), f.next()) else {
                return Err(Error::format(&index_path, format!("line {}: want `timestamp_s filename`", n + 1)));
            };
            let t: f64 =
                t.parse().ok().filter(|t: &f64| t.is_finite() && *t >= 0.0).ok_or_else(|| {
                    Error::format(&index_path, format!("line {}: `{t}` is not a time in seconds", n + 1))
                })?;
            let path = dir.join(file);
            frames.push(FrameFile { name: stem(&path), path, timestamp_ns: Some((t * 1e9).round() as u64) });
        }
    } else {
        let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
        for e in entries {
            let path = e.map_err(|e| Error::io(dir, e))?.path();
            let ext = path.extension().and_then(|x| x.to_str()).unwrap_or("").to_ascii_lowercase();
            let name = stem(&path);
            if matches!(ext.as_str(), "png" | "jpg" | "jpeg")
                && !name.is_empty()
                && name.bytes().all(|b| b.is_ascii_digit())
            {
                frames.push(FrameFile { timestamp_ns: name.parse().ok(), name, path });
            }
        }
        // All digits: numeric order is time order (names may differ in length).
        frames.sort_by(|a, b| (a.name.len(), &a.name).cmp(&(b.name.len(), &b.name)));
    }
    if frames.is_empty() {
        return Err(Error::format(dir, format!("no frames: neither {index} nor images named by timestamps")));
    }
    Ok(frames)
}

/// The depth frames of a folder: those of its `depth/` subfolder (listed
/// in `depth.txt` or named by timestamp) when it has one, else its own
/// (`frames.txt` or names).
pub fn list_depth_frames(dir: &Path) -> Result<Vec<FrameFile>> {
    let sub = dir.join("depth");
    if sub.is_dir() { list_frames(&sub, "depth.txt") } else { list_frames(dir, "frames.txt") }
}

/// How far apart in time a colour frame and its depth frame may be by default,
/// milliseconds: under the 33 ms between frames at 30 fps.
pub const SYNC_TOLERANCE_MS: f64 = 20.0;

/// The frame nearest `t_ns` within `tolerance_ns` (for pairing colour with depth).
pub fn nearest_frame(frames: &[FrameFile], t_ns: u64, tolerance_ns: u64) -> Option<&FrameFile> {
    frames
        .iter()
        .filter_map(|f| f.timestamp_ns.map(|ft| (ft.abs_diff(t_ns), f)))
        .filter(|(dt, _)| *dt <= tolerance_ns)
        .min_by_key(|(dt, _)| *dt)
        .map(|(_, f)| f)
}

fn stem(p: &Path) -> String {
    p.file_stem().and_then(|s| s.to_str()).unwrap_or("").to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_in_time_order_and_the_index_wins() {
        let dir = tempfile::tempdir().unwrap();
        for n in ["200", "1000", "30", "rig", "dark"] {
            std::fs::write(dir.path().join(format!("{n}.png")), b"").unwrap();
        }
        let f = list_frames(dir.path(), "frames.txt").unwrap();
        let names: Vec<&str> = f.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["30", "200", "1000"]);
        assert_eq!(f[1].timestamp_ns, Some(200));
        std::fs::write(dir.path().join("frames.txt"), "# t file\n1.5 1000.png\n2.25 30.png\n").unwrap();
        let f = list_frames(dir.path(), "frames.txt").unwrap();
        assert_eq!((f[0].name.as_str(), f[0].timestamp_ns), ("1000", Some(1_500_000_000)));
        assert_eq!(f[1].timestamp_ns, Some(2_250_000_000));
    }
}
