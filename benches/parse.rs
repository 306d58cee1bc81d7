//! OBJ parsing throughput (MB/s) of `strainmatch::io::parse_obj` against `tobj` on the same bytes:
//! the Sumner horse gallop frame (skipped if `/work/shared/data` is absent) and a large synthetic mesh
//! (a seeded 400 × 400 grid, about 160k vertices and 320k triangles). Both parse from memory; `tobj`
//! gets a `BufRead` over the same buffer, with triangulation on, as a user would call it. Also PLY
//! (binary and ascii) and PC2 for reference.
//!
//! Run: `cargo bench --bench parse`.

use std::hint::black_box;
use std::io::Cursor;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use strainmatch::io::pc2::{parse_pc2, write_pc2};
use strainmatch::io::{PlyFormat, parse_obj, parse_ply, write_obj, write_ply};
use strainmatch::math::Vec3;
use strainmatch::rng::SplitMix64;

fn grid(n: usize, seed: u64) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let mut rng = SplitMix64::new(seed);
    let positions =
        (0..n * n).map(|i| [(i % n) as f64 / n as f64, (i / n) as f64 / n as f64, rng.uniform(-0.05, 0.05)]).collect();
    let mut faces = Vec::with_capacity(2 * n * n);
    for y in 0..n - 1 {
        for x in 0..n - 1 {
            let v = (y * n + x) as u32;
            let n = n as u32;
            faces.push([v, v + 1, v + n]);
            faces.push([v + 1, v + n + 1, v + n]);
        }
    }
    (positions, faces)
}

fn tobj_parse(bytes: &[u8]) -> usize {
    let options = tobj::LoadOptions { triangulate: true, ..Default::default() };
    let (models, _) =
        tobj::load_obj_buf(&mut Cursor::new(bytes), &options, |_| Err(tobj::LoadError::OpenFileFailed)).unwrap();
    models.iter().map(|m| m.mesh.indices.len()).sum()
}

fn bench_obj(c: &mut Criterion, label: &str, bytes: &[u8]) {
    // Same result from both, or the comparison means nothing.
    let ours = parse_obj(bytes, label).unwrap();
    assert_eq!(tobj_parse(bytes), ours.faces.len() * 3);
    let mut g = c.benchmark_group(format!("obj/{label}"));
    g.throughput(Throughput::Bytes(bytes.len() as u64));
    g.sample_size(20);
    g.bench_function("strainmatch", |b| b.iter(|| parse_obj(black_box(bytes), "bench").unwrap().faces.len()));
    g.bench_function("tobj", |b| b.iter(|| tobj_parse(black_box(bytes))));
    g.finish();
}

fn benches(c: &mut Criterion) {
    let horse = std::path::Path::new("/work/shared/data/sumner-horse-gallop/0001.obj");
    match std::fs::read(horse) {
        Ok(bytes) => bench_obj(c, "horse-gallop-0001", &bytes),
        Err(_) => eprintln!("skipping the horse: {} is absent", horse.display()),
    }
    let (positions, faces) = grid(400, 7);
    let mut obj = Vec::new();
    write_obj(&mut obj, &positions, &faces).unwrap();
    bench_obj(c, "grid-400", &obj);

    let mut g = c.benchmark_group("other/grid-400");
    g.sample_size(20);
    for (name, format) in [("ply-binary", PlyFormat::BinaryLittleEndian), ("ply-ascii", PlyFormat::Ascii)] {
        let mut ply = Vec::new();
        write_ply(&mut ply, &positions, &faces, None, format).unwrap();
        g.throughput(Throughput::Bytes(ply.len() as u64));
        g.bench_function(name, |b| b.iter(|| parse_ply(black_box(&ply), "bench").unwrap().faces.len()));
    }
    let frames = vec![positions.clone(); 4];
    let mut pc2 = Vec::new();
    write_pc2(&mut pc2, 0.0, 1.0, &frames).unwrap();
    g.throughput(Throughput::Bytes(pc2.len() as u64));
    g.bench_function("pc2-4-frames", |b| b.iter(|| parse_pc2(black_box(&pc2), "bench").unwrap().1.len()));
    g.finish();
}

criterion_group!(parse, benches);
criterion_main!(parse);
