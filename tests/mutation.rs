//! Byte-mutation fuzzing on a fixed budget (issue 11): each reader (OBJ, PLY in its three encodings,
//! PC2, BVH), the library loader and the checkpoint loader get a few thousand mutated copies of a valid
//! file (bytes overwritten, inserted, removed, digits changed, the file cut), from a fixed seed so that a
//! failure reproduces, and must return (an error or a value) without panicking. This stands in for
//! `cargo fuzz`, which needs a nightly toolchain.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

const BIN: &str = env!("CARGO_BIN_EXE_strainmatch");

fn data(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(path)
}

/// One edit of a file.
#[derive(Debug, Clone)]
enum Edit {
    Overwrite(prop::sample::Index, u8),
    Insert(prop::sample::Index, u8),
    Remove(prop::sample::Index),
    /// Replace a byte with a digit or a character that changes what a number means.
    Number(prop::sample::Index, u8),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<prop::sample::Index>(), any::<u8>()).prop_map(|(i, b)| Edit::Overwrite(i, b)),
        (any::<prop::sample::Index>(), any::<u8>()).prop_map(|(i, b)| Edit::Insert(i, b)),
        any::<prop::sample::Index>().prop_map(Edit::Remove),
        (any::<prop::sample::Index>(), prop::sample::select(b"0123456789-+.eE9".to_vec()))
            .prop_map(|(i, b)| Edit::Number(i, b)),
    ]
}

fn mutate(original: &[u8], edits: &[Edit], cut: Option<prop::sample::Index>) -> Vec<u8> {
    let mut bytes = original.to_vec();
    for e in edits {
        if bytes.is_empty() {
            break;
        }
        match e {
            Edit::Overwrite(i, b) | Edit::Number(i, b) => {
                let at = i.index(bytes.len());
                bytes[at] = *b;
            }
            Edit::Insert(i, b) => bytes.insert(i.index(bytes.len() + 1), *b),
            Edit::Remove(i) => {
                bytes.remove(i.index(bytes.len()));
            }
        }
    }
    if let Some(c) = cut {
        bytes.truncate(c.index(bytes.len() + 1));
    }
    bytes
}

/// Runs `check` on `cases` mutations of `original`, from a fixed seed.
fn fuzz(name: &str, original: &[u8], cases: u32, check: impl Fn(&[u8])) {
    let config = Config { cases, failure_persistence: None, ..Config::default() };
    let mut seed = [0u8; 32];
    seed[..name.len().min(32)].copy_from_slice(&name.as_bytes()[..name.len().min(32)]);
    let mut runner = TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &seed));
    let strategy = (proptest::collection::vec(edit(), 1..6), proptest::option::of(any::<prop::sample::Index>()));
    runner
        .run(&strategy, |(edits, cut)| {
            check(&mutate(original, &edits, cut));
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{name}: {e}"));
}

#[test]
fn mutated_obj_files_never_panic() {
    let original = std::fs::read(data("io/cube.obj")).unwrap();
    fuzz("obj", &original, 4000, |b| {
        let _ = strainmatch::io::parse_obj(b, "m.obj");
    });
}

#[test]
fn mutated_ply_files_never_panic() {
    for name in ["cube_ascii.ply", "cube_le.ply", "cube_be.ply"] {
        let original = std::fs::read(data(&format!("io/{name}"))).unwrap();
        fuzz(name, &original, 1500, |b| {
            let _ = strainmatch::io::parse_ply(b, name);
        });
    }
}

#[test]
fn mutated_pc2_files_never_panic() {
    let original = std::fs::read(data("io/cube.pc2")).unwrap();
    fuzz("pc2", &original, 3000, |b| {
        let _ = strainmatch::io::pc2::parse_pc2(b, "m.pc2");
    });
}

#[test]
fn mutated_bvh_files_never_panic() {
    let original = std::fs::read(data("motion/arm.bvh")).unwrap();
    fuzz("bvh", &original, 3000, |b| {
        let text = String::from_utf8_lossy(b);
        if let Ok(bvh) = strainmatch::motion::bvh::parse_bvh(&text, "m.bvh") {
            // A parsed file must also pose without panicking.
            let bones = strainmatch::motion::skeleton::bones(&bvh);
            let _ = strainmatch::motion::skeleton::skeleton_size(&bones);
            let _ = bvh.pose(0);
        }
    });
}

/// A library and a checkpoint written by the binary over a synthetic motion.
fn library_and_checkpoint(dir: &Path) -> (Vec<u8>, PathBuf) {
    let src = dir.join("src");
    let ok = |c: &mut Command| assert!(c.stdout(Stdio::null()).stderr(Stdio::null()).status().unwrap().success());
    ok(Command::new(BIN)
        .args(["synth", "motion", "bend-middle", "-o"])
        .arg(&src)
        .args(["--frames", "12", "--around", "6", "--rings", "5"]));
    let lib = dir.join("lib.json");
    ok(Command::new(BIN).args(["library", "build"]).arg(&src).arg("-o").arg(&lib));
    let state = dir.join("state");
    ok(Command::new(BIN).arg("replay").arg(&src).arg("--state").arg(&state).arg("--events").arg(dir.join("ev.jsonl")));
    (std::fs::read(&lib).unwrap(), state)
}

#[test]
fn mutated_libraries_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let (original, _) = library_and_checkpoint(dir.path());
    fuzz("library", &original, 2000, |b| {
        let _ = strainmatch::codebook::Codebook::from_json_str(&String::from_utf8_lossy(b));
    });
}

/// Through the public loader only, so that it keeps working whatever the checkpoint format becomes.
#[test]
fn mutated_checkpoints_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let (_, state) = library_and_checkpoint(dir.path());
    let original = std::fs::read(&state).unwrap();
    let target = dir.path().join("mutated.state");
    fuzz("checkpoint", &original, 500, |b| {
        std::fs::write(&target, b).unwrap();
        let _ = strainmatch::checkpoint::CheckpointStore::load(&mut strainmatch::FileStore::new(&target));
    });
}
