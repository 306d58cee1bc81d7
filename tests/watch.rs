//! Directory watch tests: a writer thread that writes frames slowly, in pieces, out of order, through a
//! rename, plus one corrupt file; gaps reported after the (fake-clock) timeout; late files; resuming with
//! the positions of files rejected earlier; and replay of the watched directory numbering frames alike.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime};

use strainmatch::config::{InputSettings, WatchSettings};
use strainmatch::io::write_obj;
use strainmatch::math::Vec3;
use strainmatch::sources::replay::ReplaySource;
use strainmatch::sources::watch::WatchSource;
use strainmatch::sources::{FakeClock, FrameSource, SourceError, SourceItem};

const FACES: [[u32; 3]; 2] = [[0, 1, 2], [1, 3, 2]];

/// Frame `n`: a quad whose first vertex carries `n` (so every frame is recognisable).
fn positions(n: u64) -> Vec<Vec3> {
    vec![[n as f64, 0.0, 0.0], [1.0, 0.0, 0.5], [0.0, 1.0, 0.25], [1.0, 1.0, 0.125]]
}

fn obj_bytes(n: u64) -> Vec<u8> {
    let mut out = Vec::new();
    write_obj(&mut out, &positions(n), &FACES).unwrap();
    out
}

fn name(n: u64) -> String {
    format!("frame_{n:04}.obj")
}

/// Writes a file that looks finished long ago (so the watcher takes it at start without settling).
fn write_old(dir: &Path, file: &str, bytes: &[u8]) {
    let path = dir.join(file);
    std::fs::write(&path, bytes).unwrap();
    let f = std::fs::File::options().write(true).open(&path).unwrap();
    f.set_modified(SystemTime::now() - Duration::from_secs(60)).unwrap();
}

/// Writes `bytes` to `path` in three pieces through one handle, pausing between them.
fn write_slowly(path: &Path, bytes: &[u8], pause: Duration) {
    let mut f = std::fs::File::create(path).unwrap();
    let third = bytes.len() / 3;
    for piece in [&bytes[..third], &bytes[third..2 * third], &bytes[2 * third..]] {
        f.write_all(piece).unwrap();
        f.flush().unwrap();
        std::thread::sleep(pause);
    }
}

fn describe(item: &SourceItem) -> String {
    match item {
        SourceItem::Frame(f) => format!("frame {} n={} t={}", f.index, f.positions[0][0], f.time),
        SourceItem::Error(e) => format!("error {:?}", e.index()),
        SourceItem::Gap { after_number, missing } => format!("gap after {after_number} {missing:?}"),
    }
}

#[test]
fn slow_out_of_order_writer_with_a_corrupt_file() {
    let dir = tempfile::tempdir().unwrap();
    let root: PathBuf = dir.path().to_path_buf();
    // Present at start, one of them still "fresh" so that it goes through the size-stability fallback.
    write_old(&root, &name(0), &obj_bytes(0));
    std::fs::write(root.join(name(1)), obj_bytes(1)).unwrap();
    let input = InputSettings { fps: 10.0, ..InputSettings::default() };
    let settings = WatchSettings { gap_timeout: 20.0, settle: 0.2, retries: 2 };
    let shutdown = Arc::new(AtomicBool::new(false));
    let mut source = WatchSource::start(&root, &input, &settings, shutdown.clone(), None).unwrap();

    let writer_root = root.clone();
    let writer = std::thread::spawn(move || {
        let pause = Duration::from_millis(40);
        for n in [3u64, 2, 4, 6, 5, 7, 9, 8] {
            let path = writer_root.join(name(n));
            match n {
                6 => {
                    // Written under a temporary name, then renamed into place.
                    let tmp = writer_root.join("frame_0006.obj.part");
                    write_slowly(&tmp, &obj_bytes(6), pause);
                    std::fs::rename(&tmp, &path).unwrap();
                }
                7 => write_slowly(&path, b"v 0 0 0\nv 1 0 zero\n", pause),
                _ => write_slowly(&path, &obj_bytes(n), pause),
            }
        }
    });
    // A watchdog so that a bug ends the test instead of hanging it.
    let stop = shutdown.clone();
    let watchdog_done = Arc::new(AtomicBool::new(false));
    let done = watchdog_done.clone();
    std::thread::spawn(move || {
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(30) && !done.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(50));
        }
        stop.store(true, Ordering::SeqCst);
    });

    let mut items = Vec::new();
    while items.len() < 10 {
        match source.next_item() {
            Some(item) => items.push(item),
            None => break,
        }
    }
    watchdog_done.store(true, Ordering::SeqCst);
    writer.join().unwrap();
    shutdown.store(true, Ordering::SeqCst);
    assert_eq!(source.next_item(), None, "nothing after shutdown");

    let got: Vec<String> = items.iter().map(describe).collect();
    let want: Vec<String> = (0..10u64)
        .map(|n| if n == 7 { "error Some(7)".to_string() } else { format!("frame {n} n={n} t={}", n as f64 / 10.0) })
        .collect();
    assert_eq!(got, want);
    for item in &items {
        if let SourceItem::Frame(f) = item {
            assert_eq!(f.faces.as_deref(), Some(&FACES.to_vec()));
            assert_eq!(f.positions, positions(f.index));
        }
    }
    let SourceItem::Error(SourceError::Rejected { error, attempts, moved_to, .. }) = &items[7] else {
        panic!("{:?}", items[7])
    };
    assert_eq!(*attempts, 2);
    let rejected = root.join("rejected").join(name(7));
    assert_eq!(moved_to.as_deref(), Some(rejected.display().to_string().as_str()));
    assert!(rejected.is_file() && !root.join(name(7)).exists());
    let reason = std::fs::read_to_string(root.join("rejected/frame_0007.obj.error.txt")).unwrap();
    assert!(reason.contains("frame_0007.obj:2: vertex z coordinate \"zero\" is not a number"), "{reason}");
    assert_eq!(reason.trim(), error.to_string());

    // Replaying the watched directory numbers the same frames the same way.
    let mut replay = ReplaySource::open(&root, &input, None).unwrap();
    let replayed: Vec<String> = std::iter::from_fn(|| replay.next_item()).map(|i| describe(&i)).collect();
    assert_eq!(replayed, want);
}

