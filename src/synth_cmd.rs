//! The `synth` commands: synthetic motions, motion capture skinned onto tubes, a mesh or a glTF character,
//! and interpolated key poses, written as frame directories or point caches ([`strainmatch::synth`],
//! [`strainmatch::motion`]).

use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};

use strainmatch::synth::{MotionKind, MotionParams, generate};

use crate::ConfigArgs;

#[derive(Subcommand)]
pub(crate) enum SynthCommand {
    /// A synthetic motion: bend-middle, bend-two, bend-both, rigid or twist.
    Motion(SynthMotionArgs),
    /// Skin a BVH motion capture onto a mesh (a character of tubes around the bones by default).
    Skin(SynthSkinArgs),
    /// Linear interpolation through key poses of the same connectivity.
    Interpolate(SynthInterpolateArgs),
}

#[derive(Args)]
pub(crate) struct SynthSkinArgs {
    /// The motion capture.
    #[arg(long)]
    bvh: PathBuf,
    /// A mesh in the skeleton's rest pose to bind (OBJ or PLY), or a skinned glTF character (.gltf/.glb)
    /// whose skeleton the motion is retargeted onto by joint names; default: tubes around the bones.
    #[arg(long)]
    mesh: Option<PathBuf>,
    /// Joint-name map for a glTF --mesh: lines `GLTF_JOINT BVH_JOINT` (`#` comments); it wins over the
    /// built-in table of common names.
    #[arg(long, value_name = "FILE")]
    map: Option<PathBuf>,
    /// Output directory (created). With obj, refused if it holds anything, unless --force; with pc2, the
    /// cache joins any others there, and only its own NAME.pc2 and NAME.obj must be new (or --force).
    #[arg(short, long)]
    out: PathBuf,
    /// Write into a non-empty output directory, removing the recordings already in it first (pc2: replace
    /// NAME.pc2 and NAME.obj).
    #[arg(long)]
    force: bool,
    /// Keep every K-th BVH frame.
    #[arg(long, default_value_t = 1)]
    every: usize,
    /// `obj` (one file per frame) or `pc2` (one point cache `DIR/NAME.pc2` with `DIR/NAME.obj`).
    #[arg(long, default_value = "obj")]
    format: String,
    #[command(flatten)]
    config: ConfigArgs,
}

#[derive(Args)]
pub(crate) struct SynthInterpolateArgs {
    /// Key poses in order (OBJ or PLY, same connectivity).
    #[arg(required = true)]
    poses: Vec<PathBuf>,
    /// Output directory (created; refused if it holds anything, unless --force).
    #[arg(short, long)]
    out: PathBuf,
    /// Write into a non-empty output directory, removing the recordings already in it first.
    #[arg(long)]
    force: bool,
    /// Frames from one key pose to the next.
    #[arg(long, default_value_t = 10)]
    frames_per_pose: usize,
    #[command(flatten)]
    config: ConfigArgs,
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
pub(crate) struct SynthMotionArgs {
    /// bend-middle (the paper's cylinder bending in the middle), bend-two (upper part, then lower part),
    /// bend-both (two places at once, like a hip and a knee), rigid (rotation + translation only), twist (a
    /// square bar twisting).
    #[arg(value_parser = MotionKind::from_name)]
    kind: MotionKind,
    /// Output directory (created). With obj, refused if it holds anything, unless --force; frames are
    /// written as 0000.obj, 0001.obj, ... With pc2, the cache joins any others there, and only its own
    /// NAME.pc2 and NAME.obj must be new (or --force).
    #[arg(short, long)]
    out: PathBuf,
    /// Write into a non-empty output directory, removing the recordings already in it first (pc2: replace
    /// NAME.pc2 and NAME.obj).
    #[arg(long)]
    force: bool,
    /// Vertices around the tube.
    #[arg(long, default_value_t = MotionParams::default().around)]
    around: usize,
    /// Rings along the tube.
    #[arg(long, default_value_t = MotionParams::default().rings)]
    rings: usize,
    /// Number of frames.
    #[arg(long, default_value_t = MotionParams::default().frames)]
    frames: usize,
    /// Motion cycles over the sequence.
    #[arg(long, default_value_t = MotionParams::default().speed)]
    speed: f64,
    /// Start phase, a fraction of a cycle.
    #[arg(long, default_value_t = MotionParams::default().phase)]
    phase: f64,
    /// Vertex noise, a fraction of the bounding-box diagonal (at least 0).
    #[arg(long, default_value_t = MotionParams::default().noise, value_parser = non_negative)]
    noise: f64,
    /// Noise seed.
    #[arg(long, default_value_t = MotionParams::default().seed)]
    seed: u64,
    /// Largest bend or twist angle, radians.
    #[arg(long, default_value_t = MotionParams::default().amplitude)]
    amplitude: f64,
    /// `obj` (one file per frame) or `pc2` (one point cache `DIR/NAME.pc2` with `DIR/NAME.obj`, so that many
    /// recordings share a directory: large synthetic libraries).
    #[arg(long, default_value = "obj")]
    format: String,
    /// The recording's name with `--format pc2` (default: the motion's kind).
    #[arg(long, value_name = "NAME")]
    name: Option<String>,
    #[command(flatten)]
    config: ConfigArgs,
}

fn non_negative(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v >= 0.0 && v.is_finite() => Ok(v),
        Ok(v) => Err(format!("{v} is negative or not finite; give a number of at least 0")),
        Err(e) => Err(format!("{s:?} is not a number ({e})")),
    }
}

