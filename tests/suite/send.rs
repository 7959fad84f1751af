//! `send` against a simulated controller on a pseudo-terminal pair: a correct
//! echo, the paper's zeroed-byte echo, a corrupted echo, silence, a slow
//! echo, a port that disappears mid-send; and the dry run. No hardware.

use crate::common::{assert_fails, run};
use serde_json::Value;
use serialport::{SerialPort, TTYPort};
use std::io::{Read, Write};
use std::time::{Duration, Instant};

/// How the simulated controller answers each frame.
#[derive(Clone, Copy)]
enum Controller {
    Echo,
    ZeroFirstByte,
    FlipLastByte,
    Silent,
    SlowMs(u64),
    /// Echoes the first frame, then closes its end.
    VanishAfterFirst,
}

/// The tests here spawn processes while they hold pseudo-terminals: one at a
/// time, so that no child inherits another test's terminal.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// Keeps `fd` from leaking into the processes the test spawns: the pair is
/// opened without close-on-exec, and a child holding the master open would
/// keep the line from hanging up.
fn close_on_exec(fd: std::os::fd::RawFd) {
    // SAFETY: fcntl on a descriptor this process owns; no memory is touched.
    unsafe {
        libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC);
    }
}

/// Opens a pty pair, answers frames of `frame_len` bytes on the master side
/// as `behaviour` says, and returns the slave's path with the thread.
fn controller(behaviour: Controller, frame_len: usize) -> (String, TTYPort, std::thread::JoinHandle<usize>) {
    let (mut master, slave) = TTYPort::pair().expect("a pseudo-terminal pair");
    let name = slave.name().expect("the slave has a path");
    close_on_exec(std::os::fd::AsRawFd::as_raw_fd(&master));
    close_on_exec(std::os::fd::AsRawFd::as_raw_fd(&slave));
    master.set_timeout(Duration::from_millis(20)).unwrap();
    let handle = std::thread::spawn(move || {
        let deadline = Instant::now() + Duration::from_secs(5);
        let (mut buf, mut frames) = (Vec::new(), 0usize);
        let mut chunk = [0u8; 256];
        while Instant::now() < deadline {
            if let Ok(n) = master.read(&mut chunk) {
                buf.extend(&chunk[..n]);
            }
            while buf.len() >= frame_len {
                let frame: Vec<u8> = buf.drain(..frame_len).collect();
                frames += 1;
                let reply = match behaviour {
                    Controller::Echo | Controller::VanishAfterFirst => frame.clone(),
                    Controller::ZeroFirstByte => [vec![0], frame[1..].to_vec()].concat(),
                    Controller::FlipLastByte => {
                        let mut f = frame.clone();
                        *f.last_mut().unwrap() ^= 0xFF;
                        f
                    }
                    Controller::Silent => Vec::new(),
                    Controller::SlowMs(ms) => {
                        std::thread::sleep(Duration::from_millis(ms));
                        frame.clone()
                    }
                };
                master.write_all(&reply).unwrap();
                master.flush().unwrap();
                if matches!(behaviour, Controller::VanishAfterFirst) {
                    // Let the echo be read, then hang the line up (as a USB
                    // adapter pulled out does).
                    std::thread::sleep(Duration::from_millis(200));
                    return frames;
                }
            }
        }
        frames
    });
    (name, slave, handle)
}

