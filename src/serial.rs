//! Framed commands to the platform's master controller, and the echo check.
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
pub enum Command {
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

impl Command {
    /// The command byte.
    pub fn code(&self) -> u8 {
        match self {
            Command::SetAngle(_) => 0x01,
            Command::Wheels { .. } => 0x02,
            Command::StopAll => 0x03,
        }
    }

    /// A name for reports.
    pub fn name(&self) -> &'static str {
        match self {
            Command::SetAngle(_) => "set_angle",
            Command::Wheels { .. } => "wheels",
            Command::StopAll => "stop_all",
        }
    }

    fn payload(&self) -> Vec<u8> {
        match self {
            Command::SetAngle(a) => a.to_le_bytes().to_vec(),
            Command::Wheels { module, wheels } => {
                let mut p = module.to_le_bytes().to_vec();
                p.push(wheels.len() as u8);
                for (id, rpm, ms) in wheels {
                    p.extend(id.to_le_bytes());
                    p.extend(rpm.to_le_bytes());
                    p.extend(ms.to_le_bytes());
                }
                p
            }
            Command::StopAll => Vec::new(),
        }
    }
}

/// Most wheels one `Wheels` frame carries (the length byte's limit).
pub const MAX_WHEELS_PER_FRAME: usize = (255 - 3) / 10;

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

/// The v1 frame of `cmd`; `None` when its payload is too long for one frame.
pub fn encode(cmd: &Command) -> Option<Vec<u8>> {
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
            EchoCheck::AngleWithin(tol) => {
                let sent = f32::from_le_bytes(frame[..4].try_into().expect("4 bytes")) as f64;
                let got = f32::from_le_bytes(report.echo[..4].try_into().expect("4 bytes")) as f64;
                report.echo_angle_deg = Some(got);
                (got - sent).abs() <= tol
            }
        };
        report.result = if ok { "ok" } else { "mismatch" };
        if ok {
            return report;
        }
    }
    report
}

/// Reads up to `n` bytes before `timeout`; a read error other than a
/// timeout means the port went away.
fn read_echo<P: Read>(port: &mut P, n: usize, timeout: Duration) -> (Vec<u8>, Option<String>) {
    let deadline = Instant::now() + timeout;
    let mut buf = vec![0u8; n];
    let mut got = 0;
    while got < n && Instant::now() < deadline {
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
        let f = encode(&Command::SetAngle(14.48172)).unwrap();
        assert_eq!(&f[..8], &[0xA5, 0x01, 0x01, 0x04, 0x20, 0xb5, 0x67, 0x41]);
        assert_eq!(u16::from_le_bytes([f[8], f[9]]), crc16_ccitt(&f[1..8]));
        assert_eq!(hex(&encode(&Command::StopAll).unwrap()[..4]), "a5 01 03 00");
        let w = encode(&Command::Wheels { module: 8, wheels: vec![(80, -39.5, 1167)] }).unwrap();
        assert_eq!(w.len(), 4 + 3 + 10 + 2);
        assert_eq!(&w[4..7], &[8, 0, 1]);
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
        let framed = encode(&Command::SetAngle(14.48172)).unwrap();
        let mut port = Loop { reply: zero_first, pending: Vec::new() };
        let r = send_frame(&mut port, &framed, EchoCheck::Exact, Duration::from_millis(50), 2);
        assert_eq!((r.result, r.attempts), ("mismatch", 3));
        let mut silent = Loop { reply: |_: &[u8]| Vec::new(), pending: Vec::new() };
        let r = send_frame(&mut silent, &framed, EchoCheck::Exact, Duration::from_millis(20), 1);
        assert_eq!((r.result, r.attempts), ("timeout", 2));
    }
}
