//! `send`: framed commands to the platform's master controller over a serial
//! port, each verified by the controller's echo.

use super::emit_output;
use freightsense::io::json::{read_values, schema, shown};
use freightsense::send::{
    ControllerCommand, EchoCheck, SendReport, WheelSpeed, encode, encode_raw_f32, hex, send_frame, wheel_commands,
};
use freightsense::{Error, Result};
use serde::Serialize;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

/// Send commands to the platform's master controller, verifying each echo.
///
/// Input: a `plan-wheels` result (one v1 `wheels` frame per module with its
/// wheels' rpm and duration, or `stop_all` when nothing turns), a `fuse` or
/// `cloud-obb` result (its `yaw_deg` as `set_angle`), or `--angle-deg`. The
/// v1 frame: A5, version 01, command, length, little-endian payload,
/// CRC-16/CCITT-FALSE (docs/CONVENTIONS.md). The controller echoes each
/// frame; v1 compares it byte for byte, `raw-f32` (the paper's bare 4-byte
/// angle) within --echo-tolerance-deg. One JSON line per frame; exit 1 when
/// any frame is not verified.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input: plan-wheels, fuse or cloud-obb JSON (JSON Lines for several); `-` reads stdin.
    #[arg(value_name = "INPUT", required_unless_present = "angle_deg", conflicts_with = "angle_deg")]
    input: Option<PathBuf>,
    /// Send this box angle, degrees, instead of an input file.
    #[arg(long, value_name = "DEG", allow_hyphen_values = true)]
    angle_deg: Option<f64>,
    /// Serial port (/dev/ttyUSB0, COM3).
    #[arg(long, value_name = "P", required_unless_present = "dry_run", conflicts_with = "dry_run")]
    port: Option<String>,
    /// Print the frames in hex without opening a port.
    #[arg(long)]
    dry_run: bool,
    /// Baud rate.
    #[arg(long, default_value_t = 115_200, value_name = "N")]
    baud: u32,
    /// Frame format: `v1` (framed, CRC) or `raw-f32` (the paper's legacy 4-byte angle).
    #[arg(long, value_enum, default_value = "v1")]
    protocol: Protocol,
    /// How long to wait for each echo, seconds (up to 3600).
    #[arg(long, default_value_t = 0.5, value_name = "S")]
    echo_timeout_s: f64,
    /// Resend a frame this many times when its echo is missing or wrong.
    #[arg(long, default_value_t = 2, value_name = "N")]
    retries: u32,
    /// raw-f32: the echoed angle may differ by this much, degrees (the legacy echo can lose its low byte).
    #[arg(long, default_value_t = 0.001, value_name = "DEG")]
    echo_tolerance_deg: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, clap::ValueEnum)]
enum Protocol {
    V1,
    RawF32,
}

/// The frames an input value asks for: (command name, bytes).
fn frames_of(v: &Value, path: &Path, protocol: Protocol) -> Result<Vec<(&'static str, Vec<u8>)>> {
    let bad = |why: String| Error::format(path, why);
    let s = v.get("schema").and_then(Value::as_str).unwrap_or("");
    let angle = |a: f64| -> Result<Vec<(&'static str, Vec<u8>)>> {
        if !a.is_finite() {
            return Err(bad("the angle is not finite".into()));
        }
        Ok(vec![match protocol {
            Protocol::RawF32 => ("raw_f32_angle", encode_raw_f32(a as f32)),
            Protocol::V1 => {
                let c = ControllerCommand::SetAngle(a as f32);
                (c.name(), encode(&c).ok_or_else(|| bad("a set_angle frame does not fit".into()))?)
            }
        }])
    };
    if v.get("error").is_some() {
        return Err(bad("the input is an error object (the upstream stage found nothing)".into()));
    }
    if s == schema("fuse") || s == schema("cloud-obb") {
        return angle(v.get("yaw_deg").and_then(Value::as_f64).ok_or_else(|| bad("no `yaw_deg`".into()))?);
    }
    if s != schema("plan-wheels") {
        return Err(bad(format!("expected a plan-wheels, fuse or cloud-obb result, got schema `{s}`")));
    }
    if protocol == Protocol::RawF32 {
        return Err(bad("raw-f32 carries only an angle: send a fuse/cloud-obb result or --angle-deg".into()));
    }
    let wheels = v.get("wheels").and_then(Value::as_array).ok_or_else(|| bad("no `wheels` array".into()))?;
    let mut speeds = Vec::with_capacity(wheels.len());
    for w in wheels {
        let num = |k: &str| w.get(k).and_then(Value::as_f64);
        let (Some(id), Some(module), Some(rpm), Some(dur)) =
            (num("id"), num("module"), num("speed_rpm"), num("duration_s"))
        else {
            return Err(bad(format!("a wheel command needs id, module, speed_rpm, duration_s: {w}")));
        };
        speeds.push(WheelSpeed::new(module, id, rpm, dur).map_err(|e| bad(format!("wheel command {w}: {e}")))?);
    }
    // No wheel that moves (an empty plan, a stopped one, every duration 0) is `stop_all`.
    wheel_commands(&speeds)
        .into_iter()
        .map(|c| encode(&c).map(|f| (c.name(), f)).ok_or_else(|| bad(format!("a {} frame does not fit", c.name()))))
        .collect()
}

