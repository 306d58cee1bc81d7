//! Many live streams through the real binary: `replay A B C --events-dir D` at 1 and 2 workers gives, per
//! stream, the byte-identical log of that stream replayed alone; so does matching against a library whose
//! references are sharded across 2 and 3 worker threads and across 2 processes over localhost; with
//! `--state-dir`, killed with SIGKILL and restarted, every stream's log equals the uninterrupted one, also
//! when one process of a cluster is killed (its peer stops within a bounded time with a clear error, and
//! the restarted cluster resumes from the checkpoints); a state directory made with another cluster shape
//! is refused with a clear error; `watch` of several directories (or of a directory of stream
//! directories) gives each stream the log of its replay alone.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

mod support;
use support::{free_ports, wait_bounded};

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

/// A library of the recordings and two more motions (so that each of 2 or 3 shards holds references).
fn library(root: &Path, seqs: &[PathBuf]) -> PathBuf {
    let mut refs: Vec<PathBuf> = seqs.to_vec();
    for (name, kind) in [("middle", MotionKind::BendMiddle), ("rigid", MotionKind::Rigid)] {
        let params = MotionParams { frames: 30, speed: 2.0, around: 10, rings: 21, ..Default::default() };
        let seq = generate(kind, &params);
        let dir = root.join("refs").join(name);
        strainmatch::io::write_obj_frames(&dir, &seq.faces, &seq.frames).unwrap();
        refs.push(dir);
    }
    let lib = root.join("lib.json");
    let mut args = vec!["library", "build"];
    args.extend(refs.iter().map(|p| s(p)));
    args.extend(["-o", s(&lib)]);
    ok(&args);
    lib
}

