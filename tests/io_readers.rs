//! Reader tests: every format on small fixtures (written by `tests/data/io/make_fixtures.py`, geometry
//! computed in Python), malformed inputs giving typed errors with file and line or byte offset, arbitrary
//! bytes never panicking, a cross-check of the OBJ reader against `tobj`, round trips through every writer,
//! NPY output against numpy's own bytes, frame ordering, and replay numbering, gaps, resume and pacing.

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use strainmatch::config::InputSettings;
use strainmatch::io::pc2::{Pc2Header, parse_pc2, write_pc2};
use strainmatch::io::sequence::list_frame_files;
use strainmatch::io::{MeshData, PlyFormat, ReadError, parse_obj, parse_ply, read_mesh_file, write_obj, write_ply};
use strainmatch::math::Vec3;
use strainmatch::rng::SplitMix64;
use strainmatch::sources::replay::ReplaySource;
use strainmatch::sources::{Clock, FakeClock, FrameSource, SourceError, SourceItem};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/io").join(name)
}

struct Expected {
    positions: Vec<Vec3>,
    faces: Vec<[u32; 3]>,
    pc2_frames: Vec<Vec<Vec3>>,
    pc2_start: f64,
    pc2_rate: f64,
}

fn expected() -> Expected {
    let text = std::fs::read_to_string(fixture("expected.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let vec3s = |x: &serde_json::Value| -> Vec<Vec3> {
        x.as_array()
            .unwrap()
            .iter()
            .map(|p| {
                let p = p.as_array().unwrap();
                [p[0].as_f64().unwrap(), p[1].as_f64().unwrap(), p[2].as_f64().unwrap()]
            })
            .collect()
    };
    Expected {
        positions: vec3s(&v["positions"]),
        faces: v["faces"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| {
                let f = f.as_array().unwrap();
                [0, 1, 2].map(|i| f[i].as_u64().unwrap() as u32)
            })
            .collect(),
        pc2_frames: v["pc2_frames"].as_array().unwrap().iter().map(vec3s).collect(),
        pc2_start: v["pc2_start"].as_f64().unwrap(),
        pc2_rate: v["pc2_rate"].as_f64().unwrap(),
    }
}

#[test]
fn every_format_reads_the_python_fixtures() {
    let want = expected();
    for name in ["cube.obj", "cube_ascii.ply", "cube_le.ply", "cube_be.ply"] {
        let m = read_mesh_file(&fixture(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(m.positions, want.positions, "{name}");
        assert_eq!(m.faces, want.faces, "{name}");
    }
    let bytes = std::fs::read(fixture("cube.pc2")).unwrap();
    let (header, frames) = parse_pc2(&bytes, "cube.pc2").unwrap();
    assert_eq!(header, Pc2Header { points: 8, start: 0.5, sample_rate: 4.0, samples: 3 });
    assert_eq!(frames, want.pc2_frames);
}

#[test]
fn replay_of_a_pc2_with_its_mesh_uses_the_header_times() {
    let want = expected();
    let dir = tempfile::tempdir().unwrap();
    let pc2 = dir.path().join("anim.pc2");
    std::fs::copy(fixture("cube.pc2"), &pc2).unwrap();
    std::fs::copy(fixture("cube.obj"), dir.path().join("anim.obj")).unwrap();
    let mut src = ReplaySource::open(&pc2, &InputSettings::default(), None).unwrap();
    let mut k = 0;
    while let Some(item) = src.next_item() {
        let SourceItem::Frame(f) = item else { panic!("{item:?}") };
        assert_eq!(f.index, k);
        // Start frame and frames per sample, at input.fps frames per second.
        assert_eq!(f.time, (want.pc2_start + k as f64 * want.pc2_rate) / InputSettings::default().fps);
        assert_eq!(f.positions, want.pc2_frames[k as usize]);
        assert_eq!(f.faces.as_deref(), Some(&want.faces));
        assert!(f.origin.ends_with(&format!("anim.pc2#{k}")), "{}", f.origin);
        k += 1;
    }
    assert_eq!(k, 3);
    // A truncated cache yields its complete samples, then one error naming the byte where it ends.
    let bytes = std::fs::read(fixture("cube.pc2")).unwrap();
    std::fs::write(&pc2, &bytes[..bytes.len() - 5]).unwrap();
    let mut src = ReplaySource::open(&pc2, &InputSettings::default(), Some(0)).unwrap();
    assert!(matches!(src.next_item(), Some(SourceItem::Frame(f)) if f.index == 1));
    match src.next_item() {
        Some(SourceItem::Error(SourceError::Read { index: 2, error: ReadError::Byte { offset, .. } })) => {
            assert_eq!(offset, bytes.len() as u64 - 5)
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(src.next_item(), None);
    // Vertex counts that disagree are refused at open.
    std::fs::write(dir.path().join("small.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    std::fs::write(dir.path().join("small.pc2"), &bytes).unwrap();
    let err = ReplaySource::open(&dir.path().join("small.pc2"), &InputSettings::default(), None).unwrap_err();
    assert!(err.to_string().contains("8 points per sample"), "{err}");
}

/// (format, input, expected line or byte offset, substring of the message)
fn malformed_cases() -> Vec<(&'static str, Vec<u8>, usize, &'static str)> {
    let ply = |fmt: &str, body: &[u8]| {
        let mut b = format!(
            "ply\nformat {fmt} 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
             element face 1\nproperty list uchar int vertex_indices\nend_header\n"
        )
        .into_bytes();
        b.extend_from_slice(body);
        b
    };
    let tri = b"0 0 0\n1 0 0\n0 1 0\n";
    let with = |extra: &[u8]| [&tri[..], extra].concat();
    let le_vertices: Vec<u8> = [0f32, 0., 0., 1., 0., 0., 0., 1., 0.].iter().flat_map(|x| x.to_le_bytes()).collect();
    let header_len = ply("binary_little_endian", b"").len();
    let le_face = |n: u8, idx: &[i32]| {
        let mut b = le_vertices.clone();
        b.push(n);
        b.extend(idx.iter().flat_map(|i| i.to_le_bytes()));
        b
    };
    let mut nan_vertices = le_vertices.clone();
    nan_vertices[16..20].copy_from_slice(&f32::NAN.to_le_bytes());
    nan_vertices.extend([3, 0, 0, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0]);
    vec![
        ("obj", b"v 0 0 0\nv 1 0\n".to_vec(), 2, "no z coordinate"),
        ("obj", b"v 0 0 0\nv 1 zero 0\n".to_vec(), 2, "not a number"),
        ("obj", b"v 0 0 0\nv 1 NaN 0\n".to_vec(), 2, "not finite"),
        ("obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n".to_vec(), 4, "refers to vertex 4"),
        ("obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n".to_vec(), 4, "index 0"),
        ("obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3 4 5 6\n".to_vec(), 4, "refers to vertex 6"),
        ("obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\nf 1 2 3\n".to_vec(), 4, "face has 2 vertices"),
        ("obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3.5\n".to_vec(), 4, "not an integer"),
        ("ply", b"plx\n".to_vec(), 1, "not a PLY file"),
        ("ply", b"ply\nformat ascii 1.0\nelement vertex 3\n".to_vec(), 4, "no `end_header`"),
        ("ply", ply("ascii", b"")[..40].to_vec(), 4, "unknown header keyword"),
        ("ply", ply("ascii", b"0 0 0\n1 0 0\n"), 12, "ends after 2 of 3 vertex"),
        ("ply", ply("ascii", &with(b"3 0 1 3\n")), 13, "out of range"),
        ("ply", ply("ascii", &with(b"3 0 1 -1\n")), 13, "negative"),
        ("ply", ply("ascii", &with(b"3 0 1\n")), 13, "line ends early"),
        ("ply", ply("ascii", &with(b"3 0 1 2 0\n")), 13, "more values"),
        ("ply", ply("ascii", &with(b"2 0 1\n")), 13, "face has 2 vertices"),
        ("ply", ply("ascii", b"0 0 0\n1 x 0\n0 1 0\n3 0 1 2\n"), 11, "not a number"),
        ("ply", ply("ascii", b"0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n"), 11, "not finite"),
        ("ply", ply("ascii", b"0 0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"), 10, "more values"),
        (
            "ply",
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float64 x\nend_header\n".to_vec(),
            3,
            "no scalar property y",
        ),
        ("ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\n".to_vec(), 4, "unknown property type"),
        ("plyb", ply("binary_little_endian", &le_vertices[..30]), header_len + 24, "vertex 2 of 3"),
        ("plyb", ply("binary_little_endian", &le_face(3, &[0, 1, 3])), header_len + 36 + 9, "out of range"),
        ("plyb", ply("binary_little_endian", &le_face(3, &[0, 1])), header_len + 37, "truncated"),
        ("plyb", ply("binary_little_endian", &le_face(1, &[0])), header_len + 36, "face has 1 vertices"),
        ("plyb", ply("binary_little_endian", &nan_vertices), header_len + 16, "vertex 1: coordinate y is not finite"),
        ("pc2", b"POINTCACHE2\0".to_vec(), 12, "inside the 32-byte PC2 header"),
    ]
}

#[test]
fn malformed_files_give_typed_errors_naming_file_and_place() {
    for (i, (format, bytes, place, text)) in malformed_cases().into_iter().enumerate() {
        let origin = format!("case{i}.{format}");
        let err = match format {
            "obj" => parse_obj(&bytes, &origin).unwrap_err(),
            "ply" | "plyb" => parse_ply(&bytes, &origin).unwrap_err(),
            _ => parse_pc2(&bytes, &origin).unwrap_err(),
        };
        let found = match &err {
            ReadError::Line { origin: o, line, .. } if format != "plyb" && format != "pc2" => (o, *line),
            ReadError::Byte { origin: o, offset, .. } if format == "plyb" || format == "pc2" => (o, *offset as usize),
            other => panic!("case {i}: unexpected error kind {other:?}"),
        };
        assert_eq!(found, (&origin, place), "case {i}: {err}");
        assert!(err.to_string().contains(text), "case {i}: {err:?} lacks {text:?}");
        assert!(err.to_string().starts_with(&origin), "case {i}: {err}");
    }
    let missing = read_mesh_file(Path::new("/nonexistent/x.obj")).unwrap_err();
    assert!(matches!(missing, ReadError::Io { ref path, .. } if path == "/nonexistent/x.obj"), "{missing}");
    assert!(matches!(read_mesh_file(Path::new("a.stl")), Err(ReadError::Extension { .. })));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let _ = parse_obj(&bytes, "p.obj");
        let _ = parse_ply(&bytes, "p.ply");
        let _ = parse_pc2(&bytes, "p.pc2");
    }

    #[test]
    fn mutated_valid_files_never_panic(
        which in 0usize..5,
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in any::<prop::sample::Index>(),
    ) {
        let name = ["cube.obj", "cube_ascii.ply", "cube_le.ply", "cube_be.ply", "cube.pc2"][which];
        let mut bytes = std::fs::read(fixture(name)).unwrap();
        for (at, b) in edits {
            let i = at.index(bytes.len());
            bytes[i] = b;
        }
        bytes.truncate(cut.index(bytes.len() + 1));
        let _ = parse_obj(&bytes, name);
        let _ = parse_ply(&bytes, name);
        let _ = parse_pc2(&bytes, name);
    }
}

/// A random closed-ish mesh whose coordinates are exact in `f32` (multiples of 2^-10 in [-8, 8)).
fn random_mesh(seed: u64, vertices: usize, faces: usize) -> MeshData {
    let mut rng = SplitMix64::new(seed);
    let positions = (0..vertices).map(|_| [0; 3].map(|_| (rng.below(1 << 14) as f64 - 8192.0) / 1024.0)).collect();
    let faces = (0..faces).map(|_| [0; 3].map(|_| rng.below(vertices as u64) as u32)).collect();
    MeshData { positions, faces }
}

#[test]
fn the_same_mesh_in_every_format_reads_back_to_identical_frames() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = random_mesh(3, 50, 90);
    let write = |name: &str, f: &dyn Fn(&mut Vec<u8>)| {
        let mut out = Vec::new();
        f(&mut out);
        std::fs::write(dir.path().join(name), out).unwrap();
    };
    write("m.obj", &|w| write_obj(w, &mesh.positions, &mesh.faces).unwrap());
    write("m_ascii.ply", &|w| write_ply(w, &mesh.positions, &mesh.faces, None, PlyFormat::Ascii).unwrap());
    let colours: Vec<[u8; 3]> = (0..mesh.faces.len()).map(|i| [i as u8, 2, 3]).collect();
    write("m_le.ply", &|w| {
        write_ply(w, &mesh.positions, &mesh.faces, Some(&colours), PlyFormat::BinaryLittleEndian).unwrap()
    });
    write("m_be.ply", &|w| write_ply(w, &mesh.positions, &mesh.faces, None, PlyFormat::BinaryBigEndian).unwrap());
    write("m.pc2", &|w| write_pc2(w, 0.0, 1.0, std::slice::from_ref(&mesh.positions)).unwrap());
    for name in ["m.obj", "m_ascii.ply", "m_le.ply", "m_be.ply"] {
        assert_eq!(read_mesh_file(&dir.path().join(name)).unwrap(), mesh, "{name}");
    }
    let mut pc2 = ReplaySource::open_pc2(
        &dir.path().join("m.pc2"),
        &dir.path().join("m_le.ply"),
        &InputSettings::default(),
        None,
    )
    .unwrap();
    let Some(SourceItem::Frame(f)) = pc2.next_item() else { panic!() };
    assert_eq!(f.positions, mesh.positions);
    assert_eq!(f.faces.as_deref(), Some(&mesh.faces));
    // Colours are written as uchar face properties.
    let le = std::fs::read(dir.path().join("m_le.ply")).unwrap();
    let text = String::from_utf8_lossy(&le);
    assert!(text.contains("property uchar red\nproperty uchar green\nproperty uchar blue\nend_header"));
}

#[test]
fn obj_reader_agrees_with_tobj() {
    let mut files = vec![fixture("cube.obj")];
    let horse = Path::new("/work/shared/data/sumner-horse-gallop");
    if horse.is_dir() {
        files.push(horse.join("0001.obj"));
        files.push(horse.join("horse-gallop.obj"));
    } else {
        eprintln!("skipping the horse files: {} is absent", horse.display());
    }
    let options = tobj::LoadOptions { triangulate: true, ..Default::default() };
    for path in files {
        let ours = read_mesh_file(&path).unwrap();
        let (models, _) = tobj::load_obj(&path, &options).unwrap();
        // tobj renumbers vertices per model; compare each triangle's corner coordinates in order.
        let theirs: Vec<[f32; 9]> = models
            .iter()
            .flat_map(|m| {
                let p = &m.mesh.positions;
                m.mesh.indices.chunks(3).map(move |t| std::array::from_fn(|k| p[3 * t[k / 3] as usize + k % 3]))
            })
            .collect();
        assert_eq!(theirs.len(), ours.faces.len(), "{}", path.display());
        for (i, (t, f)) in theirs.iter().zip(&ours.faces).enumerate() {
            for k in 0..9 {
                let x = ours.positions[f[k / 3] as usize][k % 3];
                assert_eq!(x as f32, t[k], "{} triangle {i}", path.display());
            }
        }
    }
}

#[test]
fn npy_output_equals_numpys_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("f.npy");
    strainmatch::io::npy::write_npy_f64(&f, 2, 3, &[0.5, -1.0, 2.0, 1e300, 0.0, -0.25]).unwrap();
    assert_eq!(std::fs::read(&f).unwrap(), std::fs::read(fixture("f64_2x3.npy")).unwrap());
    let u = dir.path().join("u.npy");
    strainmatch::io::npy::write_npy_u8(&u, 3, 2, &[0, 1, 2, 255, 7, 8]).unwrap();
    assert_eq!(std::fs::read(&u).unwrap(), std::fs::read(fixture("u8_3x2.npy")).unwrap());
    assert!(strainmatch::io::npy::write_npy_u8(&u, 3, 3, &[0; 8]).is_err());
}

fn write_frame(dir: &Path, name: &str, mesh: &MeshData) {
    let mut out = Vec::new();
    write_obj(&mut out, &mesh.positions, &mesh.faces).unwrap();
    std::fs::write(dir.join(name), out).unwrap();
}

#[test]
fn frame_files_are_ordered_by_their_last_integer() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = random_mesh(1, 4, 2);
    for name in ["mesh.12.obj", "0001.obj", "frame_7.ply", "horse-gallop.obj", "take2_0003.OBJ"] {
        write_frame(dir.path(), name, &mesh);
    }
    std::fs::write(dir.path().join("README.md"), "notes 5").unwrap();
    std::fs::write(dir.path().join("0009.obj.tmp"), "partial").unwrap();
    let files = list_frame_files(dir.path()).unwrap();
    let got: Vec<(u64, String)> =
        files.iter().map(|(n, p)| (*n, p.file_name().unwrap().to_string_lossy().into_owned())).collect();
    let want = [(1, "0001.obj"), (3, "take2_0003.OBJ"), (7, "frame_7.ply"), (12, "mesh.12.obj")];
    assert_eq!(got, want.map(|(n, s)| (n, s.to_string())));
    write_frame(dir.path(), "1.obj", &mesh);
    match list_frame_files(dir.path()).unwrap_err() {
        ReadError::DuplicateNumber { number: 1, first, second } => {
            assert!(first.ends_with("/0001.obj") && second.ends_with("/1.obj"), "{first} {second}")
        }
        other => panic!("{other:?}"),
    }
}

/// Frame numbers and what the replay of a directory must yield for them.
#[test]
fn replay_numbers_gaps_errors_resume_and_pacing() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = random_mesh(2, 6, 4);
    for n in [3u64, 4, 6, 7] {
        write_frame(dir.path(), &format!("f_{n:04}.obj"), &mesh);
    }
    std::fs::write(dir.path().join("f_0005.obj"), "v 1 2\n").unwrap();
    let input = InputSettings { fps: 10.0, ..InputSettings::default() };
    let collect = |resume: Option<u64>| {
        let mut src = ReplaySource::open(dir.path(), &input, resume).unwrap();
        std::iter::from_fn(move || src.next_item()).collect::<Vec<_>>()
    };
    let all = collect(None);
    let summary: Vec<String> = all
        .iter()
        .map(|item| match item {
            SourceItem::Frame(f) => format!("frame {} t={}", f.index, f.time),
            SourceItem::Error(e) => format!("error {:?}", e.index()),
            SourceItem::Gap { after_number, missing } => format!("gap {after_number} {missing:?}"),
        })
        .collect();
    assert_eq!(
        summary,
        ["frame 0 t=0", "frame 1 t=0.1", "error Some(2)", "frame 3 t=0.3", "frame 4 t=0.4"].map(String::from)
    );
    let SourceItem::Error(SourceError::Read { error, .. }) = &all[2] else { panic!() };
    assert!(matches!(error, ReadError::Line { line: 1, origin, .. } if origin.ends_with("f_0005.obj")), "{error}");
    // A hole in the numbering is a gap, reported before the frame after it.
    std::fs::remove_file(dir.path().join("f_0005.obj")).unwrap();
    let all = collect(None);
    assert_eq!(all[2], SourceItem::Gap { after_number: 4, missing: vec![5] });
    // Resuming after position 1 gives exactly the tail of the full run.
    assert_eq!(collect(Some(1)), all[2..].to_vec());
    assert_eq!(collect(Some(3)), Vec::<SourceItem>::new());
    // Pacing waits until each frame's time stamp (fake clock: no real waiting).
    let clock = FakeClock::new();
    let mut src = ReplaySource::open(dir.path(), &input, None).unwrap().with_pacing(Box::new(clock.clone()));
    let mut seen = Vec::new();
    while let Some(item) = src.next_item() {
        if let SourceItem::Frame(f) = item {
            seen.push((f.time, clock.now()));
        }
    }
    assert_eq!(seen.len(), 4);
    for (t, now) in seen {
        assert!((t - now).abs() < 1e-12, "frame at {t} yielded at {now}");
    }
}

/// Plain fan triangulation, the oracle of the generated-file properties.
fn fan(polygons: &[Vec<u32>]) -> Vec<[u32; 3]> {
    let mut out = Vec::new();
    for p in polygons {
        for i in 1..p.len() - 1 {
            out.push([p[0], p[i], p[i + 1]]);
        }
    }
    out
}

fn polygons_strategy(v: usize) -> impl Strategy<Value = Vec<Vec<u32>>> {
    proptest::collection::vec(proptest::collection::vec(0..v as u32, 3..7), 0..12)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    /// OBJ text in every face form, with negative indices, tabs, CRLF and comments, reads back to the
    /// written vertices and the oracle's triangles.
    #[test]
    fn generated_obj_reads_as_the_oracle_says(
        (positions, polygons) in proptest::collection::vec(proptest::array::uniform3(any::<f64>().prop_filter("finite", |x| x.is_finite())), 3..20)
            .prop_flat_map(|p| { let n = p.len(); (Just(p), polygons_strategy(n)) }),
        style in proptest::collection::vec((0usize..4, any::<bool>(), 0usize..3), 64),
        crlf in any::<bool>(),
    ) {
        let eol = if crlf { "\r\n" } else { "\n" };
        let mut text = format!("# generated{eol}o thing{eol}");
        for p in &positions {
            text += &format!("v {:?}\t{:?}  {:?}{eol}", p[0], p[1], p[2]);
        }
        text += &format!("vt 0.5 0.5{eol}vn 0 0 1{eol}");
        let v = positions.len() as i64;
        for (i, poly) in polygons.iter().enumerate() {
            let mut line = String::from("f");
            for (j, &x) in poly.iter().enumerate() {
                let (form, negative, sep) = style[(i * 7 + j) % style.len()];
                let n = if negative { x as i64 - v } else { x as i64 + 1 };
                line += [" ", "\t", "   "][sep];
                line += &match form {
                    0 => format!("{n}"),
                    1 => format!("{n}/1"),
                    2 => format!("{n}//1"),
                    _ => format!("{n}/1/1"),
                };
            }
            text += &line;
            text += eol;
        }
        let m = parse_obj(text.as_bytes(), "gen.obj").unwrap();
        prop_assert_eq!(m.positions, positions);
        prop_assert_eq!(m.faces, fan(&polygons));
    }

    /// PLY files of every encoding, coordinate type and list type, written by a plain encoder, read back
    /// to the written geometry.
    #[test]
    fn generated_ply_reads_back_in_every_encoding_and_type(
        (positions, polygons) in proptest::collection::vec(proptest::array::uniform3(any::<f32>().prop_filter("finite", |x| x.is_finite())), 3..40)
            .prop_flat_map(|p| { let n = p.len(); (Just(p), polygons_strategy(n)) }),
        encoding in 0usize..3,
        double in any::<bool>(),
        count_type in 0usize..6,
        item_type in 0usize..6,
        extra in any::<bool>(),
    ) {
        // name, size, and whether it is signed
        const INT_TYPES: [(&str, usize, bool); 6] =
            [("uchar", 1, false), ("char", 1, true), ("ushort", 2, false), ("short", 2, true), ("uint", 4, false), ("int32", 4, true)];
        let (cname, csize, _) = INT_TYPES[count_type];
        let (iname, isize, _) = INT_TYPES[item_type];
        let big = encoding == 2;
        let put_int = |out: &mut Vec<u8>, x: u32, size: usize| {
            let b = if big { x.to_be_bytes() } else { x.to_le_bytes() };
            if big { out.extend_from_slice(&b[4 - size..]) } else { out.extend_from_slice(&b[..size]) }
        };
        let format = ["ascii", "binary_little_endian", "binary_big_endian"][encoding];
        let ftype = if double { "double" } else { "float" };
        let mut out = format!(
            "ply\nformat {format} 1.0\nelement vertex {}\nproperty uchar quality\nproperty {ftype} x\nproperty {ftype} y\n\
             property {ftype} z\nelement face {}\nproperty list {cname} {iname} vertex_indices\n",
            positions.len(), polygons.len()
        ).into_bytes();
        if extra {
            out.extend_from_slice(b"element material 1\nproperty list uchar float weights\nproperty short id\n");
        }
        out.extend_from_slice(b"end_header\n");
        for p in &positions {
            if encoding == 0 {
                let q = p.map(f64::from);
                let line = if double { format!("7 {:?} {:?} {:?}\n", q[0], q[1], q[2]) } else { format!("7 {:?} {:?} {:?}\n", p[0], p[1], p[2]) };
                out.extend(line.bytes());
            } else {
                out.push(7);
                for &x in p {
                    if double {
                        out.extend_from_slice(&if big { f64::from(x).to_be_bytes() } else { f64::from(x).to_le_bytes() });
                    } else {
                        out.extend_from_slice(&if big { x.to_be_bytes() } else { x.to_le_bytes() });
                    }
                }
            }
        }
        for poly in &polygons {
            if encoding == 0 {
                let idx: Vec<String> = poly.iter().map(u32::to_string).collect();
                out.extend(format!("{} {}\n", poly.len(), idx.join(" ")).bytes());
            } else {
                put_int(&mut out, poly.len() as u32, csize);
                for &x in poly {
                    put_int(&mut out, x, isize);
                }
            }
        }
        if extra {
            if encoding == 0 {
                out.extend_from_slice(b"2 0.5 0.25 -3\n");
            } else {
                out.push(2);
                for w in [0.5f32, 0.25] {
                    out.extend_from_slice(&if big { w.to_be_bytes() } else { w.to_le_bytes() });
                }
                out.extend_from_slice(&if big { (-3i16).to_be_bytes() } else { (-3i16).to_le_bytes() });
            }
        }
        let m = parse_ply(&out, "gen.ply").unwrap();
        let want: Vec<Vec3> = positions.iter().map(|p| p.map(f64::from)).collect();
        prop_assert_eq!(m.positions, want);
        prop_assert_eq!(m.faces, fan(&polygons));
    }
}

/// Regression (found by the `ply` fuzz target): an element without properties and a huge count used to
/// make the binary reader loop for ever over zero-byte records.
#[test]
fn an_empty_element_with_a_huge_count_is_skipped_at_once() {
    let mut bytes = b"ply\nformat binary_little_endian 1.0\nelement nothing 9223372036854775807\n\
                      element vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
                      element face 1\nproperty list uchar int vertex_indices\nend_header\n"
        .to_vec();
    for x in [0f32, 0., 0., 1., 0., 0., 0., 1., 0.] {
        bytes.extend_from_slice(&x.to_le_bytes());
    }
    bytes.push(3);
    for i in [0i32, 1, 2] {
        bytes.extend_from_slice(&i.to_le_bytes());
    }
    let m = parse_ply(&bytes, "empty.ply").unwrap();
    assert_eq!(m.faces, vec![[0, 1, 2]]);
    assert_eq!(m.positions.len(), 3);
}
