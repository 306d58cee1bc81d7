//! Regression tests of issue 11 (the attack run against the binary), one per item, each named after the
//! item it guards, in one place (as ripgrep keeps its own), plus the hostile-input corpus run: every
//! command on every file of `tests/data/hostile/` under a memory cap (`RLIMIT_AS`) and a timeout,
//! asserting no panic, no exit 101, no death by signal (an allocation beyond the cap aborts), a clear
//! error when the command fails, and an end in time.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime};

use strainmatch::config::{Config, InputSettings, WatchSettings};
use strainmatch::io::{ReadError, parse_obj, write_obj};
use strainmatch::mesh::Topology;
use strainmatch::sources::replay::ReplaySource;
use strainmatch::sources::watch::WatchSource;
use strainmatch::sources::{FakeClock, FrameSource, SourceError, SourceItem};

const BIN: &str = env!("CARGO_BIN_EXE_strainmatch");
/// Address-space cap of every hostile run (the attack's worst case used 13.6 GB).
const MEMORY_CAP: u64 = 1 << 30;
/// Wall-clock limit of every hostile run (the slow cases took minutes or never ended).
const TIME_LIMIT: Duration = Duration::from_secs(30);

fn hostile(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/hostile").join(name)
}

const QUAD: [[u32; 3]; 2] = [[0, 1, 2], [1, 3, 2]];

fn quad_obj(n: u64) -> Vec<u8> {
    let mut out = Vec::new();
    let p = vec![[n as f64 * 0.01, 0.0, 0.0], [1.0, 0.0, 0.5], [0.0, 1.0, 0.25], [1.0, 1.0, 0.125]];
    write_obj(&mut out, &p, &QUAD).unwrap();
    out
}

fn write_old(path: &Path, bytes: &[u8]) {
    std::fs::write(path, bytes).unwrap();
    let f = std::fs::File::options().write(true).open(path).unwrap();
    f.set_modified(SystemTime::now() - Duration::from_secs(60)).unwrap();
}

fn settings(settle: f64) -> WatchSettings {
    WatchSettings { settle, gap_timeout: 5.0, retries: 2 }
}

/// A synthetic sequence made by the binary (20 frames of a bending cylinder).
fn synth_sequence(dir: &Path, motion: &str) -> PathBuf {
    let out = dir.join(motion);
    let status = Command::new(BIN)
        .args(["synth", "motion", motion, "-o"])
        .arg(&out)
        .args(["--frames", "20", "--around", "8", "--rings", "9"])
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    out
}

/// A library built by the binary from two synthetic motions, as JSON.
fn library_json(dir: &Path) -> serde_json::Value {
    let a = synth_sequence(dir, "bend-middle");
    let b = synth_sequence(dir, "bend-two");
    let lib = dir.join("lib.json");
    let status =
        Command::new(BIN).args(["library", "build"]).arg(&a).arg(&b).arg("-o").arg(&lib).stderr(Stdio::null()).status();
    assert!(status.unwrap().success());
    serde_json::from_str(&std::fs::read_to_string(&lib).unwrap()).unwrap()
}

fn load_library(value: &serde_json::Value) -> Result<strainmatch::codebook::Codebook, String> {
    strainmatch::codebook::Codebook::from_json_str(&value.to_string()).map_err(|e| e.to_string())
}

// ---------------------------------------------------------------------------------------------------
// 1. watch takes files that are still being written
// ---------------------------------------------------------------------------------------------------

/// A writer pauses for three settle intervals in the middle of the first frame: the frame is taken only
/// after its close-after-write, whole (the attack got the topology of a half-written file).
#[cfg(target_os = "linux")]
#[test]
fn item1_watch_waits_for_close_after_write_not_for_a_pause() {
    let dir = tempfile::tempdir().unwrap();
    let shutdown = Arc::new(AtomicBool::new(false));
    let mut source =
        WatchSource::start(dir.path(), &InputSettings::default(), &settings(0.1), shutdown.clone(), None).unwrap();
    let path = dir.path().join("0000.obj");
    let bytes = quad_obj(0);
    let writer = std::thread::spawn(move || {
        let mut f = std::fs::File::create(&path).unwrap();
        f.write_all(&bytes[..bytes.len() / 2]).unwrap();
        f.flush().unwrap();
        std::thread::sleep(Duration::from_millis(400));
        f.write_all(&bytes[bytes.len() / 2..]).unwrap();
    });
    let item = source.next_item().unwrap();
    writer.join().unwrap();
    match item {
        SourceItem::Frame(f) => assert_eq!(f.positions.len(), 4, "the whole file was read"),
        other => panic!("expected the whole first frame, got {other:?}"),
    }
}

