//! `send`: framed commands to the platform's master controller, and the echo check.
//!
//! Frame format v1 (docs/CONVENTIONS.md has the table a firmware is written
//! from): start byte `0xA5`, version `0x01`, command, payload length N, N
//! payload bytes (little-endian fields), CRC-16/CCITT-FALSE of the bytes from
//! the version to the end of the payload, little-endian. The controller
//! echoes every frame byte for byte. The paper's legacy protocol (`raw-f32`)
//! is the bare 4-byte little-endian float angle, echoed back.

use std::io::{ErrorKind, Read, Write};
use std::time::{Duration, Instant};

/// First byte of every v1 frame.
pub const START: u8 = 0xA5;
/// The frame format version.
pub const VERSION: u8 = 0x01;

/// A command to the master controller.
#[derive(Debug, Clone, PartialEq)]
pub enum ControllerCommand {
    /// `0x01`: the measured box angle, degrees (f32).
    SetAngle(f32),
    /// `0x02`: one module's wheel speeds: module id (u16), count (u8), then
    /// per wheel: wheel id (u16), speed in rpm (f32), duration in ms (u32).
    Wheels {
        /// Module id.
        module: u16,
        /// `(wheel id, rpm, duration ms)`.
        wheels: Vec<(u16, f32, u32)>,
    },
    /// `0x03`: stop every wheel.
    StopAll,
}

impl ControllerCommand {
    /// The command byte.
    pub fn code(&self) -> u8 {
        match self {
            ControllerCommand::SetAngle(_) => 0x01,
            ControllerCommand::Wheels { .. } => 0x02,
            ControllerCommand::StopAll => 0x03,
        }
    }

    /// A name for reports.
    pub fn name(&self) -> &'static str {
        match self {
            ControllerCommand::SetAngle(_) => "set_angle",
            ControllerCommand::Wheels { .. } => "wheels",
            ControllerCommand::StopAll => "stop_all",
        }
    }

    fn payload(&self) -> Vec<u8> {
        match self {
            ControllerCommand::SetAngle(a) => a.to_le_bytes().to_vec(),
            ControllerCommand::Wheels { module, wheels } => {
                let mut p = module.to_le_bytes().to_vec();
                p.push(wheels.len() as u8);
                for (id, rpm, ms) in wheels {
                    p.extend(id.to_le_bytes());
                    p.extend(rpm.to_le_bytes());
                    p.extend(ms.to_le_bytes());
                }
                p
            }
            ControllerCommand::StopAll => Vec::new(),
        }
    }
}

/// Most wheels one `Wheels` frame carries (the length byte's limit).
pub const MAX_WHEELS_PER_FRAME: usize = (255 - 3) / 10;

/// One wheel's command as it goes on the wire.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelSpeed {
    /// The module (controller) it belongs to.
    pub module: u16,
    /// Wheel id.
    pub id: u16,
    /// Speed, rpm (signed).
    pub rpm: f32,
    /// How long, milliseconds.
    pub duration_ms: u32,
}

impl WheelSpeed {
    /// A wheel command from a plan's numbers (ids, rpm, seconds), or why it cannot go on the wire.
    pub fn new(module: f64, id: f64, rpm: f64, duration_s: f64) -> Result<WheelSpeed, String> {
        let id_range = 0.0..=u16::MAX as f64;
        if !(id_range.contains(&module) && id_range.contains(&id) && module.fract() == 0.0 && id.fract() == 0.0) {
            return Err(format!("module {module} / wheel {id} is not an id from 0 to {}", u16::MAX));
        }
        if !(rpm.is_finite() && duration_s.is_finite() && duration_s >= 0.0 && duration_s * 1000.0 <= u32::MAX as f64) {
            return Err(format!("speed {rpm} rpm for {duration_s} s is not a finite speed and duration"));
        }
        Ok(WheelSpeed {
            module: module as u16,
            id: id as u16,
            rpm: rpm as f32,
            duration_ms: (duration_s * 1000.0).round() as u32,
        })
    }

