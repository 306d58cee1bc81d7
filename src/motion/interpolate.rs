//! Key-pose interpolation ([`interpolate_poses`]): linear interpolation through key poses of one
//! connectivity, as the paper made its "Head" and "Face_1" sequences.
//!
//! Owns only the positions; checking that the poses' faces agree is the caller's (the reader knows
//! the faces). No I/O.

use crate::math::Vec3;
use crate::motion::MotionError;

/// Frames through `poses` in order: pose 0, then `frames_per_pose` steps to each next key pose, the
/// last step landing exactly on it. The result has `(n − 1) · frames_per_pose + 1` frames for `n`
/// poses, and frame `k · frames_per_pose` equals key pose `k` bit for bit.
pub fn interpolate_poses(poses: &[Vec<Vec3>], frames_per_pose: usize) -> Result<Vec<Vec<Vec3>>, MotionError> {
    if frames_per_pose == 0 {
        return Err(MotionError::FramesPerPoseZero);
    }
    let first = poses.first().ok_or(MotionError::NoPoses)?;
    for (pose, positions) in poses.iter().enumerate() {
        if positions.len() != first.len() {
            return Err(MotionError::PoseVertexCount { pose, expected: first.len(), found: positions.len() });
        }
        if let Some(vertex) = positions.iter().position(|p| p.iter().any(|c| !c.is_finite())) {
            return Err(MotionError::NonFinite { what: format!("key pose {pose}"), vertex });
        }
    }
    let mut frames = Vec::with_capacity((poses.len() - 1) * frames_per_pose + 1);
    for pair in poses.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        frames.push(a.clone());
        for step in 1..frames_per_pose {
            let t = step as f64 / frames_per_pose as f64;
            // (1 − t)·a + t·b rather than a + t·(b − a): exact at both ends.
            frames.push(
                a.iter()
                    .zip(b)
                    .map(|(p, q)| {
                        [(1.0 - t) * p[0] + t * q[0], (1.0 - t) * p[1] + t * q[1], (1.0 - t) * p[2] + t * q[2]]
                    })
                    .collect(),
            );
        }
    }
    frames.push(poses[poses.len() - 1].clone());
    Ok(frames)
}
