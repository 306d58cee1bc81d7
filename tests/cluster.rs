//! The cluster (`strainmatch::cluster`, docs/scaling.md): `library build`, `similarity` and `eval` give
//! byte-identical outputs at 1, 2 and 3 worker threads and with 2 processes over localhost; a process
//! that cannot reach its peers, or meets a peer of another shape, fails with a clear error in bounded time.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod support;
use support::{free_ports, wait_bounded};

use strainmatch::batch::{build_codebook, segment_all, similarity};
use strainmatch::cluster::{self, ClusterArgs, Shape};
use strainmatch::config::Config;
use strainmatch::synth::{MotionKind, MotionParams, generate};

fn small(phase: f64, speed: f64) -> MotionParams {
    MotionParams { around: 8, rings: 12, frames: 24, phase, speed, ..MotionParams::default() }
}

/// ROOT/CLASS/SEQUENCE: two classes of two and one distractor (also `eval`'s layout).
fn tree(root: &Path) -> Vec<PathBuf> {
    let seqs = [
        ("bend/a", MotionKind::BendMiddle, small(0.0, 1.0)),
        ("bend/b", MotionKind::BendMiddle, small(0.25, 1.0)),
        ("two/a", MotionKind::BendTwo, small(0.0, 1.0)),
        ("two/b", MotionKind::BendTwo, small(0.1, 2.0)),
        ("twist/a", MotionKind::Twist, small(0.0, 1.0)),
        ("zz-rigid/r", MotionKind::Rigid, small(0.0, 1.0)),
    ];
    seqs.iter()
        .map(|(name, kind, p)| {
            let dir = root.join(name);
            let seq = generate(*kind, p);
            strainmatch::io::write_obj_frames(&dir, &seq.faces, &seq.frames).unwrap();
            dir
        })
        .collect()
}

fn shape(workers: usize) -> Shape {
    ClusterArgs { workers, processes: 1, process: 0, hostfile: None, connect_timeout: 5.0 }.shape(0).unwrap()
}

/// The library file and the similarity explanation (JSON) computed by every worker of `shape`.
fn outputs_on(shape: &Shape, paths: &[PathBuf], sets: &[&str]) -> Vec<(String, String)> {
    let (paths, sets) = (paths.to_vec(), sets.iter().map(|s| s.to_string()).collect::<Vec<_>>());
    cluster::run(shape, move || {
        let config = Config::from_toml_str("", "t", &sets).unwrap();
        let runs = segment_all(&paths, &config, &|_, _| {}).unwrap();
        let library = build_codebook(&runs, &config, None).unwrap().to_json_string();
        let report = serde_json::to_string(&similarity(&runs, &config).unwrap()).unwrap();
        (library, report)
    })
    .unwrap()
    .into_iter()
    .map(|(out, _)| out)
    .collect()
}

#[test]
fn library_and_similarity_are_byte_identical_at_1_2_and_3_workers() {
    let tmp = tempfile::tempdir().unwrap();
    let paths = tree(tmp.path());
    // The signature metric (DTW pairs); the paper's with every training graph a prototype, with a
    // farthest-point set (one exchange per prototype) and with the cap; fused over pairwise codebooks.
    for sets in [
        &["metric=signature"][..],
        &["metric=paper", "codebook.prototypes=0"],
        &["metric=paper", "codebook.prototypes=3"],
        &["metric=paper", "codebook.prototype_cap=2"],
        &["metric=fused", "codebook.mode=pairwise"],
    ] {
        let single = outputs_on(&Shape::single(), &paths, sets);
        assert_eq!(single.len(), 1);
        assert!(single[0].0.contains("strainmatch-codebook") && single[0].1.contains("\"rho\""));
        for workers in [2, 3] {
            let outs = outputs_on(&shape(workers), &paths, sets);
            assert_eq!(outs.len(), workers, "one result per worker");
            for (w, out) in outs.iter().enumerate() {
                assert!(out.0 == single[0].0, "{sets:?}: library of worker {w} of {workers} differs");
                assert!(out.1 == single[0].1, "{sets:?}: similarity of worker {w} of {workers} differs");
            }
        }
    }
}

#[test]
fn an_item_that_fails_on_another_worker_fails_everywhere_with_its_message() {
    let tmp = tempfile::tempdir().unwrap();
    let mut paths = tree(tmp.path());
    paths.insert(1, tmp.path().join("missing"));
    let single = segment_all(&paths, &Config::default(), &|_, _| {}).unwrap_err().to_string();
    let p = paths.clone();
    let outs = cluster::run(&shape(2), move || {
        segment_all(&p, &Config::default(), &|_, _| {}).map(|_| ()).unwrap_err().to_string()
    })
    .unwrap();
    for (message, _) in outs {
        assert_eq!(message, single, "the same first error on every worker");
    }
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_strainmatch"))
}