/// `shutil.copy` sets mode and times after the close; SIGTERM right after: every file is still drained.
#[cfg(target_os = "linux")]
#[test]
fn item1_metadata_change_after_close_does_not_uncomplete_and_shutdown_drains() {
    let dir = tempfile::tempdir().unwrap();
    let shutdown = Arc::new(AtomicBool::new(false));
    let mut source =
        WatchSource::start(dir.path(), &InputSettings::default(), &settings(5.0), shutdown.clone(), None).unwrap();
    for n in 0..5 {
        let path = dir.path().join(format!("{n:04}.obj"));
        std::fs::write(&path, quad_obj(n)).unwrap();
        let f = std::fs::File::options().write(true).open(&path).unwrap();
        f.set_modified(SystemTime::now() - Duration::from_secs(3600)).unwrap();
        drop(f);
        let mut perms = std::fs::metadata(&path).unwrap().permissions();
        perms.set_readonly(true);
        std::fs::set_permissions(&path, perms).unwrap();
    }
    std::thread::sleep(Duration::from_millis(100));
    shutdown.store(true, Ordering::SeqCst);
    let items: Vec<SourceItem> = std::iter::from_fn(|| source.next_item()).collect();
    let frames = items.iter().filter(|i| matches!(i, SourceItem::Frame(_))).count();
    assert_eq!(frames, 5, "{items:?}");
}

/// A file still open for writing at shutdown is named, not silently dropped.
#[cfg(target_os = "linux")]
#[test]
fn item1_shutdown_names_the_files_still_being_written() {
    let dir = tempfile::tempdir().unwrap();
    let shutdown = Arc::new(AtomicBool::new(false));
    let mut source =
        WatchSource::start(dir.path(), &InputSettings::default(), &settings(0.05), shutdown.clone(), None).unwrap();
    let path = dir.path().join("0000.obj");
    let mut f = std::fs::File::create(&path).unwrap();
    f.write_all(b"v 0 0 0\n").unwrap();
    f.flush().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    shutdown.store(true, Ordering::SeqCst);
    let items: Vec<SourceItem> = std::iter::from_fn(|| source.next_item()).collect();
    drop(f);
    assert!(
        matches!(items.as_slice(), [SourceItem::Error(SourceError::Incomplete { path: p, reason })]
            if p.ends_with("0000.obj") && reason.contains("still open")),
        "{items:?}"
    );
}

// ---------------------------------------------------------------------------------------------------
// 2. memory quadratic in the faces of one edge
// ---------------------------------------------------------------------------------------------------

#[test]
fn item2_a_non_manifold_fan_has_linear_adjacency() {
    let faces = vec![[0u32, 1, 2]; 20_000];
    let topo = Topology::new(3, faces).unwrap();
    let links: usize = (0..topo.triangle_count()).map(|t| topo.neighbours(t).len()).sum();
    assert_eq!(links, 2 * 20_000, "a ring: two neighbours per face");
}

// ---------------------------------------------------------------------------------------------------
// 3. the quarantine follows symlinks and overwrites
// ---------------------------------------------------------------------------------------------------

/// Runs a watch over `dir` with a fake clock until the first item (a bad file gets rejected).
fn watch_first_item(dir: &Path) -> SourceItem {
    let shutdown = Arc::new(AtomicBool::new(false));
    let clock = FakeClock::new();
    let mut source =
        WatchSource::start_with_clock(dir, &InputSettings::default(), &settings(0.1), shutdown, None, Box::new(clock))
            .unwrap();
    source.next_item().unwrap()
}