/// Each recording replayed alone, matched against `lib`, into `root/alone-lib/NAME.jsonl`.
fn alone_matched(root: &Path, seqs: &[PathBuf], lib: &Path) -> Vec<Vec<u8>> {
    let dir = root.join("alone-lib");
    fs::create_dir_all(&dir).unwrap();
    seqs.iter()
        .map(|seq| {
            let out = dir.join(format!("{}.jsonl", seq.file_name().unwrap().to_str().unwrap()));
            let mut args = vec!["replay", s(seq), "-o", s(&out), "--library", s(lib)];
            args.extend(COMMON);
            ok(&args);
            let bytes = fs::read(&out).unwrap();
            assert!(String::from_utf8_lossy(&bytes).contains(r#""type":"match""#), "the log has matches");
            bytes
        })
        .collect()
}

/// Starts process `process` of a 2-process cluster described by `hosts`, running `args`.
fn spawn_process(args: &[&str], hosts: &Path, process: usize) -> Child {
    Command::new(BIN)
        .args(args)
        .args(["--processes", "2", "--process", &process.to_string(), "--hostfile", s(hosts)])
        .args(["--connect-timeout", "20"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Runs `args` as a cluster of 2 processes on fresh ports (host file in `dir`); both must succeed within a
/// minute.
fn run_two_processes(args: &[&str], dir: &Path) {
    let hosts = hostfile(dir);
    let children: Vec<Child> = (0..2).map(|p| spawn_process(args, &hosts, p)).collect();
    for child in children {
        let o = wait_bounded(child, Duration::from_secs(60));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
}

fn hostfile(dir: &Path) -> PathBuf {
    let hosts = dir.join("hosts");
    fs::write(&hosts, free_ports(2).iter().map(|p| format!("127.0.0.1:{p}\n")).collect::<String>()).unwrap();
    hosts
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
fn sharded_references_on_two_and_three_workers_and_two_processes_give_each_stream_its_log_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let seqs = recordings(tmp.path(), 30, 10);
    let lib = library(tmp.path(), &seqs);
    let reference = alone_matched(tmp.path(), &seqs, &lib);
    for workers in ["2", "3"] {
        let events = tmp.path().join(format!("events-{workers}"));
        let mut args = vec!["replay"];
        args.extend(seqs.iter().map(|p| s(p)));
        args.extend(["--library", s(&lib), "--events-dir", s(&events), "--workers", workers]);
        args.extend(COMMON);
        let o = run(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        // The references were sharded: every worker answered the others.
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(stderr.matches("answer bytes").count(), workers.parse::<usize>().unwrap(), "{stderr}");
        assert_eq!(logs(&events, &seqs), reference, "{workers} workers");
    }
    // One stream alone on 2 workers: its references are split all the same.
    let events = tmp.path().join("events-one");
    let mut args = vec!["replay", s(&seqs[1]), "--library", s(&lib), "--events-dir", s(&events), "--workers", "2"];
    args.extend(COMMON);
    ok(&args);
    assert_eq!(logs(&events, &seqs[1..2]), reference[1..2]);
    // Two processes over localhost, each writing the logs of its own streams into the same directory.
    let events = tmp.path().join("events-2p");
    let mut args = vec!["replay"];
    args.extend(seqs.iter().map(|p| s(p)));
    args.extend(["--library", s(&lib), "--events-dir", s(&events)]);
    args.extend(COMMON);
    run_two_processes(&args, tmp.path());
    assert_eq!(logs(&events, &seqs), reference, "2 processes");
}

#[test]
fn a_killed_process_stops_its_peer_and_the_restarted_cluster_resumes_every_log() {
    let tmp = tempfile::tempdir().unwrap();
    let seqs = recordings(tmp.path(), 40, 12);
    let lib = library(tmp.path(), &seqs);
    let reference = alone_matched(tmp.path(), &seqs, &lib);
    let events = tmp.path().join("events");
    let state = tmp.path().join("state");
    let mut args = vec!["replay", "--realtime"];
    args.extend(seqs.iter().map(|p| s(p)));
    args.extend(["--library", s(&lib), "--events-dir", s(&events), "--state-dir", s(&state)]);
    args.extend(COMMON);
    let mut rng = SplitMix64::new(5);
    let (mut partial, mut lost) = (0, 0);
    for round in 0..2 {
        let hosts = hostfile(tmp.path());
        let mut children: Vec<Child> = (0..2).map(|p| spawn_process(&args, &hosts, p)).collect();
        // At 30 frames per second the streams take 1.3 to 1.8 s: kill one process in the middle.
        std::thread::sleep(Duration::from_millis(500 + rng.below(600)));
        let victim = round % 2;
        children[victim].kill().unwrap();
        children[victim].wait().unwrap();
        let survivor = children.remove(1 - victim);
        let o = wait_bounded(survivor, Duration::from_secs(20));
        let stderr = String::from_utf8_lossy(&o.stderr);
        if !o.status.success() {
            lost += 1;
            assert!(stderr.contains("lost a peer process") && stderr.contains("resume"), "{stderr}");
            assert!(!stderr.contains("panicked"), "a clear error, not panics: {stderr}");
        }
        let now = logs(&events, &seqs);
        partial += now.iter().zip(&reference).any(|(a, b)| a.len() < b.len()) as usize;
    }
    assert!(partial >= 1, "no kill landed mid-stream");
    assert!(lost >= 1, "the survivor never noticed its lost peer");
    run_two_processes(&args, tmp.path());
    assert_eq!(logs(&events, &seqs), reference, "after {partial} mid-stream kills");
}

#[test]
fn streams_killed_and_restarted_from_their_state_directory_give_the_uninterrupted_logs() {
    let tmp = tempfile::tempdir().unwrap();
    // Large enough that the run takes a few hundred milliseconds, so that kills land mid-stream.
    let seqs = recordings(tmp.path(), 50, 32);
    let lib = library(tmp.path(), &seqs);
    let reference = alone_matched(tmp.path(), &seqs, &lib);
    let events = tmp.path().join("events");
    let state = tmp.path().join("state");
    let mut args = vec!["replay", "--library", s(&lib)];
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
    watch_until_every_frame_then_stop(&args, &events, &seqs, &reference);
}

#[test]
fn watching_a_directory_of_stream_directories_on_sharded_references_gives_each_stream_its_replay_log() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("stations");
    let seqs = recordings(&root, 20, 8);
    // Neither a hidden directory nor a file is a stream.
    fs::create_dir_all(root.join(".cache")).unwrap();
    fs::write(root.join("notes.txt"), "not a stream").unwrap();
    let lib = library(tmp.path(), &seqs);
    let reference = alone_matched(tmp.path(), &seqs, &lib);
    let events = tmp.path().join("events");
    let mut args = vec!["watch", "--streams-in", s(&root), "--library", s(&lib)];
    args.extend(["--events-dir", s(&events), "--workers", "2"]);
    args.extend(COMMON);
    // The streams go in name order: both, twist, bend... whatever the order, each log is its stream's.
    watch_until_every_frame_then_stop(&args, &events, &seqs, &reference);
    let empty = tmp.path().join("empty");
    fs::create_dir_all(&empty).unwrap();
    let o = run(&["watch", "--streams-in", s(&empty), "--events-dir", s(&events)]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("no stream directory"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Runs `watch` with `args` until every stream's log has the frames of `reference`, stops it with SIGTERM,
/// and compares the logs.
fn watch_until_every_frame_then_stop(args: &[&str], events: &Path, seqs: &[PathBuf], reference: &[Vec<u8>]) {
    let mut child = Command::new(BIN).args(args).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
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
    while logs(events, seqs).iter().zip(reference).any(|(a, b)| frame_events(a) < frame_events(b)) {
        assert!(start.elapsed() < Duration::from_secs(60), "watch did not process every frame");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap().success());
    assert!(child.wait().unwrap().success(), "SIGTERM drains every stream and exits 0");
    assert_eq!(logs(events, seqs), reference);
}