/// Runs `args` (with `{out}` replaced by a directory of this shape) as a cluster of `processes` ×
/// `workers`; returns the directory and every process's stdout.
fn run_cluster(dir: &Path, processes: usize, workers: usize, args: &[String]) -> (PathBuf, Vec<Vec<u8>>) {
    let ports = free_ports(processes);
    let hosts = dir.join(format!("hosts-{processes}x{workers}"));
    fs::write(&hosts, ports.iter().map(|p| format!("127.0.0.1:{p}\n")).collect::<String>()).unwrap();
    let out = dir.join(format!("out-{processes}x{workers}"));
    fs::create_dir_all(&out).unwrap();
    let args: Vec<String> = args.iter().map(|a| a.replace("{out}", &out.display().to_string())).collect();
    let children: Vec<Child> = (0..processes)
        .map(|p| {
            bin()
                .args(&args)
                .args(["--workers", &workers.to_string(), "--processes", &processes.to_string()])
                .args(["--process", &p.to_string(), "--connect-timeout", "20"])
                .arg("--hostfile")
                .arg(&hosts)
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let stdouts = children
        .into_iter()
        .map(|child| {
            let o = wait_bounded(child, Duration::from_secs(60));
            assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
            o.stdout
        })
        .collect();
    (out, stdouts)
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

#[test]
fn two_processes_over_localhost_write_what_one_process_writes() {
    let tmp = tempfile::tempdir().unwrap();
    let paths = tree(&tmp.path().join("root"));
    let seqs: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
    let mut library = strings(&["library", "build", "--set", "codebook.prototypes=4", "-o", "{out}/lib.json"]);
    library.extend(seqs.iter().cloned());
    let mut matrix = strings(&["similarity", "-o", "{out}/m.csv", "--explain", "{out}/e.json"]);
    matrix.extend(seqs.iter().cloned());
    let root = tmp.path().join("root").display().to_string();
    // eval's text report goes to stdout: only process 0 prints it.
    let eval = strings(&["eval", &root, "--json", "{out}/eval.json"]);
    for (args, files) in [(&library, &["lib.json"][..]), (&matrix, &["m.csv", "e.json"]), (&eval, &["eval.json"])] {
        let (single, single_stdout) = run_cluster(tmp.path(), 1, 1, args);
        let (two, two_stdout) = run_cluster(tmp.path(), 2, 1, args);
        let (threads, threads_stdout) = run_cluster(tmp.path(), 1, 2, args);
        for f in files {
            let want = comparable(&single.join(f));
            assert_eq!(comparable(&two.join(f)), want, "{f}: 2 processes");
            assert_eq!(comparable(&threads.join(f)), want, "{f}: 2 threads");
        }
        // (eval's text holds wall-clock seconds: it is compared through its JSON above.)
        let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
        if args[0] != "eval" {
            assert_eq!(text(&two_stdout[0]), text(&single_stdout[0]), "{args:?}: process 0 prints as one process");
            assert_eq!(text(&threads_stdout[0]), text(&single_stdout[0]));
        }
        assert_eq!(two_stdout[0].is_empty(), single_stdout[0].is_empty());
        assert!(two_stdout[1].is_empty(), "{args:?}: process 1 prints nothing: {}", text(&two_stdout[1]));
    }
    assert!(!String::from_utf8_lossy(&fs::read(tmp.path().join("out-1x1/eval.json")).unwrap()).is_empty());
}

/// The file's bytes; for eval's JSON without its wall-clock `timings` (which differ between any two runs).
fn comparable(path: &Path) -> Vec<u8> {
    let bytes = fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    if path.file_name().unwrap() != "eval.json" {
        return bytes;
    }
    let mut v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
    v.as_object_mut().unwrap().remove("timings").expect("eval JSON has timings");
    serde_json::to_vec(&v).unwrap()
}

/// A host file of two free localhost ports.
fn two_free_hosts(dir: &Path) -> PathBuf {
    let ports = free_ports(2);
    let hosts = dir.join("hosts");
    fs::write(&hosts, format!("127.0.0.1:{}\n127.0.0.1:{}\n", ports[0], ports[1])).unwrap();
    hosts
}

#[test]
fn a_process_that_cannot_reach_its_peers_fails_clearly_within_the_timeout() {
    let tmp = tempfile::tempdir().unwrap();
    let paths = tree(tmp.path());
    let hosts = two_free_hosts(tmp.path());
    // Process 1 connects to process 0, which never starts; process 0 waits for process 1, which never
    // starts.
    for (process, want) in [("1", "could not reach process 0"), ("0", "could not reach process 1")] {
        let start = Instant::now();
        let child = bin()
            .args(["similarity", "--processes", "2", "--process", process, "--connect-timeout", "1.5", "--hostfile"])
            .arg(&hosts)
            .args(&paths)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let out = wait_bounded(child, Duration::from_secs(20));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "process {process} must fail");
        assert!(err.contains(want) && err.contains("within 1.5 s"), "process {process}: {err}");
        assert!(out.stdout.is_empty(), "nothing on stdout: {}", String::from_utf8_lossy(&out.stdout));
        assert!(start.elapsed() < Duration::from_secs(10), "bounded: {:?}", start.elapsed());
    }
}

#[test]
fn peers_of_another_shape_or_job_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let paths = tree(tmp.path());
    let hosts = two_free_hosts(tmp.path());
    let spawn = |process: &str, workers: &str, k: &str| {
        bin()
            .args(["similarity", "--processes", "2", "--process", process, "--workers", workers])
            .args(["--set", &format!("codebook.k={k}")])
            .args(["--connect-timeout", "5", "--hostfile"])
            .arg(&hosts)
            .args(&paths)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    for ((w0, c0), (w1, c1), want) in
        [(("1", "4"), ("2", "4"), "workers"), (("1", "4"), ("1", "5"), "another command or other arguments")]
    {
        let p0 = spawn("0", w0, c0);
        let p1 = spawn("1", w1, c1);
        let (o0, o1) = (wait_bounded(p0, Duration::from_secs(20)), wait_bounded(p1, Duration::from_secs(20)));
        let errs = format!("{}{}", String::from_utf8_lossy(&o0.stderr), String::from_utf8_lossy(&o1.stderr));
        assert!(!o0.status.success() && !o1.status.success(), "both refuse: {errs}");
        assert!(errs.contains(want) && errs.contains("start every process with the same arguments"), "{errs}");
    }
}