#[cfg(unix)]
#[test]
fn item3_quarantine_does_not_write_through_a_symlinked_note() {
    let dir = tempfile::tempdir().unwrap();
    let victim = dir.path().join("victim.txt");
    std::fs::write(&victim, "precious\n").unwrap();
    let w = dir.path().join("w");
    std::fs::create_dir_all(w.join("rejected")).unwrap();
    std::os::unix::fs::symlink(&victim, w.join("rejected/0000.obj.error.txt")).unwrap();
    write_old(&w.join("0000.obj"), b"v 1 2 x\n");
    let item = watch_first_item(&w);
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious\n");
    let SourceItem::Error(SourceError::Rejected { moved_to: Some(to), .. }) = &item else { panic!("{item:?}") };
    assert!(to.ends_with("rejected/0000.obj.1"), "{to}");
    assert!(std::fs::read_to_string(w.join("rejected/0000.obj.1.error.txt")).unwrap().contains("not a number"));
}

#[cfg(unix)]
#[test]
fn item3_quarantine_refuses_a_symlinked_rejected_directory() {
    let dir = tempfile::tempdir().unwrap();
    let other = dir.path().join("other");
    std::fs::create_dir(&other).unwrap();
    let w = dir.path().join("w");
    std::fs::create_dir(&w).unwrap();
    std::os::unix::fs::symlink(&other, w.join("rejected")).unwrap();
    write_old(&w.join("0000.obj"), b"v 1 2 x\n");
    let item = watch_first_item(&w);
    assert!(matches!(&item, SourceItem::Error(SourceError::Rejected { moved_to: None, .. })), "{item:?}");
    assert!(item_text(&item).contains("could not be moved aside"));
    assert_eq!(std::fs::read_dir(&other).unwrap().count(), 0, "nothing moved through the link");
    assert!(w.join("0000.obj").exists(), "the file stays where it was");
}

fn item_text(item: &SourceItem) -> String {
    match item {
        SourceItem::Error(e) => e.to_string(),
        other => format!("{other:?}"),
    }
}

#[test]
fn item3_quarantine_never_overwrites_an_earlier_rejected_file() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("rejected")).unwrap();
    std::fs::write(dir.path().join("rejected/0000.obj"), "earlier\n").unwrap();
    std::fs::write(dir.path().join("rejected/0000.obj.error.txt"), "late: earlier reason\n").unwrap();
    write_old(&dir.path().join("0000.obj"), b"v 1 2 x\n");
    let item = watch_first_item(dir.path());
    assert!(item_text(&item).contains("rejected/0000.obj.1"), "{item:?}");
    assert_eq!(std::fs::read_to_string(dir.path().join("rejected/0000.obj")).unwrap(), "earlier\n");
    assert_eq!(std::fs::read_to_string(dir.path().join("rejected/0000.obj.1")).unwrap(), "v 1 2 x\n");
}

#[test]
fn item3_a_stale_rejected_file_does_not_hide_a_new_one() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("rejected")).unwrap();
    write_old(&dir.path().join("rejected/0001.obj"), b"v x\n");
    std::fs::write(dir.path().join("rejected/0001.obj.error.txt"), "old reason\n").unwrap();
    for n in [0, 1, 2] {
        write_old(&dir.path().join(format!("{n:04}.obj")), &quad_obj(n));
    }
    let shutdown = Arc::new(AtomicBool::new(true));
    let mut source = WatchSource::start_with_clock(
        dir.path(),
        &InputSettings::default(),
        &settings(0.1),
        shutdown,
        None,
        Box::new(FakeClock::new()),
    )
    .unwrap();
    let items: Vec<SourceItem> = std::iter::from_fn(|| source.next_item()).collect();
    assert_eq!(items.len(), 3, "{items:?}");
    assert!(items.iter().all(|i| matches!(i, SourceItem::Frame(_))), "{items:?}");
    // Replay agrees: the file in the directory wins over the rejected one of its number.
    let replay = ReplaySource::open(dir.path(), &InputSettings::default(), None).unwrap();
    assert_eq!(replay.len(), 3);
}

