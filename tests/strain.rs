//! Strain kernel: closed-form cases, invariances, degenerate input, and agreement with a plain nalgebra
//! implementation (F = W·V⁻¹, symmetric eigen-decomposition of FᵀF) on random deformations.

use nalgebra::{Matrix3, Rotation3, Vector3};
use proptest::prelude::*;
use strainmatch::config::StrainSettings;
use strainmatch::math::Vec3;
use strainmatch::mesh::Topology;
use strainmatch::strain::StrainKernel;

/// Excess strain the textbook way, for one triangle.
fn reference_strain(v: [Vec3; 3], w: [Vec3; 3]) -> f64 {
    let edge_matrix = |p: [Vec3; 3]| {
        let a = Vector3::from(p[1]) - Vector3::from(p[0]);
        let b = Vector3::from(p[2]) - Vector3::from(p[0]);
        let n = a.cross(&b);
        let d = n / n.norm().sqrt();
        Matrix3::from_columns(&[a, b, d])
    };
    let f = edge_matrix(w) * edge_matrix(v).try_inverse().expect("non-degenerate");
    let c = f.transpose() * f;
    let eig = c.symmetric_eigen().eigenvalues;
    let (l1, l3) = (eig.max(), eig.min());
    l1 + 1.0 / l3 - 2.0
}

/// Runs the kernel over two frames of a mesh and returns the second frame's strain.
fn kernel_strain(faces: Vec<[u32; 3]>, before: &[Vec3], after: &[Vec3]) -> Vec<f64> {
    let topo = Topology::new(before.len(), faces).unwrap();
    let mut k = StrainKernel::new(&topo, &StrainSettings::default());
    let n = topo.triangle_count();
    let (mut s, mut a) = (vec![0.0; n], vec![0.0; n]);
    let c0 = k.push(before, &mut s, &mut a);
    assert!(s.iter().all(|&e| e == 0.0), "first frame has no predecessor: all zero");
    assert_eq!(c0.degenerate, 0);
    k.push(after, &mut s, &mut a);
    s
}

/// A random closed-ish mesh: a grid of `w × h` vertices with jittered heights.
fn grid(w: usize, h: usize, jitter: &[f64]) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let mut pos = Vec::new();
    for j in 0..h {
        for i in 0..w {
            let k = j * w + i;
            pos.push([i as f64, j as f64, jitter[k % jitter.len()]]);
        }
    }
    let mut faces = Vec::new();
    for j in 0..h - 1 {
        for i in 0..w - 1 {
            let a = (j * w + i) as u32;
            faces.push([a, a + 1, a + w as u32 + 1]);
            faces.push([a, a + w as u32 + 1, a + w as u32]);
        }
    }
    (pos, faces)
}

fn apply(m: &Matrix3<f64>, t: Vector3<f64>, pos: &[Vec3]) -> Vec<Vec3> {
    pos.iter().map(|p| (m * Vector3::from(*p) + t).into()).collect()
}

