//! Many live streams through the real binary: `replay A B C --events-dir D` at 1 and 2 workers gives, per
//! stream, the byte-identical log of that stream replayed alone; with `--state-dir`, killed with SIGKILL
//! and restarted, every stream's log equals the uninterrupted one; and a state directory made with another
//! cluster shape is refused with a clear error; `watch` of several directories gives each stream the log
//! of its replay alone.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use strainmatch::rng::SplitMix64;
use strainmatch::synth::{MotionKind, MotionParams, generate};

const BIN: &str = env!("CARGO_BIN_EXE_strainmatch");

/// Checkpoints often, and frame events in the log, so that logs are long and kills land between saves.
const COMMON: [&str; 4] = ["--set", "checkpoint.every=3", "--set", "events.frames=true"];

/// Three recordings of different motions (and sizes), named `bend`, `twist` and `both` by their folders.
fn recordings(root: &Path, frames: usize, around: usize) -> Vec<PathBuf> {
    let kinds = [("bend", MotionKind::BendTwo), ("twist", MotionKind::Twist), ("both", MotionKind::BendBoth)];
    kinds
        .iter()
        .enumerate()
        .map(|(i, (name, kind))| {
            let around = around + 4 * i;
            let params = MotionParams {
                frames: frames + 5 * i,
                speed: 3.0,
                around,
                rings: 2 * around + 1,
                ..Default::default()
            };
            let seq = generate(*kind, &params);
            let dir = root.join(name);
            strainmatch::io::write_obj_frames(&dir, &seq.faces, &seq.frames).unwrap();
            dir
        })
        .collect()
}

fn run(args: &[&str]) -> Output {
    Command::new(BIN).args(args).stdin(Stdio::null()).output().unwrap()
}