fn fake_watch(root: &Path, resume_after: Option<u64>, shutdown: Arc<AtomicBool>, clock: FakeClock) -> WatchSource {
    let input = InputSettings { fps: 10.0, ..InputSettings::default() };
    let settings = WatchSettings { gap_timeout: 5.0, settle: 0.5, retries: 3 };
    WatchSource::start_with_clock(root, &input, &settings, shutdown, resume_after, Box::new(clock)).unwrap()
}

#[test]
fn a_gap_is_reported_after_the_timeout_and_a_late_file_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    for n in [0u64, 1, 3] {
        write_old(root, &name(n), &obj_bytes(n));
    }
    let shutdown = Arc::new(AtomicBool::new(false));
    let clock = FakeClock::new();
    let mut source = fake_watch(root, None, shutdown.clone(), clock.clone());
    let start = strainmatch::sources::Clock::now(&clock);
    let mut got: Vec<String> = (0..4).map(|_| describe(&source.next_item().unwrap())).collect();
    let waited = strainmatch::sources::Clock::now(&clock) - start;
    assert_eq!(got, ["frame 0 n=0 t=0", "frame 1 n=1 t=0.1", "gap after 1 [2]", "frame 2 n=3 t=0.3"]);
    assert!((5.0..5.2).contains(&waited), "gap reported after {waited} s of fake time");
    // Frame 2 shows up after its gap was reported: it is late, has no position, and is moved aside.
    std::fs::write(root.join(name(2)), obj_bytes(2)).unwrap();
    write_old(root, &name(4), &obj_bytes(4));
    got.clear();
    for _ in 0..2 {
        got.push(match source.next_item().unwrap() {
            SourceItem::Error(SourceError::Late { number, moved_to, .. }) => {
                assert!(moved_to.is_some_and(|p| p.ends_with("rejected/frame_0002.obj")));
                format!("late {number}")
            }
            other => describe(&other),
        });
    }
    assert_eq!(got, ["late 2", "frame 3 n=4 t=0.4"]);
    shutdown.store(true, Ordering::SeqCst);
    assert_eq!(source.next_item(), None);
}

#[test]
fn resuming_keeps_positions_of_rejected_files_and_skips_processed_ones() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    for n in [0u64, 1, 3, 4] {
        write_old(root, &name(n), &obj_bytes(n));
    }
    std::fs::create_dir(root.join("rejected")).unwrap();
    std::fs::write(root.join("rejected").join(name(2)), "garbage").unwrap();
    std::fs::write(root.join("rejected/frame_0002.obj.error.txt"), "frame_0002.obj: no vertices\n").unwrap();
    let run = |resume: Option<u64>| {
        let shutdown = Arc::new(AtomicBool::new(true));
        let mut source = fake_watch(root, resume, shutdown, FakeClock::new());
        std::iter::from_fn(|| source.next_item()).map(|i| describe(&i)).collect::<Vec<_>>()
    };
    let full = run(None);
    assert_eq!(
        full,
        ["frame 0 n=0 t=0", "frame 1 n=1 t=0.1", "error Some(2)", "frame 3 n=3 t=0.3", "frame 4 n=4 t=0.4"]
    );
    assert_eq!(run(Some(1)), full[2..].to_vec());
    assert_eq!(run(Some(2)), full[3..].to_vec());
    assert_eq!(run(Some(9)), Vec::<String>::new());
}

#[test]
fn sigterm_sets_the_shutdown_flag() {
    let flag = strainmatch::sources::shutdown_on_signals().unwrap();
    assert!(!flag.load(Ordering::SeqCst));
    signal_hook::low_level::raise(signal_hook::consts::SIGTERM).unwrap();
    assert!(flag.load(Ordering::SeqCst));
}
