//! Real motions: BVH motion capture, skinning, key-pose interpolation (filled in by the motion work).