/// The `freightsense.send.v1` line of one frame: sent and echoed, or only
/// encoded (`--dry-run`).
#[derive(Serialize)]
struct SendOutput<'a> {
    schema: String,
    index: usize,
    command: &'a str,
    frame_hex: String,
    result: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    attempts: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    echo_hex: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    echo_angle_deg: Option<f64>,
    /// The OS reason when the port went away.
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<&'a str>,
}

fn report<'a>(index: usize, command: &'a str, frame: &[u8], r: Option<&'a SendReport>) -> SendOutput<'a> {
    SendOutput {
        schema: schema("send"),
        index,
        command,
        frame_hex: hex(frame),
        result: r.map_or("dry_run", |r| r.result),
        attempts: r.map(|r| r.attempts),
        echo_hex: r.map(|r| hex(&r.echo)),
        echo_angle_deg: r.and_then(|r| r.echo_angle_deg),
        error: r.and_then(|r| r.error.as_deref()),
    }
}

pub fn run(a: Args) -> Result<ExitCode> {
    if !(a.echo_timeout_s.is_finite() && a.echo_timeout_s > 0.0 && a.echo_timeout_s <= 3600.0) {
        return Err(Error::Invalid(format!(
            "--echo-timeout-s must be positive and at most 3600 s, got {}",
            a.echo_timeout_s
        )));
    }
    let mut frames = Vec::new();
    match (&a.input, a.angle_deg) {
        (_, Some(angle)) => frames.extend(frames_of(
            &json!({"schema": schema("fuse"), "yaw_deg": angle}),
            Path::new("--angle-deg"),
            a.protocol,
        )?),
        (Some(path), None) => {
            for v in read_values(path)? {
                frames.extend(frames_of(&v, shown(path), a.protocol)?);
            }
        }
        (None, None) => return Err(super::usage("an input or --angle-deg")),
    }
    let Some(port_name) = a.port.as_deref() else {
        for (k, (cmd, f)) in frames.iter().enumerate() {
            emit_output(&report(k, cmd, f, None))?;
        }
        return Ok(ExitCode::SUCCESS);
    };
    let timeout = Duration::from_secs_f64(a.echo_timeout_s);
    let mut port = serialport::new(port_name, a.baud)
        .timeout(Duration::from_millis(20).min(timeout))
        .open()
        .map_err(|e| Error::format(Path::new(port_name), format!("cannot open the serial port: {e}")))?;
    let check = match a.protocol {
        Protocol::V1 => EchoCheck::Exact,
        Protocol::RawF32 => EchoCheck::AngleWithin(a.echo_tolerance_deg),
    };
    let mut failed = 0usize;
    for (k, (cmd, f)) in frames.iter().enumerate() {
        let r = send_frame(&mut port, f, check, timeout, a.retries);
        emit_output(&report(k, cmd, f, Some(&r)))?;
        if r.result != "ok" {
            failed += 1;
            eprintln!(
                "freightsense send: {port_name}: frame {k} ({cmd}): {}{}",
                r.result,
                r.error.as_deref().map(|e| format!(": {e}")).unwrap_or_default()
            );
            if r.result == "port_lost" {
                eprintln!(
                    "freightsense send: {port_name}: the port went away; {} frame(s) not sent",
                    frames.len() - k - 1
                );
                return Ok(ExitCode::from(1));
            }
        }
    }
    Ok(if failed > 0 { ExitCode::from(1) } else { ExitCode::SUCCESS })
}