fn lines(stdout: &str) -> Vec<Value> {
    stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[test]
fn the_dry_run_prints_the_documented_frames() {
    let _one = serial();
    let r = run(&["send", "--dry-run", "--angle-deg", "14.48172", "--protocol", "raw-f32"], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(r.json()["frame_hex"], "20 b5 67 41", "the paper's bytes for its 14.482°");
    let r = run(&["send", "--dry-run", "--angle-deg", "14.48172"], None);
    assert_eq!(r.json()["frame_hex"], "a5 01 01 04 20 b5 67 41 10 6d");
}

#[test]
fn a_correct_echo_is_verified() {
    let _one = serial();
    let (port, _slave, ctl) = controller(Controller::Echo, 10);
    let r = run(&["send", "--port", &port, "--angle-deg", "14.48172", "--echo-timeout-s", "1"], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let o = &lines(&r.stdout)[0];
    assert_eq!((o["result"].as_str(), o["attempts"].as_u64()), (Some("ok"), Some(1)));
    assert_eq!(o["echo_hex"], o["frame_hex"]);
    drop(ctl);
}

#[test]
fn the_papers_zeroed_byte_echo_passes_the_legacy_check_and_fails_the_framed_one() {
    let _one = serial();
    let (port, _slave, _ctl) = controller(Controller::ZeroFirstByte, 4);
    let r = run(
        &["send", "--port", &port, "--angle-deg", "14.48172", "--protocol", "raw-f32", "--echo-timeout-s", "1"],
        None,
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let o = &lines(&r.stdout)[0];
    assert_eq!((o["result"].as_str(), o["echo_hex"].as_str()), (Some("ok"), Some("00 b5 67 41")));
    assert!((o["echo_angle_deg"].as_f64().unwrap() - 14.48169).abs() < 1e-4);
    let (port, _slave, _ctl) = controller(Controller::ZeroFirstByte, 10);
    let r = run(&["send", "--port", &port, "--angle-deg", "14.48172", "--retries", "1", "--echo-timeout-s", "1"], None);
    assert_eq!(r.code, 1);
    let o = &lines(&r.stdout)[0];
    assert_eq!((o["result"].as_str(), o["attempts"].as_u64()), (Some("mismatch"), Some(2)));
    assert!(o["echo_hex"].as_str().unwrap().starts_with("00 01 01 04"));
    assert!(r.stderr.contains(&port) && r.stderr.contains("mismatch"), "{}", r.stderr);
}

#[test]
fn a_corrupted_echo_is_a_mismatch_after_the_retries() {
    let _one = serial();
    let (port, _slave, _ctl) = controller(Controller::FlipLastByte, 10);
    let r = run(&["send", "--port", &port, "--angle-deg", "3", "--retries", "2", "--echo-timeout-s", "1"], None);
    assert_eq!(r.code, 1);
    let o = &lines(&r.stdout)[0];
    assert_eq!((o["result"].as_str(), o["attempts"].as_u64()), (Some("mismatch"), Some(3)));
}

#[test]
fn silence_is_a_timeout_and_a_slow_echo_within_the_timeout_is_fine() {
    let _one = serial();
    let (port, _slave, _ctl) = controller(Controller::Silent, 10);
    let t = Instant::now();
    let r = run(&["send", "--port", &port, "--angle-deg", "3", "--retries", "1", "--echo-timeout-s", "0.2"], None);
    assert_eq!(r.code, 1);
    let o = &lines(&r.stdout)[0];
    assert_eq!(
        (o["result"].as_str(), o["attempts"].as_u64(), o["echo_hex"].as_str()),
        (Some("timeout"), Some(2), Some(""))
    );
    assert!(t.elapsed() >= Duration::from_millis(400));
    let (port, _slave, _ctl) = controller(Controller::SlowMs(150), 10);
    let r = run(&["send", "--port", &port, "--angle-deg", "3", "--echo-timeout-s", "1"], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(lines(&r.stdout)[0]["result"], "ok");
}

#[test]
fn a_port_that_disappears_mid_send_stops_the_batch() {
    let _one = serial();
    let plan = run(
        &[
            "plan-wheels",
            "--platform",
            &crate::common::arg("platform/paper.json"),
            "--pose",
            "-",
            "--target-yaw-deg",
            "40",
        ],
        Some(br#"{"schema":"freightsense.fuse.v1","center_m":[0.0,0.0,0.2],"yaw_deg":10,"size_m":[0.4,0.3,0.2]}"#),
    );
    assert_eq!(plan.code, 0, "{}", plan.stderr);
    let dry = run(&["send", "--dry-run", "-"], Some(plan.stdout.as_bytes()));
    let frames = lines(&dry.stdout);
    assert!(frames.len() >= 3, "one frame per active module: {}", frames.len());
    let first_len = frames[0]["frame_hex"].as_str().unwrap().split(' ').count();
    let (port, slave, ctl) = controller(Controller::VanishAfterFirst, first_len);
    drop(slave);
    let r =
        run(&["send", "--port", &port, "-", "--echo-timeout-s", "0.5", "--retries", "0"], Some(plan.stdout.as_bytes()));
    assert_eq!(ctl.join().unwrap(), 1);
    assert_eq!(r.code, 1, "{}", r.stderr);
    let out = lines(&r.stdout);
    assert_eq!(out[0]["result"], "ok");
    assert!(out.len() < frames.len(), "the batch stops: {out:?}\n{}", r.stderr);
    assert!(matches!(out.last().unwrap()["result"].as_str(), Some("port_lost") | Some("timeout")), "{:?}", out.last());
}

#[test]
fn a_port_that_cannot_be_opened_is_named_with_the_reason() {
    let _one = serial();
    let r = run(&["send", "--port", "/dev/freightsense-no-such-port", "--angle-deg", "3"], None);
    assert_fails(&r, 2, &["/dev/freightsense-no-such-port", "cannot open the serial port", "No such file"]);
    let r = run(
        &["send", "--dry-run", "-", "--protocol", "raw-f32"],
        Some(br#"{"schema":"freightsense.plan-wheels.v1","wheels":[]}"#),
    );
    assert_fails(&r, 2, &["<stdin>", "raw-f32 carries only an angle"]);
}

#[test]
fn wheels_commanded_for_no_time_are_a_stop_not_a_speed() {
    let _one = serial();
    // What an older plan-wheels wrote for a stopped box: speeds with a duration of 0.
    let stopped = br#"{"schema":"freightsense.plan-wheels.v1","stopped":true,"rotate_s":0,"wheels":[
        {"id":1,"module":1,"speed_rpm":15.9,"duration_s":0},{"id":2,"module":1,"speed_rpm":-16.7,"duration_s":0}]}"#;
    let r = run(&["send", "--dry-run", "-"], Some(stopped));
    assert_eq!(r.code, 0, "{}", r.stderr);
    let out = lines(&r.stdout);
    assert_eq!(out.len(), 1);
    assert_eq!(
        (out[0]["command"].as_str(), &out[0]["frame_hex"].as_str().unwrap()[..11]),
        (Some("stop_all"), "a5 01 03 00")
    );
    // A wheel of a moving plan that has no time of its own goes out at 0 rpm: 00 00 00 00 as f32.
    let mixed = br#"{"schema":"freightsense.plan-wheels.v1","wheels":[
        {"id":1,"module":1,"speed_rpm":10,"duration_s":1},{"id":2,"module":1,"speed_rpm":12,"duration_s":0}]}"#;
    let out = lines(&run(&["send", "--dry-run", "-"], Some(mixed)).stdout);
    assert_eq!(out[0]["command"], "wheels");
    // a5 01 02 17 | module 01 00 | count 02 | id 01 00, 10.0 rpm, 1000 ms | id 02 00, 0.0 rpm, 0 ms.
    assert!(
        out[0]["frame_hex"]
            .as_str()
            .unwrap()
            .starts_with("a5 01 02 17 01 00 02 01 00 00 00 20 41 e8 03 00 00 02 00 00 00 00 00 00 00 00 00"),
        "{}",
        out[0]
    );
    let bad =
        br#"{"schema":"freightsense.plan-wheels.v1","wheels":[{"id":1.5,"module":1,"speed_rpm":10,"duration_s":1}]}"#;
    assert_fails(&run(&["send", "--dry-run", "-"], Some(bad)), 2, &["<stdin>", "wheel command", "is not an id"]);
}