// ---------------------------------------------------------------------------------------------------
// 4. the resampler holds a whole gap; resample.fps unbounded
// ---------------------------------------------------------------------------------------------------

#[test]
fn item4_resample_fps_has_an_upper_bound_and_max_gap_is_checked() {
    let err = Config::load(None, &["resample.fps=1e308".to_string()]).unwrap_err().to_string();
    assert!(err.contains("resample.fps"), "{err}");
    let err = Config::load(None, &["resample.max_gap=0".to_string()]).unwrap_err().to_string();
    assert!(err.contains("resample.max_gap"), "{err}");
    assert!(Config::load(None, &["resample.fps=1000".to_string()]).is_ok());
}

#[test]
fn item4_a_gap_beyond_max_gap_is_an_error_event_not_billions_of_frames() {
    let dir = tempfile::tempdir().unwrap();
    let g = dir.path().join("g");
    std::fs::create_dir(&g).unwrap();
    std::fs::write(g.join("0000.obj"), quad_obj(0)).unwrap();
    std::fs::write(g.join("0001.obj"), quad_obj(1)).unwrap();
    std::fs::write(g.join("99999999999.obj"), quad_obj(2)).unwrap();
    let events = dir.path().join("ev.jsonl");
    let out =
        capped(Command::new(BIN).arg("replay").arg(&g).arg("--events").arg(&events).args(["--set", "resample.fps=30"]));
    out.assert_clean("replay over a 3.3e9 s gap");
    let text = std::fs::read_to_string(&events).unwrap();
    assert!(text.contains("resample.max_gap"), "{text}");
}

// ---------------------------------------------------------------------------------------------------
// 5. absurd but valid library numbers
// ---------------------------------------------------------------------------------------------------

#[test]
fn item5_libraries_with_absurd_numbers_or_no_references_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let lib = library_json(dir.path());
    assert!(load_library(&lib).is_ok());
    let mut huge = lib.clone();
    huge["centres"][0][0] = serde_json::json!(1e308);
    assert!(load_library(&huge).unwrap_err().contains("centres[0][0]"));
    let mut none = lib.clone();
    none["references"] = serde_json::json!([]);
    assert!(load_library(&none).unwrap_err().contains("no references"));
    let mut variance = lib.clone();
    variance["settings"]["pca_variance"] = serde_json::json!(7.0);
    assert!(load_library(&variance).unwrap_err().contains("pca_variance"));
    let mut max_nodes = lib.clone();
    max_nodes["ged"]["exact_max_nodes"] = serde_json::json!(1_000_000);
    assert!(load_library(&max_nodes).unwrap_err().contains("exact_max_nodes"));
    let mut d_bar = lib.clone();
    d_bar["d_bar"] = serde_json::json!(-1.0);
    assert!(load_library(&d_bar).unwrap_err().contains("d_bar"));
}

/// `"ged": {"method": "exact"}` is accepted, but the exact search is bounded whatever the library says.
#[test]
fn item5_a_library_edited_to_exact_ged_stays_bounded() {
    let dir = tempfile::tempdir().unwrap();
    let mut lib = library_json(dir.path());
    lib["ged"]["method"] = serde_json::json!("exact");
    let path = dir.path().join("exact.json");
    std::fs::write(&path, lib.to_string()).unwrap();
    let src = dir.path().join("bend-middle");
    let events = dir.path().join("ev.jsonl");
    let out =
        capped(Command::new(BIN).arg("replay").arg(&src).arg("--library").arg(&path).arg("--events").arg(&events));
    out.assert_clean("replay with an exact-GED library");
    assert!(out.status == Some(0), "{out:?}");
}

// ---------------------------------------------------------------------------------------------------
// 6. blocking and unbounded reads
// ---------------------------------------------------------------------------------------------------

