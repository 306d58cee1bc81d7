//! The live view of `replay` in a pseudo-terminal: it is on by default there, shows one line per change of
//! the best reference (and the switch in the demo's live stream, bend-middle then twist), redraws a status
//! line, and leaves the frame events it needed out of the JSON log. Off a terminal it is off.

#![cfg(unix)]

use std::io::{BufWriter, Read, Write};
use std::os::fd::{FromRawFd, OwnedFd};
use std::path::Path;
use std::process::{Command, Stdio};

use strainmatch::demo::live_sequence;
use strainmatch::synth::MotionKind;

const BIN: &str = env!("CARGO_BIN_EXE_strainmatch");

/// Writes the demo's live stream as OBJ frames and its library; returns the library path.
fn demo_stream(dir: &Path) -> std::path::PathBuf {
    let out = Command::new(BIN).args(["demo", "-q", "-o"]).arg(dir.join("demo")).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (seq, _) = live_sequence(MotionKind::BendMiddle, MotionKind::Twist);
    let frames = dir.join("live");
    std::fs::create_dir(&frames).unwrap();
    for (i, pos) in seq.frames.iter().enumerate() {
        let mut w = BufWriter::new(std::fs::File::create(frames.join(format!("{i:04}.obj"))).unwrap());
        strainmatch::io::write_obj(&mut w, pos, &seq.faces).unwrap();
        w.flush().unwrap();
    }
    dir.join("demo/library.json")
}

/// Runs `args` with stdin, stdout and stderr on a new pseudo-terminal; returns everything it printed.
fn run_in_pty(args: &[&std::ffi::OsStr]) -> (String, std::process::ExitStatus) {
    let (mut master, mut slave) = (0, 0);
    // SAFETY: openpty writes two descriptors into the integers given; the null pointers ask for defaults.
    let rc =
        unsafe { libc::openpty(&mut master, &mut slave, std::ptr::null_mut(), std::ptr::null(), std::ptr::null()) };
    assert_eq!(rc, 0, "openpty failed");
    // SAFETY: both descriptors were just opened by openpty and are owned here alone.
    let (master, slave) = unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
    let mut child = Command::new(BIN)
        .args(args)
        .stdin(Stdio::from(slave.try_clone().unwrap()))
        .stdout(Stdio::from(slave.try_clone().unwrap()))
        .stderr(Stdio::from(slave))
        .spawn()
        .unwrap();
    let mut reader = std::fs::File::from(master);
    let mut bytes = Vec::new();
    let mut buf = [0u8; 8192];
    // Reading the master ends with EIO once the child (the last holder of the slave) has exited.
    loop {
        match reader.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => bytes.extend_from_slice(&buf[..n]),
        }
    }
    let status = child.wait().unwrap();
    (String::from_utf8_lossy(&bytes).into_owned(), status)
}

#[test]
fn replay_on_a_terminal_shows_the_switch_and_a_status_line() {
    let tmp = tempfile::tempdir().unwrap();
    let library = demo_stream(tmp.path());
    let events = tmp.path().join("events.jsonl");
    let live = tmp.path().join("live");
    let args: Vec<&std::ffi::OsStr> = vec![
        "replay".as_ref(),
        live.as_os_str(),
        "--library".as_ref(),
        library.as_os_str(),
        "--events".as_ref(),
        events.as_os_str(),
        "--set".as_ref(),
        "matching.window=6".as_ref(),
    ];
    let (screen, status) = run_in_pty(&args);
    assert!(status.success(), "{status:?}: {screen}");
    let plain = screen.replace("\x1b[2K", "");
    let lines: Vec<&str> = plain.split(['\n', '\r']).collect();
    let changes: Vec<&&str> = lines.iter().filter(|l| l.contains(" frame ") && l.contains("ρ")).collect();
    assert!(!changes.is_empty(), "change lines: {screen}");
    assert!(changes[0].starts_with('▶'), "the first match is a change: {}", changes[0]);
    let on_bend = changes.iter().position(|l| l.starts_with('▶') && l.contains("bend-middle/"));
    let on_twist = changes.iter().rposition(|l| l.starts_with('▶') && l.contains("twist/"));
    assert!(on_bend.is_some() && on_twist > on_bend, "the view switches from bend-middle to twist: {changes:#?}");
    assert!(screen.contains("(switched from bend-middle"), "{screen}");
    assert!(screen.contains("\r\x1b[2K… "), "a status line redrawn in place: {screen}");
    assert!(screen.contains("open segments") && screen.contains("last frame"), "{screen}");
    assert!(screen.contains("done: ") && screen.contains(" frames, "), "{screen}");
    // One line per change of best reference, not one per match.
    let log = std::fs::read_to_string(&events).unwrap();
    let matches = log.lines().filter(|l| l.contains(r#""type":"match""#)).count();
    assert!(changes.len() <= matches, "{} lines for {matches} matches", changes.len());
    assert!(!log.contains(r#""type":"frame""#), "the view's frame events stay out of the log");
    assert!(log.lines().last().unwrap().contains(r#""type":"summary""#));
}

#[test]
fn off_a_terminal_and_with_quiet_there_is_no_view() {
    let tmp = tempfile::tempdir().unwrap();
    let library = demo_stream(tmp.path());
    let live = tmp.path().join("live");
    let out = Command::new(BIN)
        .arg("replay")
        .arg(&live)
        .arg("--library")
        .arg(&library)
        .args(["--set", "matching.window=6"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(stdout.lines().all(|l| l.starts_with('{')), "stdout holds JSON only");
    assert!(String::from_utf8_lossy(&out.stderr).trim().is_empty(), "nothing on stderr off a terminal");
    let events = tmp.path().join("q.jsonl");
    let q: Vec<&std::ffi::OsStr> = vec![
        "replay".as_ref(),
        live.as_os_str(),
        "--library".as_ref(),
        library.as_os_str(),
        "-o".as_ref(),
        events.as_os_str(),
        "--quiet".as_ref(),
    ];
    let (screen, status) = run_in_pty(&q);
    assert!(status.success());
    assert!(!screen.contains("ρ") && !screen.contains("open segments"), "--quiet: {screen}");
}