    /// True when this command turns the wheel: a non-zero speed held for a non-zero time.
    pub fn moves(&self) -> bool {
        self.rpm != 0.0 && self.duration_ms > 0
    }
}

/// The commands that carry a plan's wheel speeds: one `Wheels` command per
/// module (split where one frame cannot hold them all), or a single
/// `StopAll` when no wheel is to move. A wheel commanded for 0 ms goes out at
/// 0 rpm: a controller may read 0 ms as "until the next command", and a
/// command that runs for no time must not leave a wheel turning.
pub fn wheel_commands(wheels: &[WheelSpeed]) -> Vec<ControllerCommand> {
    if !wheels.iter().any(WheelSpeed::moves) {
        return vec![ControllerCommand::StopAll];
    }
    let mut by_module: std::collections::BTreeMap<u16, Vec<(u16, f32, u32)>> = Default::default();
    for w in wheels {
        let rpm = if w.moves() { w.rpm } else { 0.0 };
        by_module.entry(w.module).or_default().push((w.id, rpm, w.duration_ms));
    }
    by_module
        .into_iter()
        .flat_map(|(module, list)| {
            list.chunks(MAX_WHEELS_PER_FRAME)
                .map(|c| ControllerCommand::Wheels { module, wheels: c.to_vec() })
                .collect::<Vec<_>>()
        })
        .collect()
}

/// CRC-16/CCITT-FALSE: polynomial 0x1021, initial value 0xFFFF, no reflection, no final XOR.
pub fn crc16_ccitt(data: &[u8]) -> u16 {
    let mut crc = 0xFFFFu16;
    for &b in data {
        crc ^= (b as u16) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 { (crc << 1) ^ 0x1021 } else { crc << 1 };
        }
    }
    crc
}

/// The v1 frame of `cmd`; `None` when its payload is too long for one frame
/// (a `Wheels` command of more than [`MAX_WHEELS_PER_FRAME`] wheels).
pub fn encode(cmd: &ControllerCommand) -> Option<Vec<u8>> {
    if matches!(cmd, ControllerCommand::Wheels { wheels, .. } if wheels.len() > MAX_WHEELS_PER_FRAME) {
        return None;
    }
    let payload = cmd.payload();
    if payload.len() > 255 {
        return None;
    }
    let mut f = vec![START, VERSION, cmd.code(), payload.len() as u8];
    f.extend(&payload);
    let crc = crc16_ccitt(&f[1..]);
    f.extend(crc.to_le_bytes());
    Some(f)
}

/// The paper's legacy frame: the angle as a little-endian f32.
pub fn encode_raw_f32(angle_deg: f32) -> Vec<u8> {
    angle_deg.to_le_bytes().to_vec()
}

/// Bytes as lower-case hex, space separated (`20 b5 67 41`).
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect::<Vec<_>>().join(" ")
}

/// How an echo is judged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EchoCheck {
    /// Byte for byte (v1 frames).
    Exact,
    /// The echo read as an f32 angle within this many degrees (raw-f32).
    AngleWithin(f64),
}

/// What became of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SendReport {
    /// Attempts made.
    pub attempts: u32,
    /// The last echo read (possibly short).
    pub echo: Vec<u8>,
    /// `ok`, `mismatch`, `timeout` or `port_lost`.
    pub result: &'static str,
    /// For raw-f32: the echoed angle, degrees.
    pub echo_angle_deg: Option<f64>,
    /// The OS error when the port went away.
    pub error: Option<String>,
}