pub(crate) fn cmd_synth(cmd: SynthCommand) -> Result<()> {
    match cmd {
        SynthCommand::Motion(a) => {
            a.config.load()?;
            let params = MotionParams {
                around: a.around,
                rings: a.rings,
                frames: a.frames,
                speed: a.speed,
                phase: a.phase,
                noise: a.noise,
                seed: a.seed,
                amplitude: a.amplitude,
                shape: None,
            };
            if params.frames == 0 {
                bail!("--frames must be at least 1");
            }
            let seq = generate(a.kind, &params);
            match a.format.as_str() {
                "obj" => {
                    prepare_out(&a.out, a.force)?;
                    write_obj_frames(&a.out, &seq.faces, &seq.frames)?
                }
                "pc2" => {
                    let name = a.name.clone().unwrap_or_else(|| a.kind.name().to_string());
                    write_pc2_recording(&a.out, &name, &seq.faces, &seq.frames, 1.0, a.force)?
                }
                other => bail!("--format {other:?}: expected obj or pc2"),
            }
            eprintln!(
                "wrote {} frames of {} ({} triangles) to {}",
                seq.frames.len(),
                a.kind.name(),
                seq.faces.len(),
                a.out.display()
            );
            Ok(())
        }
        SynthCommand::Skin(a) => {
            let config = a.config.load()?;
            let bvh = strainmatch::motion::bvh::read_bvh(&a.bvh)?;
            let mesh = match &a.mesh {
                Some(p) if strainmatch::gltf::is_gltf_path(p) => None,
                Some(p) => {
                    let m = strainmatch::io::read_mesh_file(p)?;
                    Some((m.positions, m.faces))
                }
                None => None,
            };
            let seq = match &a.mesh {
                Some(p) if strainmatch::gltf::is_gltf_path(p) => retarget_sequence(&bvh, p, a.map.as_deref(), a.every)?,
                _ => strainmatch::motion::skin::skin_sequence(&bvh, mesh, a.every)?,
            };
            match a.format.as_str() {
                "obj" => {
                    prepare_out(&a.out, a.force)?;
                    write_obj_frames(&a.out, &seq.faces, &seq.frames)?
                }
                "pc2" => {
                    let name = strainmatch::batch::sequence_name(&a.bvh);
                    // One sample every `every` frames of the capture, which runs at 1 / frame_time fps.
                    write_pc2_recording(&a.out, &name, &seq.faces, &seq.frames, a.every as f32, a.force)?;
                    let fps = if bvh.frame_time > 0.0 { 1.0 / bvh.frame_time } else { 30.0 };
                    if (fps - config.input.fps).abs() > 1e-6 * fps {
                        eprintln!("note: the capture runs at {fps} fps; read the cache with --set input.fps={fps}");
                    }
                }
                other => bail!("--format {other:?}: expected obj or pc2"),
            }
            eprintln!("wrote {} frames ({} triangles) to {}", seq.frames.len(), seq.faces.len(), a.out.display());
            Ok(())
        }
        SynthCommand::Interpolate(a) => {
            a.config.load()?;
            let mut poses = Vec::new();
            let mut faces: Option<Vec<[u32; 3]>> = None;
            for p in &a.poses {
                let m = strainmatch::io::read_mesh_file(p)?;
                match &faces {
                    None => faces = Some(m.faces),
                    Some(f) if *f != m.faces => bail!(
                        "{}: faces differ from {}; key poses must share connectivity",
                        p.display(),
                        a.poses[0].display()
                    ),
                    Some(_) => {}
                }
                poses.push(m.positions);
            }
            let frames = strainmatch::motion::interpolate::interpolate_poses(&poses, a.frames_per_pose)?;
            prepare_out(&a.out, a.force)?;
            write_obj_frames(&a.out, faces.as_deref().unwrap_or_default(), &frames)?;
            eprintln!("wrote {} frames to {}", frames.len(), a.out.display());
            Ok(())
        }
    }
}

