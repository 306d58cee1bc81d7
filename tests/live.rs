//! The live commands through the real binary: `watch` and `replay` of the same frames give the same
//! events; and with `--state`, killed with SIGKILL at random points and restarted, they give the same event
//! log as an uninterrupted run — every event once, in order, with continuous sequence numbers.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use strainmatch::rng::SplitMix64;
use strainmatch::synth::{MotionKind, MotionParams, generate};

const BIN: &str = env!("CARGO_BIN_EXE_strainmatch");

fn write_frames(dir: &Path, frames: usize, around: usize) {
    let params = MotionParams { frames, speed: 3.0, around, rings: 2 * around + 1, ..Default::default() };
    let seq = generate(MotionKind::BendTwo, &params);
    strainmatch::io::write_obj_frames(dir, &seq.faces, &seq.frames).unwrap();
}

fn spawn(args: &[&str]) -> Child {
    Command::new(BIN).args(args).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap()
}

/// Starts a watch and returns once it is watching (signal handlers installed, any resume done).
fn spawn_watch(args: &[&str]) -> Child {
    let mut child = Command::new(BIN).args(args).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    let stderr = child.stderr.take().unwrap();
    let mut lines = std::io::BufRead::lines(std::io::BufReader::new(stderr));
    loop {
        match lines.next() {
            Some(Ok(l)) if l.starts_with("watching ") => break,
            Some(Ok(_)) => continue,
            other => panic!("watch ended before watching: {other:?}"),
        }
    }
    // Keep draining stderr so that the child never blocks on it.
    std::thread::spawn(move || for _ in lines {});
    child
}

fn terminate(child: &mut Child) {
    let status = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(status.success());
    let code = child.wait().unwrap();
    assert!(code.success(), "SIGTERM must drain and exit 0, got {code:?}");
}

/// Lines of a JSON Lines file, each checked to carry `seq` = its line number.
fn log(path: &Path) -> Vec<String> {
    let text = fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<String> = text.lines().map(str::to_string).collect();
    for (i, l) in lines.iter().enumerate() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap_or_else(|e| panic!("line {i}: {e}: {l}"));
        assert_eq!(v["seq"], i as u64, "sequence numbers are continuous");
    }
    lines
}