/// Writes `frame` and reads its echo within `timeout`, up to `1 + retries`
/// times until the echo passes `check`.
pub fn send_frame<P: Read + Write>(
    port: &mut P,
    frame: &[u8],
    check: EchoCheck,
    timeout: Duration,
    retries: u32,
) -> SendReport {
    let mut report = SendReport { attempts: 0, echo: Vec::new(), result: "timeout", echo_angle_deg: None, error: None };
    for _ in 0..=retries {
        report.attempts += 1;
        if let Err(e) = port.write_all(frame).and_then(|_| port.flush()) {
            report.result = "port_lost";
            report.error = Some(e.to_string());
            return report;
        }
        let (echo, lost) = read_echo(port, frame.len(), timeout);
        report.echo = echo;
        if let Some(e) = lost {
            report.result = "port_lost";
            report.error = Some(e);
            return report;
        }
        if report.echo.len() < frame.len() {
            report.result = "timeout";
            continue;
        }
        let ok = match check {
            EchoCheck::Exact => report.echo == frame,
            // A legacy frame is exactly one f32; anything else cannot pass the angle check.
            EchoCheck::AngleWithin(tol) => match (as_f32(frame), as_f32(&report.echo)) {
                (Some(sent), Some(got)) => {
                    report.echo_angle_deg = Some(got as f64);
                    (got as f64 - sent as f64).abs() <= tol
                }
                _ => false,
            },
        };
        report.result = if ok { "ok" } else { "mismatch" };
        if ok {
            return report;
        }
    }
    report
}

/// The little-endian f32 of a 4-byte slice, `None` for any other length.
fn as_f32(b: &[u8]) -> Option<f32> {
    Some(f32::from_le_bytes(b.try_into().ok()?))
}

