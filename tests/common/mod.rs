//! Helpers shared by the integration tests: run the binary, read its JSON.

#![allow(dead_code)]

use serde_json::Value;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// What one run of the binary did.
pub struct Run {
    pub code: i32,
    pub stdout: String,
    pub stderr: String,
}

impl Run {
    /// The stdout as one JSON value.
    pub fn json(&self) -> Value {
        serde_json::from_str(&self.stdout)
            .unwrap_or_else(|e| panic!("stdout is not JSON ({e}): {}\nstderr: {}", self.stdout, self.stderr))
    }
}

/// Runs `freightsense ARGS`, feeding `stdin` if given.
pub fn run(args: &[&str], stdin: Option<&[u8]>) -> Run {
    let mut child = Command::new(env!("CARGO_BIN_EXE_freightsense"))
        .args(args)
        .stdin(if stdin.is_some() { Stdio::piped() } else { Stdio::null() })
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary runs");
    if let Some(data) = stdin {
        // A child that stops before reading all of its input (a usage error) closes the pipe: not a failure here.
        let _ = child.stdin.take().unwrap().write_all(data);
    }
    let out = child.wait_with_output().unwrap();
    Run {
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// The top-level records of an MCAP file's bytes: (opcode, offset, total length).
pub fn mcap_records(bytes: &[u8]) -> Vec<(u8, usize, usize)> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= bytes.len().saturating_sub(8) {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        out.push((bytes[at], at, 9 + len));
        at += 9 + len;
    }
    out
}

/// A file under `testdata/`.
pub fn data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("testdata").join(rel)
}

/// `data(rel)` as a string argument.
pub fn arg(rel: &str) -> String {
    data(rel).to_string_lossy().into_owned()
}

/// Asserts a failed run: the exit status, one line on stderr that contains
/// every `needle`, and no panic.
pub fn assert_fails(r: &Run, code: i32, needles: &[&str]) {
    assert_eq!(r.code, code, "exit status; stderr: {}", r.stderr);
    assert!(!r.stderr.contains("panicked"), "panicked: {}", r.stderr);
    let lines: Vec<&str> = r.stderr.lines().collect();
    assert_eq!(lines.len(), 1, "one line on stderr, got: {}", r.stderr);
    for n in needles {
        assert!(lines[0].contains(n), "stderr `{}` lacks `{n}`", lines[0]);
    }
}

/// ROS 2 messages as CDR, for the recordings tests write themselves.
#[derive(serde::Serialize)]
pub struct Stamp {
    pub sec: i32,
    pub nanosec: u32,
}

#[derive(serde::Serialize)]
pub struct Header {
    pub stamp: Stamp,
    pub frame_id: String,
}

/// `sensor_msgs/msg/Image` for CDR.
#[derive(serde::Serialize)]
pub struct RosImage {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
    pub data: Vec<u8>,
}

/// `sensor_msgs/msg/CompressedImage` for CDR.
#[derive(serde::Serialize)]
pub struct RosCompressed {
    pub header: Header,
    pub format: String,
    pub data: Vec<u8>,
}

pub fn cdr_bytes<T: serde::Serialize>(v: &T) -> Vec<u8> {
    cdr::serialize::<_, _, cdr::CdrLe>(v, cdr::Infinite).unwrap()
}

pub fn header(t: u64) -> Header {
    Header {
        stamp: Stamp { sec: (t / 1_000_000_000) as i32, nanosec: (t % 1_000_000_000) as u32 },
        frame_id: "color".into(),
    }
}

/// `fuse` on the shipped generated scene `synth/boxes_0007` (colour, depth, rig).
pub fn fuse_boxes_0007() -> Run {
    let (rgb, depth, rig) =
        (arg("synth/boxes_0007.rgb.png"), arg("synth/boxes_0007.depth.png"), arg("synth/boxes_0007.rig.json"));
    run(&["fuse", "--rgb", &rgb, "--depth", &depth, "--rig", &rig], None)
}