fn frame_events(path: &Path) -> usize {
    fs::read_to_string(path).unwrap_or_default().lines().filter(|l| l.contains(r#""type":"frame","#)).count()
}

fn wait_for_frames(path: &Path, n: usize) {
    let start = Instant::now();
    while frame_events(path) < n {
        assert!(start.elapsed() < Duration::from_secs(60), "watch did not process {n} frames");
        std::thread::sleep(Duration::from_millis(20));
    }
}

struct Dirs {
    _tmp: tempfile::TempDir,
    root: PathBuf,
}

fn dirs() -> Dirs {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().to_path_buf();
    Dirs { _tmp: tmp, root }
}

#[test]
fn replay_killed_at_random_points_resumes_to_the_same_log() {
    let d = dirs();
    let seq = d.root.join("seq");
    write_frames(&seq, 90, 16);
    let s = seq.to_str().unwrap();
    let reference = d.root.join("reference.jsonl");
    let common = ["--set", "input.fps=150", "--set", "checkpoint.every=4", "--set", "events.frames=true"];
    let mut args = vec!["replay", s, "--events", reference.to_str().unwrap()];
    args.extend(common);
    assert!(spawn(&args).wait().unwrap().success());

    let mut rng = SplitMix64::new(2024);
    for trial in 0..3 {
        let events = d.root.join(format!("events{trial}.jsonl"));
        let state = d.root.join(format!("state{trial}.json"));
        let mut args =
            vec!["replay", s, "--realtime", "--events", events.to_str().unwrap(), "--state", state.to_str().unwrap()];
        args.extend(common);
        let mut kills = 0;
        loop {
            let mut child = spawn(&args);
            let wait = Duration::from_millis(40 + rng.below(160));
            std::thread::sleep(wait);
            match child.try_wait().unwrap() {
                Some(status) => {
                    assert!(status.success(), "{status:?}");
                    break;
                }
                None => {
                    child.kill().unwrap(); // SIGKILL
                    child.wait().unwrap();
                    kills += 1;
                }
            }
            assert!(kills < 100, "the replay never finished");
        }
        assert!(kills >= 1, "the test must actually interrupt the run");
        assert_eq!(log(&events), log(&reference), "trial {trial} after {kills} kills");
    }
}

#[test]
fn watch_killed_at_random_points_resumes_to_the_same_log() {
    let d = dirs();
    let dir = d.root.join("incoming");
    let n = 60;
    // Large enough that processing takes a few hundred milliseconds, so kills land mid-stream.
    write_frames(&dir, n, 48);
    let w = dir.to_str().unwrap();
    let common = ["--set", "checkpoint.every=3", "--set", "events.frames=true"];

    // Uninterrupted: process everything, then SIGTERM pauses with a final checkpoint.
    let reference = d.root.join("reference.jsonl");
    let ref_state = d.root.join("reference_state.json");
    let mut args = vec!["watch", w, "--events", reference.to_str().unwrap(), "--state", ref_state.to_str().unwrap()];
    args.extend(common);
    let mut child = spawn_watch(&args);
    wait_for_frames(&reference, n);
    terminate(&mut child);

    let events = d.root.join("events.jsonl");
    let state = d.root.join("state.json");
    let mut args = vec!["watch", w, "--events", events.to_str().unwrap(), "--state", state.to_str().unwrap()];
    args.extend(common);
    let mut rng = SplitMix64::new(7);
    let mut kills = 0;
    let mut mid_stream = 0;
    while kills < 6 && frame_events(&events) < n {
        let mut child = spawn(&args);
        std::thread::sleep(Duration::from_millis(30 + rng.below(150)));
        child.kill().unwrap();
        child.wait().unwrap();
        kills += 1;
        mid_stream += (frame_events(&events) < n) as usize;
    }
    let mut child = spawn_watch(&args);
    wait_for_frames(&events, n);
    terminate(&mut child);
    assert!(mid_stream >= 1, "no kill landed mid-stream ({kills} kills)");
    assert_eq!(log(&events), log(&reference), "after {kills} kills, {mid_stream} mid-stream");
}

#[test]
fn watch_and_replay_of_the_same_directory_give_the_same_events() {
    let d = dirs();
    let dir = d.root.join("frames");
    let n = 40;
    write_frames(&dir, n, 16);
    let w = dir.to_str().unwrap();
    let replayed = d.root.join("replay.jsonl");
    let watched = d.root.join("watch.jsonl");
    let opts = ["--set", "events.frames=true"];
    let mut args = vec!["replay", w, "--events", replayed.to_str().unwrap()];
    args.extend(opts);
    assert!(spawn(&args).wait().unwrap().success());
    let mut args = vec!["watch", w, "--events", watched.to_str().unwrap()];
    args.extend(opts);
    let mut child = spawn_watch(&args);
    wait_for_frames(&watched, n);
    terminate(&mut child);
    let (r, wl) = (log(&replayed), log(&watched));
    assert!(r.len() > n, "the replay emitted {} events", r.len());
    assert_eq!(wl, r, "watch and replay differ");
}

#[test]
fn a_state_from_another_recording_or_configuration_is_refused_until_restart() {
    let d = dirs();
    let (a, b) = (d.root.join("a"), d.root.join("b"));
    write_frames(&a, 12, 8);
    write_frames(&b, 12, 10);
    let state = d.root.join("state.bin");
    let events = d.root.join("events.jsonl");
    let run = |seq: &Path, extra: &[&str]| {
        let mut args = vec!["replay", seq.to_str().unwrap(), "--state", state.to_str().unwrap()];
        args.extend(["--events", events.to_str().unwrap()]);
        args.extend(extra);
        Command::new(BIN).args(&args).output().unwrap()
    };
    assert!(run(&a, &[]).status.success());
    let before = fs::read_to_string(&events).unwrap();
    let other = run(&b, &[]);
    let stderr = String::from_utf8_lossy(&other.stderr);
    assert!(!other.status.success(), "another recording must be refused");
    assert!(stderr.contains("another recording") && stderr.contains("--restart"), "{stderr}");
    assert_eq!(fs::read_to_string(&events).unwrap(), before, "a refused run writes nothing");
    let changed = run(&a, &["--set", "labels.tau=0.4"]);
    let stderr = String::from_utf8_lossy(&changed.stderr);
    assert!(!changed.status.success() && stderr.contains("another configuration"), "{stderr}");
    assert!(run(&b, &["--restart"]).status.success());
    assert_ne!(fs::read_to_string(&events).unwrap(), before);
}

#[test]
fn every_invalid_set_on_one_command_line_is_reported() {
    let out = Command::new(BIN)
        .args(["config", "--set", "segments.max_lag=-3", "--set", "ged.method=fast", "--set", "labels.tau=2"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    for key in ["segments.max_lag = -3", "ged.method = \"fast\"", "labels.tau"] {
        assert!(stderr.contains(key), "{key} missing from:\n{stderr}");
    }
    let ok = Command::new(BIN).args(["config", "--set", "preset=paper"]).output().unwrap();
    assert!(ok.status.success());
    let text = String::from_utf8_lossy(&ok.stdout);
    assert!(text.contains("preset = \"paper\"") && text.contains("[segments]"), "{text}");
}