/// Reads up to `n` bytes before `timeout`; a read error other than a
/// timeout means the port went away.
fn read_echo<P: Read>(port: &mut P, n: usize, timeout: Duration) -> (Vec<u8>, Option<String>) {
    // A timeout past what a clock can count waits without end.
    let deadline = Instant::now().checked_add(timeout);
    let mut buf = vec![0u8; n];
    let mut got = 0;
    while got < n && deadline.is_none_or(|d| Instant::now() < d) {
        match port.read(&mut buf[got..]) {
            Ok(0) => return (buf[..got].to_vec(), Some("the port closed".into())),
            Ok(k) => got += k,
            Err(e) if matches!(e.kind(), ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted) => {}
            Err(e) => return (buf[..got].to_vec(), Some(e.to_string())),
        }
    }
    buf.truncate(got);
    (buf, None)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_and_frames_match_the_documented_bytes() {
        assert_eq!(crc16_ccitt(b"123456789"), 0x29B1, "the CRC-16/CCITT-FALSE check value");
        // The paper's log: "14.482°" (14.48172° before rounding for display) is 20 b5 67 41.
        assert_eq!(hex(&encode_raw_f32(14.48172)), "20 b5 67 41");
        let f = encode(&ControllerCommand::SetAngle(14.48172)).unwrap();
        assert_eq!(&f[..8], &[0xA5, 0x01, 0x01, 0x04, 0x20, 0xb5, 0x67, 0x41]);
        assert_eq!(u16::from_le_bytes([f[8], f[9]]), crc16_ccitt(&f[1..8]));
        assert_eq!(hex(&encode(&ControllerCommand::StopAll).unwrap()[..4]), "a5 01 03 00");
        let w = encode(&ControllerCommand::Wheels { module: 8, wheels: vec![(80, -39.5, 1167)] }).unwrap();
        assert_eq!(w.len(), 4 + 3 + 10 + 2);
        assert_eq!(&w[4..7], &[8, 0, 1]);
    }

    #[test]
    fn wheel_commands_group_by_module_and_stop_when_nothing_moves() {
        let w = |module, id, rpm, ms| WheelSpeed { module, id, rpm, duration_ms: ms };
        assert_eq!(wheel_commands(&[]), [ControllerCommand::StopAll]);
        // The bug this guards: speeds with a duration of 0 were sent as they were.
        assert_eq!(wheel_commands(&[w(8, 80, 15.9, 0), w(8, 82, -16.7, 0)]), [ControllerCommand::StopAll]);
        assert_eq!(wheel_commands(&[w(8, 80, 0.0, 500)]), [ControllerCommand::StopAll]);
        let c = wheel_commands(&[w(9, 90, 20.0, 500), w(8, 80, 10.0, 500), w(8, 81, 12.0, 0)]);
        assert_eq!(
            c,
            [
                ControllerCommand::Wheels { module: 8, wheels: vec![(80, 10.0, 500), (81, 0.0, 0)] },
                ControllerCommand::Wheels { module: 9, wheels: vec![(90, 20.0, 500)] },
            ]
        );
        let many: Vec<_> = (0..30).map(|k| w(1, k, 5.0, 100)).collect();
        let c = wheel_commands(&many);
        assert_eq!(c.len(), 2);
        assert!(c.iter().all(|c| encode(c).is_some()));
        assert!(
            encode(&ControllerCommand::Wheels { module: 1, wheels: vec![(0, 1.0, 1); MAX_WHEELS_PER_FRAME + 1] })
                .is_none()
        );
        assert_eq!(WheelSpeed::new(8.0, 80.0, 15.0, 1.1667), Ok(w(8, 80, 15.0, 1167)));
        for bad in [
            (-1.0, 0.0, 1.0, 1.0),
            (70_000.0, 0.0, 1.0, 1.0),
            (1.5, 0.0, 1.0, 1.0),
            (1.0, 1.0, f64::NAN, 1.0),
            (1.0, 1.0, 1.0, -1.0),
            (1.0, 1.0, 1.0, 1e12),
        ] {
            assert!(WheelSpeed::new(bad.0, bad.1, bad.2, bad.3).is_err(), "{bad:?}");
        }
    }

    /// A port whose controller answers with a function of what it got.
    struct Loop<F: FnMut(&[u8]) -> Vec<u8>> {
        reply: F,
        pending: Vec<u8>,
    }

    impl<F: FnMut(&[u8]) -> Vec<u8>> Write for Loop<F> {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.pending.extend((self.reply)(b));
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl<F: FnMut(&[u8]) -> Vec<u8>> Read for Loop<F> {
        fn read(&mut self, b: &mut [u8]) -> std::io::Result<usize> {
            if self.pending.is_empty() {
                return Err(std::io::Error::new(ErrorKind::TimedOut, "timeout"));
            }
            let n = b.len().min(self.pending.len());
            b[..n].copy_from_slice(&self.pending[..n]);
            self.pending.drain(..n);
            Ok(n)
        }
    }

    #[test]
    fn the_papers_zeroed_byte_echo_passes_the_legacy_check_and_fails_the_exact_one() {
        let zero_first = |b: &[u8]| {
            let mut e = b.to_vec();
            e[0] = 0;
            e
        };
        let raw = encode_raw_f32(14.48172);
        let mut port = Loop { reply: zero_first, pending: Vec::new() };
        let r = send_frame(&mut port, &raw, EchoCheck::AngleWithin(0.001), Duration::from_millis(50), 0);
        assert_eq!((r.result, hex(&r.echo).as_str()), ("ok", "00 b5 67 41"));
        let framed = encode(&ControllerCommand::SetAngle(14.48172)).unwrap();
        let mut port = Loop { reply: zero_first, pending: Vec::new() };
        let r = send_frame(&mut port, &framed, EchoCheck::Exact, Duration::from_millis(50), 2);
        assert_eq!((r.result, r.attempts), ("mismatch", 3));
        // A frame that is not one f32 cannot pass the angle check, and does not panic it.
        let mut port = Loop { reply: |b: &[u8]| b.to_vec(), pending: Vec::new() };
        let r = send_frame(&mut port, &[1, 2], EchoCheck::AngleWithin(0.001), Duration::from_millis(20), 0);
        assert_eq!(r.result, "mismatch");
        let mut silent = Loop { reply: |_: &[u8]| Vec::new(), pending: Vec::new() };
        let r = send_frame(&mut silent, &framed, EchoCheck::Exact, Duration::from_millis(20), 1);
        assert_eq!((r.result, r.attempts), ("timeout", 2));
    }
}
