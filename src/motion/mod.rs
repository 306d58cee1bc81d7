//! Real motions: BVH motion capture ([`bvh`]), forward kinematics and the bone model
//! ([`skeleton`]), a tube character around the bones ([`character`]), linear blend skinning
//! ([`skin`]), key-pose interpolation ([`interpolate`]) and retargeting onto a glTF character's skeleton
//! by joint names ([`retarget`]).
//!
//! These are the tools the paper used to make its test motions: capture skinned onto a mesh, and key
//! poses of one connectivity joined by linear interpolation. Everything here is pure computation
//! except [`bvh::read_bvh`]; writing OBJ frames and the `synth` CLI live elsewhere ([`crate::io`],
//! `main.rs`).

pub mod bvh;
pub mod character;
pub mod interpolate;
pub mod retarget;
pub mod skeleton;
pub mod skin;

/// Why a motion cannot be built from the given inputs.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MotionError {
    /// The BVH data is inconsistent.
    #[error(transparent)]
    Bvh(#[from] bvh::BvhError),
    /// `every` (keep every K-th frame) is zero.
    #[error("--every must be at least 1 (1 keeps every BVH frame)")]
    EveryZero,
    /// `frames_per_pose` is zero.
    #[error("--frames-per-pose must be at least 1 (1 keeps only the key poses)")]
    FramesPerPoseZero,
    /// No key poses were given.
    #[error("no key poses given; pass at least one pose file")]
    NoPoses,
    /// Key poses have different vertex counts.
    #[error("key pose {pose} has {found} vertices, pose 0 has {expected}; key poses must share one connectivity")]
    PoseVertexCount {
        /// 0-based pose index.
        pose: usize,
        /// Vertex count of pose 0.
        expected: usize,
        /// Vertex count of this pose.
        found: usize,
    },
    /// A position is NaN or infinite.
    #[error("{what}: vertex {vertex} has a non-finite coordinate")]
    NonFinite {
        /// Which input (mesh, pose k).
        what: String,
        /// 0-based vertex.
        vertex: usize,
    },
    /// The skeleton has no bone to bind to (every segment has zero length or joins a free joint).
    #[error("the skeleton has no bone of non-zero length to bind a mesh to")]
    NoBones,
    /// The mesh to bind has no vertex or no face.
    #[error("the mesh to bind is empty ({vertices} vertices, {faces} faces)")]
    EmptyMesh {
        /// Vertex count.
        vertices: usize,
        /// Face count.
        faces: usize,
    },
    /// A face refers to a missing vertex.
    #[error("face {face} refers to vertex {vertex}, but the mesh has {vertex_count} vertices")]
    FaceOutOfRange {
        /// Face index.
        face: usize,
        /// Vertex index.
        vertex: u32,
        /// Vertex count.
        vertex_count: usize,
    },
    /// A pose does not come from the skeleton the mesh was bound to.
    #[error(
        "the pose has {found} joints, the binding was made for {expected}; pose and binding must come from one skeleton"
    )]
    PoseMismatch {
        /// Joints of the binding.
        expected: usize,
        /// Joints of the pose.
        found: usize,
    },
    /// Tube parameters that make no mesh.
    #[error("tube parameters: {0}")]
    BadTubeParams(String),
    /// Skinning parameters that make no binding.
    #[error("skinning parameters: {0}")]
    BadSkinParams(String),
}