#[cfg(unix)]
#[test]
fn item6_symlinks_to_dev_zero_and_to_a_fifo_are_errors_not_endless_reads() {
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("seq");
    std::fs::create_dir(&seq).unwrap();
    std::fs::write(seq.join("0000.obj"), quad_obj(0)).unwrap();
    std::os::unix::fs::symlink("/dev/zero", seq.join("0001.obj")).unwrap();
    let fifo = dir.path().join("fifo");
    let c = std::ffi::CString::new(fifo.as_os_str().as_encoded_bytes()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
    std::os::unix::fs::symlink(&fifo, seq.join("0002.obj")).unwrap();
    std::fs::write(seq.join("0003.obj"), quad_obj(3)).unwrap();
    let start = Instant::now();
    let mut replay = ReplaySource::open(&seq, &InputSettings::default(), None).unwrap();
    let items: Vec<SourceItem> = std::iter::from_fn(|| replay.next_item()).collect();
    assert!(start.elapsed() < Duration::from_secs(10));
    assert_eq!(items.len(), 4);
    for bad in &items[1..3] {
        assert!(item_text(bad).contains("not a regular file"), "{bad:?}");
    }
    assert!(matches!(items[3], SourceItem::Frame(_)));
}

// ---------------------------------------------------------------------------------------------------
// 7. silent or misleading results
// ---------------------------------------------------------------------------------------------------

#[test]
fn item7_an_obj_cut_inside_the_last_z_is_refused() {
    let err = parse_obj(&std::fs::read(hostile("truncated_z.obj")).unwrap(), "t.obj").unwrap_err();
    assert!(matches!(err, ReadError::Line { line: 3, .. }), "{err}");
    assert!(err.to_string().contains("truncated"), "{err}");
}

#[test]
fn item7_a_byte_order_mark_keeps_line_one() {
    let m = parse_obj(&std::fs::read(hostile("bom.obj")).unwrap(), "bom.obj").unwrap();
    assert_eq!(m.positions.len(), 3);
    assert_eq!(m.faces, vec![[0, 1, 2]]);
}

#[test]
fn item7_bvh_errors_name_the_real_problem() {
    let parse = |name: &str| {
        let text = std::fs::read_to_string(hostile(name)).unwrap();
        strainmatch::motion::bvh::parse_bvh(&text, name).unwrap_err().to_string()
    };
    let offset = parse("bvh_offset_1e300.bvh");
    assert!(offset.contains("OFFSET x = 1e300 is out of range"), "{offset}");
    let channels = parse("bvh_channels_99.bvh");
    assert!(channels.contains("CHANNELS 99"), "{channels}");
}

#[test]
fn item7_a_first_frame_without_faces_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let w = dir.path().join("w");
    std::fs::create_dir(&w).unwrap();
    write_old(&w.join("0000.obj"), &std::fs::read(hostile("no_faces.obj")).unwrap());
    let out = capped(Command::new(BIN).arg("replay").arg(&w).args(["--events", "/dev/null"]));
    out.assert_clean("replay of a first frame without faces");
    assert!(out.stderr.contains("0000.obj") && out.stderr.contains("no faces"), "{}", out.stderr);
}

#[cfg(unix)]
#[test]
fn item7_watch_reads_symlinked_frames_present_at_start_like_replay() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    let w = dir.path().join("w");
    std::fs::create_dir(&store).unwrap();
    std::fs::create_dir(&w).unwrap();
    for n in 0..3 {
        write_old(&store.join(format!("{n:04}.obj")), &quad_obj(n));
        std::os::unix::fs::symlink(store.join(format!("{n:04}.obj")), w.join(format!("{n:04}.obj"))).unwrap();
    }
    let shutdown = Arc::new(AtomicBool::new(true));
    let mut source = WatchSource::start(&w, &InputSettings::default(), &settings(0.1), shutdown, None).unwrap();
    let watched: Vec<SourceItem> = std::iter::from_fn(|| source.next_item()).collect();
    let mut replay = ReplaySource::open(&w, &InputSettings::default(), None).unwrap();
    let replayed: Vec<SourceItem> = std::iter::from_fn(|| replay.next_item()).collect();
    assert_eq!(watched.len(), 3);
    assert_eq!(watched, replayed);
}

