//! Scalar and vector aliases shared by every stage, and the numeric tolerances the project relies on.
//!
//! Positions are stored as plain `[f64; 3]` arrays (cheap to copy, trivially laid out for the strain
//! kernel); `nalgebra` types are used where linear algebra is done (PCA, tests).

/// The scalar used for geometry and strain.
pub type Real = f64;

/// A 3-D point or vector as stored in frames.
pub type Vec3 = [Real; 3];

/// `a - b`.
#[inline(always)]
pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Cross product `a × b`.
#[inline(always)]
pub fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// Dot product.
#[inline(always)]
pub fn dot(a: Vec3, b: Vec3) -> Real {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Euclidean norm.
#[inline(always)]
pub fn norm(a: Vec3) -> Real {
    dot(a, a).sqrt()
}

/// Area of the triangle `(a, b, c)`.
#[inline]
pub fn triangle_area(a: Vec3, b: Vec3, c: Vec3) -> Real {
    0.5 * norm(cross(sub(b, a), sub(c, a)))
}