fn rotation(axis: [f64; 3], angle: f64) -> Matrix3<f64> {
    let axis = Vector3::from(axis);
    let axis = if axis.norm() < 1e-6 { Vector3::z() } else { axis };
    *Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle).matrix()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn rigid_motions_give_zero_strain(
        jitter in prop::collection::vec(-0.5f64..0.5, 30),
        axis in prop::array::uniform3(-1.0f64..1.0),
        angle in -3.1f64..3.1,
        t in prop::array::uniform3(-100.0f64..100.0),
    ) {
        let (pos, faces) = grid(6, 5, &jitter);
        let moved = apply(&rotation(axis, angle), Vector3::from(t), &pos);
        for e in kernel_strain(faces, &pos, &moved) {
            prop_assert!(e < 1e-9, "rigid motion gave strain {e}");
        }
    }

    #[test]
    fn strain_is_invariant_to_a_global_rigid_transform_of_both_frames(
        jitter in prop::collection::vec(-0.5f64..0.5, 30),
        deform in prop::collection::vec(-0.2f64..0.2, 90),
        axis in prop::array::uniform3(-1.0f64..1.0),
        angle in -3.1f64..3.1,
        t in prop::array::uniform3(-10.0f64..10.0),
    ) {
        let (pos, faces) = grid(6, 5, &jitter);
        let after: Vec<Vec3> = pos.iter().enumerate()
            .map(|(i, p)| [p[0] + deform[3 * i], p[1] + deform[3 * i + 1], p[2] + deform[3 * i + 2]]).collect();
        let r = rotation(axis, angle);
        let base = kernel_strain(faces.clone(), &pos, &after);
        let moved = kernel_strain(faces, &apply(&r, Vector3::from(t), &pos), &apply(&r, Vector3::from(t), &after));
        for (a, b) in base.iter().zip(&moved) {
            prop_assert!((a - b).abs() <= 1e-8 * (1.0 + a.abs()), "{a} vs {b}");
        }
    }

    #[test]
    fn kernel_equals_the_textbook_computation(
        jitter in prop::collection::vec(-0.5f64..0.5, 30),
        deform in prop::collection::vec(-0.3f64..0.3, 90),
    ) {
        let (pos, faces) = grid(6, 5, &jitter);
        let after: Vec<Vec3> = pos.iter().enumerate()
            .map(|(i, p)| [p[0] + deform[3 * i], p[1] + deform[3 * i + 1], p[2] + deform[3 * i + 2]]).collect();
        let got = kernel_strain(faces.clone(), &pos, &after);
        for (t, f) in faces.iter().enumerate() {
            let v = [pos[f[0] as usize], pos[f[1] as usize], pos[f[2] as usize]];
            let w = [after[f[0] as usize], after[f[1] as usize], after[f[2] as usize]];
            let want = reference_strain(v, w);
            if want < 1e3 {
                prop_assert!((got[t] - want).abs() <= 1e-9 * (1.0 + want), "triangle {t}: {} vs {want}", got[t]);
            }
        }
    }

    #[test]
    fn uniform_scale_gives_the_closed_form(s in 0.2f64..5.0, jitter in prop::collection::vec(-0.5f64..0.5, 30)) {
        let (pos, faces) = grid(6, 5, &jitter);
        let scaled = apply(&(Matrix3::identity() * s), Vector3::zeros(), &pos);
        let want = s * s + 1.0 / (s * s) - 2.0;
        for e in kernel_strain(faces, &pos, &scaled) {
            prop_assert!((e - want).abs() <= 1e-9 * (1.0 + want), "{e} vs {want}");
        }
    }
}

#[test]
fn a_known_stretch_gives_known_eigenvalues() {
    // Stretch the plane z = 0 by 2 along x: F = diag(2, 1, √2) (the fourth vertex scales with √area),
    // C = diag(4, 1, 2): λ1 = 4, λ3 = 1, e = 4 + 1 - 2 = 3.
    let pos = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let stretched: Vec<Vec3> = pos.iter().map(|p| [2.0 * p[0], p[1], p[2]]).collect();
    let e = kernel_strain(vec![[0, 1, 2]], &pos, &stretched)[0];
    assert!((e - 3.0).abs() < 1e-12, "{e}");
    // Shrink by 1/2 along y: F = diag(1, 1/2, 1/√2), C = diag(1, 1/4, 1/2): e = 1 + 4 - 2 = 3.
    let squashed: Vec<Vec3> = pos.iter().map(|p| [p[0], 0.5 * p[1], p[2]]).collect();
    let e = kernel_strain(vec![[0, 1, 2]], &pos, &squashed)[0];
    assert!((e - 3.0).abs() < 1e-12, "{e}");
}

#[test]
fn zero_area_triangles_never_give_nan() {
    let topo = Topology::new(4, vec![[0, 1, 2], [0, 1, 3]]).unwrap();
    let mut k = StrainKernel::new(&topo, &StrainSettings { cap: 1e3 });
    let (mut s, mut a) = (vec![0.0; 2], vec![0.0; 2]);
    // Triangle 0 collinear (zero area) at the first frame, triangle 1 collapses at the second.
    let f0 = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let f1 = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 1.0, 0.0], [0.5, 0.0, 0.0]];
    let f2 = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 1.0, 0.0], [0.0, 1.0, 0.0]];
    k.push(&f0, &mut s, &mut a);
    let c = k.push(&f1, &mut s, &mut a);
    assert_eq!(s[0], 0.0, "zero area at p-1 gives 0");
    assert_eq!(c.degenerate, 1);
    assert_eq!(s[1], 1e3, "collapse is capped");
    assert_eq!(c.capped, 1);
    let c = k.push(&f2, &mut s, &mut a);
    assert!(s.iter().all(|e| e.is_finite()));
    assert_eq!(s[1], 0.0, "triangle 1 was degenerate at p-1");
    assert_eq!(c.degenerate, 1);
    // All-NaN-free on a fully collapsed frame too.
    let k2 = [[0.0; 3]; 4];
    k.push(&k2, &mut s, &mut a);
    assert!(s.iter().all(|e| e.is_finite() && *e >= 0.0));
}