fn ok(args: &[&str]) {
    let o = run(args);
    assert!(o.status.success(), "{args:?} failed: {}", String::from_utf8_lossy(&o.stderr));
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Each recording replayed alone into `root/alone/NAME.jsonl`; the bytes of each log.
fn alone(root: &Path, seqs: &[PathBuf]) -> Vec<Vec<u8>> {
    let dir = root.join("alone");
    fs::create_dir_all(&dir).unwrap();
    seqs.iter()
        .map(|seq| {
            let out = dir.join(format!("{}.jsonl", seq.file_name().unwrap().to_str().unwrap()));
            let mut args = vec!["replay", s(seq), "-o", s(&out)];
            args.extend(COMMON);
            ok(&args);
            let bytes = fs::read(&out).unwrap();
            assert!(bytes.len() > 1000, "a real log, not an empty one");
            bytes
        })
        .collect()
}

fn logs(dir: &Path, seqs: &[PathBuf]) -> Vec<Vec<u8>> {
    seqs.iter()
        .map(|seq| {
            fs::read(dir.join(format!("{}.jsonl", seq.file_name().unwrap().to_str().unwrap()))).unwrap_or_default()
        })
        .collect()
}

#[test]
fn several_streams_at_one_and_two_workers_give_each_stream_its_log_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let seqs = recordings(tmp.path(), 30, 10);
    let reference = alone(tmp.path(), &seqs);
    for workers in ["1", "2"] {
        let events = tmp.path().join(format!("events-{workers}"));
        let mut args = vec!["replay"];
        args.extend(seqs.iter().map(|p| s(p)));
        args.extend(["--events-dir", s(&events), "--workers", workers]);
        args.extend(COMMON);
        ok(&args);
        assert_eq!(logs(&events, &seqs), reference, "{workers} worker(s)");
    }
    // Several streams need a directory for their logs.
    let o = run(&["replay", s(&seqs[0]), s(&seqs[1])]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--events-dir"), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn streams_killed_and_restarted_from_their_state_directory_give_the_uninterrupted_logs() {
    let tmp = tempfile::tempdir().unwrap();
    // Large enough that the run takes a few hundred milliseconds, so that kills land mid-stream.
    let seqs = recordings(tmp.path(), 50, 32);
    let reference = alone(tmp.path(), &seqs);
    let events = tmp.path().join("events");
    let state = tmp.path().join("state");
    let mut args = vec!["replay"];
    args.extend(seqs.iter().map(|p| s(p)));
    args.extend(["--events-dir", s(&events), "--state-dir", s(&state), "--workers", "2"]);
    args.extend(COMMON);
    let mut rng = SplitMix64::new(11);
    let mut mid_stream = 0;
    for _ in 0..5 {
        let mut child = Command::new(BIN).args(&args).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
        std::thread::sleep(Duration::from_millis(60 + rng.below(250)));
        child.kill().unwrap();
        child.wait().unwrap();
        let now = logs(&events, &seqs);
        mid_stream += now.iter().zip(&reference).any(|(a, b)| a.len() < b.len() && !a.is_empty()) as usize;
    }
    ok(&args);
    assert!(mid_stream >= 1, "no kill landed mid-stream");
    assert_eq!(logs(&events, &seqs), reference, "after kills, {mid_stream} mid-stream");
    assert!(state.join("bend.state").is_file() && state.join("cluster-shape.txt").is_file());
}

#[test]
fn a_state_directory_made_with_another_shape_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let seqs = recordings(tmp.path(), 12, 6);
    let events = tmp.path().join("events");
    let state = tmp.path().join("state");
    let with = |workers: &'static str, extra: &[&'static str]| {
        let mut args: Vec<String> = vec!["replay".into()];
        args.extend(seqs.iter().map(|p| s(p).to_string()));
        for a in ["--events-dir", s(&events), "--state-dir", s(&state), "--workers", workers] {
            args.push(a.to_string());
        }
        args.extend(extra.iter().map(|a| a.to_string()));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        run(&args)
    };
    assert!(with("2", &[]).status.success());
    let refused = with("1", &[]);
    let err = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(1), "{err}");
    assert!(err.contains("another cluster shape") && err.contains("workers 2") && err.contains("workers 1"), "{err}");
    assert!(err.contains("--restart"), "{err}");
    assert!(with("1", &["--restart"]).status.success());
    assert!(with("1", &[]).status.success(), "the shape written by --restart is accepted");
}

fn frame_events(bytes: &[u8]) -> usize {
    String::from_utf8_lossy(bytes).lines().filter(|l| l.contains(r#""type":"frame","#)).count()
}

#[test]
fn watching_several_directories_gives_each_stream_its_replay_log() {
    let tmp = tempfile::tempdir().unwrap();
    let seqs = recordings(tmp.path(), 20, 8);
    let reference = alone(tmp.path(), &seqs);
    let events = tmp.path().join("events");
    let mut args = vec!["watch"];
    args.extend(seqs.iter().map(|p| s(p)));
    args.extend(["--events-dir", s(&events), "--workers", "2"]);
    args.extend(COMMON);
    let mut child = Command::new(BIN).args(&args).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    let stderr = child.stderr.take().unwrap();
    let mut lines = std::io::BufRead::lines(std::io::BufReader::new(stderr));
    let mut watching = 0;
    while watching < seqs.len() {
        match lines.next() {
            Some(Ok(l)) => watching += l.starts_with("watching ") as usize,
            other => panic!("watch ended before watching every directory: {other:?}"),
        }
    }
    std::thread::spawn(move || for _ in lines {});
    let start = std::time::Instant::now();
    while logs(&events, &seqs).iter().zip(&reference).any(|(a, b)| frame_events(a) < frame_events(b)) {
        assert!(start.elapsed() < Duration::from_secs(60), "watch did not process every frame");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap().success());
    assert!(child.wait().unwrap().success(), "SIGTERM drains every stream and exits 0");
    assert_eq!(logs(&events, &seqs), reference);
}