#[test]
fn item7_library_show_escapes_reference_names() {
    let dir = tempfile::tempdir().unwrap();
    let mut lib = library_json(dir.path());
    lib["references"][0]["name"] = serde_json::json!("evil\u{1b}[2J\nname");
    let path = dir.path().join("evil.json");
    std::fs::write(&path, lib.to_string()).unwrap();
    let out = Command::new(BIN).args(["library", "show"]).arg(&path).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success());
    assert!(!stdout.contains('\u{1b}'), "{stdout}");
    assert!(stdout.contains("evil\\u{1b}[2J\\nname"), "{stdout}");
}

// ---------------------------------------------------------------------------------------------------
// The hostile corpus: every command on every file, capped.
// ---------------------------------------------------------------------------------------------------

/// What a capped run gave.
#[derive(Debug)]
struct Outcome {
    what: String,
    /// Exit code; `None` when killed by a signal (or by the timeout).
    status: Option<i32>,
    stderr: String,
    elapsed: Duration,
    timed_out: bool,
}

impl Outcome {
    /// No panic, no exit 101, no death by signal (out of memory aborts), in time, and a failure says why.
    fn assert_clean(&self, case: &str) {
        assert!(!self.timed_out, "{case}: {} did not end within {TIME_LIMIT:?}", self.what);
        assert!(!self.stderr.contains("panicked"), "{case}: {} panicked: {}", self.what, self.stderr);
        assert_ne!(self.status, Some(101), "{case}: {} exited 101: {}", self.what, self.stderr);
        assert!(self.status.is_some(), "{case}: {} was killed by a signal: {}", self.what, self.stderr);
        if self.status == Some(strainmatch::report::EXIT_SKIPPED) {
            // Finished with frames skipped: each was a warning (README, "Errors and exit codes").
            assert!(
                self.stderr.contains("warning"),
                "{case}: {} exited 3 without a warning: {}",
                self.what,
                self.stderr
            );
        } else if self.status != Some(0) {
            assert!(
                self.stderr.contains("error"),
                "{case}: {} failed without a clear error: {}",
                self.what,
                self.stderr
            );
        }
    }
}