/// Creates `dir` or checks that it may be written ([`strainmatch::outdir`]); says what --force removed.
fn prepare_out(dir: &Path, force: bool) -> Result<()> {
    let removed = strainmatch::outdir::prepare(dir, force)?;
    if !removed.is_empty() {
        eprintln!("--force: removed {} recording file(s) from {}", removed.len(), dir.display());
    }
    Ok(())
}

/// A BVH retargeted onto the skinned glTF character `mesh` (joint names, optional map file).
fn retarget_sequence(
    bvh: &strainmatch::motion::bvh::Bvh,
    mesh: &Path,
    map: Option<&Path>,
    every: usize,
) -> Result<strainmatch::motion::skin::SkinnedSequence> {
    use strainmatch::motion::retarget::{JointMap, Retarget, parse_map};
    let (file, _) = strainmatch::gltf::split_animation(mesh);
    let asset = strainmatch::gltf::Asset::open(&file)?;
    let scene = strainmatch::gltf::Scene::from_asset(&asset)?;
    let explicit = match map {
        Some(p) => {
            let text = fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            parse_map(&text, &p.display().to_string())?
        }
        None => Vec::new(),
    };
    let origin = map.map_or_else(String::new, |p| p.display().to_string());
    let joint_map = JointMap::build(&scene, bvh, &explicit, &origin)?;
    let names = scene.node_names();
    let unmapped = scene.skin_joints().flatten().filter(|j| !joint_map.pairs.iter().any(|p| p.0 == **j)).count();
    for &(g, b) in &joint_map.pairs {
        tracing::info!(gltf = %names[g], bvh = %bvh.joints[b].name, "joint mapped");
    }
    eprintln!(
        "retargeting: {} joints mapped, {unmapped} follow their parent (RUST_LOG=info lists the pairs)",
        joint_map.pairs.len()
    );
    let retarget = Retarget::new(&scene, bvh, joint_map);
    let frames = retarget.frames(&scene, bvh, every)?;
    Ok(strainmatch::motion::skin::SkinnedSequence {
        faces: scene.faces().to_vec(),
        frames,
        frame_time: bvh.frame_time * every as f64,
    })
}

/// Writes frames as `DIR/0000.obj`, `DIR/0001.obj`, ...
/// Writes `DIR/NAME.pc2` (samples `sample_step` frames apart) with its mesh `DIR/NAME.obj`. A point cache is
/// one recording among others: only its own two files must be new (or `force`).
fn write_pc2_recording(
    dir: &Path,
    name: &str,
    faces: &[[u32; 3]],
    frames: &[Vec<strainmatch::math::Vec3>],
    sample_step: f32,
    force: bool,
) -> Result<()> {
    let files = [format!("{name}.obj"), format!("{name}.pc2")];
    strainmatch::outdir::prepare_files(dir, &[&files[0], &files[1]], force)?;
    let mut w = BufWriter::new(fs::File::create(dir.join(&files[0]))?);
    strainmatch::io::write_obj(&mut w, &frames[0], faces)?;
    w.flush()?;
    let mut w = BufWriter::new(fs::File::create(dir.join(&files[1]))?);
    strainmatch::io::pc2::write_pc2(&mut w, 0.0, sample_step, frames)?;
    w.flush()?;
    Ok(())
}

fn write_obj_frames(dir: &Path, faces: &[[u32; 3]], frames: &[Vec<strainmatch::math::Vec3>]) -> Result<()> {
    strainmatch::io::write_obj_frames(dir, faces, frames)
        .with_context(|| format!("writing frames to {}", dir.display()))
}