/// Runs `cmd` under `RLIMIT_AS = MEMORY_CAP` and `TIME_LIMIT`.
fn capped(cmd: &mut Command) -> Outcome {
    use std::os::unix::process::CommandExt;
    let what = format!("{cmd:?}");
    // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            let limit = libc::rlimit { rlim_cur: MEMORY_CAP as libc::rlim_t, rlim_max: MEMORY_CAP as libc::rlim_t };
            if libc::setrlimit(libc::RLIMIT_AS, &limit) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let stderr_file = tempfile::NamedTempFile::new().unwrap();
    let start = Instant::now();
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(stderr_file.reopen().unwrap())
        .env("RUST_BACKTRACE", "0")
        .spawn()
        .unwrap();
    let mut timed_out = false;
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > TIME_LIMIT {
            timed_out = true;
            child.kill().unwrap();
            break child.wait().unwrap();
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let elapsed = start.elapsed();
    let stderr = std::fs::read_to_string(stderr_file.path()).unwrap_or_default();
    Outcome { what, status: status.code(), stderr, elapsed, timed_out }
}

/// A sequence directory whose frames are `file` twice (numbered 0 and 1).
fn sequence_of(dir: &Path, file: &Path) -> PathBuf {
    let seq = dir.join(format!("seq_{}", file.file_stem().unwrap().to_string_lossy()));
    std::fs::create_dir_all(&seq).unwrap();
    let ext = file.extension().unwrap().to_string_lossy().into_owned();
    for n in 0..2 {
        std::fs::copy(file, seq.join(format!("{n:04}.{ext}"))).unwrap();
    }
    seq
}

#[cfg(unix)]
#[test]
fn hostile_corpus_every_command_on_every_file_is_bounded_and_clear() {
    let dir = tempfile::tempdir().unwrap();
    let mut files: Vec<PathBuf> = std::fs::read_dir(hostile(""))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e != "md"))
        .collect();
    files.sort();
    assert!(files.len() >= 15, "the corpus is in tests/data/hostile/");
    // A 200,000-vertex polygon (the attack's 2M one, scaled to the cap).
    let mut polygon = String::new();
    for i in 0..200_000 {
        let a = i as f64 * 1e-5;
        polygon.push_str(&format!("v {} {} 0\n", a.cos(), a.sin()));
    }
    polygon.push('f');
    for i in 1..=200_000 {
        polygon.push_str(&format!(" {i}"));
    }
    polygon.push('\n');
    let big = dir.path().join("polygon_200k.obj");
    std::fs::write(&big, polygon).unwrap();
    files.push(big);
    let mut slowest = (Duration::ZERO, String::new());
    for file in &files {
        let ext = file.extension().unwrap().to_string_lossy().into_owned();
        let name = file.file_name().unwrap().to_string_lossy().into_owned();
        let out_dir = dir.path().join(format!("out_{name}"));
        let mut runs: Vec<Command> = Vec::new();
        match ext.as_str() {
            "obj" | "ply" => {
                let seq = sequence_of(dir.path(), file);
                let mut segment = Command::new(BIN);
                segment.arg("segment").arg(&seq);
                let mut replay = Command::new(BIN);
                replay.arg("replay").arg(&seq).arg("--events").arg(out_dir.with_extension("jsonl"));
                let mut resampled = Command::new(BIN);
                resampled.arg("replay").arg(&seq).args(["--events", "/dev/null", "--set", "resample.fps=1000"]);
                runs.extend([segment, replay, resampled]);
            }
            "pc2" => {
                let pc2_dir = dir.path().join(format!("pc2_{name}"));
                std::fs::create_dir_all(&pc2_dir).unwrap();
                std::fs::copy(file, pc2_dir.join("anim.pc2")).unwrap();
                std::fs::write(pc2_dir.join("anim.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
                let mut replay = Command::new(BIN);
                replay.arg("replay").arg(pc2_dir.join("anim.pc2")).args(["--events", "/dev/null"]);
                let mut segment = Command::new(BIN);
                segment.arg("segment").arg(pc2_dir.join("anim.pc2"));
                runs.extend([replay, segment]);
            }
            "bvh" => {
                let mut skin = Command::new(BIN);
                skin.args(["synth", "skin", "--bvh"]).arg(file).arg("-o").arg(&out_dir);
                runs.push(skin);
            }
            other => panic!("{name}: no commands for .{other} files"),
        }
        for mut cmd in runs {
            let out = capped(&mut cmd);
            out.assert_clean(&name);
            if out.elapsed > slowest.0 {
                slowest = (out.elapsed, out.what.clone());
            }
        }
    }
    eprintln!("slowest hostile run: {:?} for {}", slowest.0, slowest.1);
}

#[cfg(unix)]
#[test]
fn hostile_libraries_are_refused_clearly_by_every_command() {
    let dir = tempfile::tempdir().unwrap();
    let lib = library_json(dir.path());
    let src = dir.path().join("bend-middle");
    let mut cases: Vec<(&str, serde_json::Value)> = Vec::new();
    let mut huge = lib.clone();
    huge["centres"][0][0] = serde_json::json!(1e308);
    cases.push(("huge centres", huge));
    let mut none = lib.clone();
    none["references"] = serde_json::json!([]);
    cases.push(("no references", none));
    let mut nan_like = lib.clone();
    nan_like["pca"]["basis"][0][0] = serde_json::json!(1e300);
    cases.push(("non-unit basis", nan_like));
    let mut exact = lib.clone();
    exact["ged"] = serde_json::json!({"method": "exact"});
    cases.push(("exact GED", exact));
    for (case, value) in cases {
        let path = dir.path().join("hostile.json");
        std::fs::write(&path, value.to_string()).unwrap();
        let mut show = Command::new(BIN);
        show.args(["library", "show"]).arg(&path);
        let mut replay = Command::new(BIN);
        replay.arg("replay").arg(&src).arg("--library").arg(&path).args(["--events", "/dev/null"]);
        for mut cmd in [show, replay] {
            capped(&mut cmd).assert_clean(case);
        }
    }
}
