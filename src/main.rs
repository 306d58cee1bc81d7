//! The `strainmatch` command line: parses arguments, loads the configuration, sets up logging and
//! progress bars, and calls the library. The only place that uses `anyhow`; a closed stdout (broken pipe)
//! is a clean exit.

use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

mod eval_cmd;

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::sync::Arc;
use std::sync::atomic::Ordering;

use strainmatch::checkpoint::{CheckpointStore, FileStore};
use strainmatch::codebook::Codebook;
use strainmatch::config::Config;
use strainmatch::events::Event;
use strainmatch::export::{SegmentOutputs, matrix_csv};
use strainmatch::live_view::{self, Console, LiveView};
use strainmatch::pipeline::{PostSettings, PostStage};
use strainmatch::render;
use strainmatch::report::{self, FrameTally, Outcome};
use strainmatch::runtime::live::{self, Start, Stream};
use strainmatch::sinks::{Inspect, JsonLines, Sink};
use strainmatch::sources::replay::ReplaySource;
use strainmatch::sources::watch::WatchSource;
use strainmatch::sources::{FrameSource, SourceItem, SystemClock};
use strainmatch::synth::{MotionKind, MotionParams, generate};

/// Version and the commit it was built from (build.rs; "unknown commit" outside a git checkout).
const VERSION: &str = env!("STRAINMATCH_VERSION");

#[derive(Parser)]
#[command(
    name = "strainmatch",
    version = VERSION,
    after_long_help = report::EXIT_CODES_HELP,
    about = "Tell, live, which known motions an animated triangle mesh is performing."
)]
#[command(long_about = "Tell, live, which known motions an animated triangle mesh is performing.\n\n\
    Implements Luo, Cordier & Seo, \"Similarity of Deforming Meshes Based on Spatio-temporal Segmentation\" \
    (3DOR 2014) as a streaming processor: per-triangle strain, deformed/rigid labels, spatio-temporal \
    segments, key-frame graphs, a codebook of graph labels and Smith-Waterman matching.\n\n\
    Every command that writes a result takes -o/--out FILE for its main one (for segment, watch and replay: \
    the events, which go to stdout without it); frame warnings and logs go to stderr.\n\n\
    Logging: set RUST_LOG (e.g. RUST_LOG=strainmatch=debug). The method and its departures from the paper: \
    docs/method.md in the source repository. Man page: `strainmatch man > strainmatch.1`; shell completions: \
    `strainmatch completions bash` (or zsh, fish, elvish, powershell).")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Options every command takes.
#[derive(Args, Clone, Default)]
struct ConfigArgs {
    /// TOML configuration file (`strainmatch config` prints every key with its default and what it does).
    #[arg(long, value_name = "FILE", global = true)]
    config: Option<PathBuf>,
    /// Override one key, e.g. --set segments.max_lag=unlimited (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE", global = true)]
    set: Vec<String>,
    /// The animation of a glTF recording given without `#ANIMATION` (sets input.animation).
    #[arg(long, value_name = "NAME", global = true)]
    animation: Option<String>,
    /// Frame rate: time stamps of frame files, sampling rate of glTF animations (sets input.fps).
    #[arg(long, value_name = "FPS", global = true)]
    fps: Option<f64>,
}

impl ConfigArgs {
    fn load(&self) -> Result<Config> {
        Ok(Config::load(self.config.as_deref(), &self.sets())?)
    }

    /// `--set` overrides with `--animation` and `--fps` appended as theirs.
    fn sets(&self) -> Vec<String> {
        let mut set = self.set.clone();
        set.extend(self.animation.iter().map(|a| format!("input.animation={a}")));
        set.extend(self.fps.iter().map(|f| format!("input.fps={f}")));
        set
    }
}

#[derive(Subcommand)]
enum Command {
    /// No input needed: synthesise a library of motions, build a codebook, stream a live sequence that
    /// changes motion, and show which reference matches as it goes.
    Demo(DemoArgs),
    /// Segment a recorded sequence: key-frame graph events as JSON Lines, and optional dumps and pictures.
    Segment(SegmentArgs),
    /// Build or inspect a library (codebook) of reference motions.
    #[command(subcommand)]
    Library(LibraryCommand),
    /// The similarity matrix of a set of recorded sequences, with temporal alignments.
    Similarity(SimilarityArgs),
    /// Follow a directory that another program fills with frames, and match live.
    Watch(LiveArgs),
    /// Replay a recording through the live pipeline (optionally at its own pace).
    Replay(ReplayArgs),
    /// Write synthetic or captured deforming meshes as a directory of frames.
    #[command(subcommand)]
    Synth(SynthCommand),
    /// Retrieval quality over ROOT/CLASS/SEQUENCE: NN accuracy, mAP, within/between-class similarity.
    Eval(eval_cmd::EvalArgs),
    /// Print a shell completion script (bash, zsh, fish, elvish, powershell) to stdout.
    Completions {
        /// The shell.
        shell: clap_complete::Shell,
    },
    /// Print the man page (roff) to stdout: `strainmatch man > strainmatch.1`.
    Man,
    /// Print the configuration. Without --config or --set: every key with its default and what it does
    /// (the documented defaults file). With them: the effective configuration (defaults, preset, file,
    /// --set) as TOML, ready for --config.
    Config(ConfigCmdArgs),
}

#[derive(Args)]
struct ConfigCmdArgs {
    #[command(flatten)]
    config: ConfigArgs,
}

#[derive(Args)]
struct DemoArgs {
    /// Output folder for the events, the library, the heat map and the space-time picture.
    #[arg(short, long, default_value = "strainmatch-demo")]
    out: PathBuf,
    /// No live view on the terminal.
    #[arg(long, short)]
    quiet: bool,
    #[command(flatten)]
    config: ConfigArgs,
}

#[derive(Subcommand)]
enum LibraryCommand {
    /// Segment reference sequences and train a codebook over their key-frame graphs.
    Build(LibraryBuildArgs),
    /// Print a library: K, prototypes, and each reference's label sequence.
    Show(LibraryShowArgs),
}

#[derive(Args)]
struct LibraryBuildArgs {
    /// Reference recordings (directories of frames, .pc2 files, or glTF animations FILE.gltf#ANIMATION),
    /// each PATH or NAME=PATH. A default name
    /// is the folder or file name, with its parent folders when that name is generic (OBJ, frames, ...) or
    /// given twice; two references with one name are an error.
    #[arg(required = true, value_name = "[NAME=]SEQ")]
    seqs: Vec<String>,
    /// Where to write the library (JSON).
    #[arg(short, long)]
    out: PathBuf,
    /// Skip recordings that cannot be read and use those with rejected frames without them (they are
    /// listed, and the exit code is 3); without it, any such recording stops the command.
    #[arg(long)]
    keep_going: bool,
    #[command(flatten)]
    config: ConfigArgs,
}

#[derive(Args)]
struct LibraryShowArgs {
    /// A library written by `library build`.
    library: PathBuf,
    #[command(flatten)]
    config: ConfigArgs,
}

#[derive(Args)]
struct SimilarityArgs {
    /// Recordings to compare, each PATH or NAME=PATH (names as in `library build`).
    #[arg(required = true, value_name = "[NAME=]SEQ")]
    seqs: Vec<String>,
    /// `library` (one codebook over all) or `pairwise` (one per pair); overrides codebook.mode
    /// [default: codebook.mode, which is library].
    #[arg(long, value_parser = ["library", "pairwise"])]
    mode: Option<String>,
    /// Skip recordings that cannot be read and use those with rejected frames without them (listed; exit
    /// code 3).
    #[arg(long)]
    keep_going: bool,
    /// Write the matrix as CSV (stdout gets a table otherwise).
    #[arg(short, long, value_name = "matrix.csv")]
    out: Option<PathBuf>,
    /// Write the matrix as a heat map PNG (names and values in %).
    #[arg(long, value_name = "matrix.png")]
    heatmap: Option<PathBuf>,
    /// Write the label sequences, D, and per pair δ, ρ and the aligned key frames as JSON.
    #[arg(long, value_name = "explain.json")]
    explain: Option<PathBuf>,
    #[command(flatten)]
    config: ConfigArgs,
}

/// Options of the live commands.
#[derive(Args)]
struct LiveCommon {
    /// A library to match against (from `library build`); without it, key frames are not labelled.
    #[arg(long, short)]
    library: Option<PathBuf>,
    /// Write events here instead of stdout (with --state, needed for an exact continuation of the log).
    #[arg(long, short = 'o', visible_alias = "out", value_name = "FILE")]
    events: Option<PathBuf>,
    /// No live view (on by default when stdout or stderr is a terminal). Frame warnings are still shown.
    #[arg(long, short)]
    quiet: bool,
    /// Save the whole pipeline state here every checkpoint.every frames and at shutdown; if the file
    /// exists, resume after the last input it holds and continue the event log exactly.
    #[arg(long, value_name = "FILE")]
    state: Option<PathBuf>,
    /// Bounded channel capacity between stages.
    #[arg(long, default_value_t = 16)]
    capacity: usize,
    /// Start over: forget the state in --state (even one made for another recording or configuration)
    /// and write a new event log.
    #[arg(long)]
    restart: bool,
}

#[derive(Args)]
struct LiveArgs {
    /// The directory to follow (files already there are processed first, in order). SIGINT or SIGTERM
    /// drains the pipeline and exits 0.
    dir: PathBuf,
    #[command(flatten)]
    live: LiveCommon,
    #[command(flatten)]
    config: ConfigArgs,
}

#[derive(Args)]
struct ReplayArgs {
    /// A recording: a directory of frames, a .pc2 file (with a mesh of the same name beside it), or a
    /// .gltf/.glb animation (FILE.gltf#ANIMATION or --animation).
    seq: PathBuf,
    /// Pace the replay at the recording's own rate.
    #[arg(long)]
    realtime: bool,
    #[command(flatten)]
    live: LiveCommon,
    #[command(flatten)]
    config: ConfigArgs,
}

#[derive(Args)]
struct SegmentArgs {
    /// A directory of per-frame OBJ/PLY files (ordered by the last number in the name), a .pc2 file, or a
    /// .gltf/.glb animation (FILE.gltf#ANIMATION or --animation; sampled at input.fps).
    seq: PathBuf,
    /// Write events here instead of stdout.
    #[arg(long, short = 'o', visible_alias = "out", value_name = "FILE")]
    events: Option<PathBuf>,
    /// Excess strain, frames × triangles, f64 NPY.
    #[arg(long, value_name = "F.npy")]
    dump_strain: Option<PathBuf>,
    /// Strain signatures (`[signature]`), frames × bins, f64 NPY.
    #[arg(long, value_name = "F.npy")]
    dump_signature: Option<PathBuf>,
    /// Labels (1 = deformed), frames × triangles, u8 NPY.
    #[arg(long, value_name = "F.npy")]
    dump_labels: Option<PathBuf>,
    /// The ST mask (1 = inside a significant segment's rectangle), frames × triangles, u8 NPY.
    #[arg(long, value_name = "F.npy")]
    dump_st: Option<PathBuf>,
    /// The space-time picture (time → right, triangles ↓; red deformed, blue rigid, pink segmented,
    /// grey noise, yellow segment rectangles), with a title, frame and time ticks and a legend.
    #[arg(long, value_name = "F.png")]
    image: Option<PathBuf>,
    /// Write each key-frame graph as Graphviz DOT into this directory.
    #[arg(long, value_name = "DIR")]
    dot_dir: Option<PathBuf>,
    /// Write every frame as a binary PLY with face colours (red deformed, pink segmented, grey noise, blue
    /// rigid) into this directory (re-reads the recording after segmenting it).
    #[arg(long, value_name = "DIR")]
    ply_dir: Option<PathBuf>,
    /// Write the sequence as a labelled glTF binary (one node per frame with the labels as vertex
    /// colours, shown in turn by a STEP animation; opens in Blender and glTF viewers).
    #[arg(long, value_name = "F.glb")]
    gltf_out: Option<PathBuf>,
    /// A library (from `library build`): key frames get their codebook label, and match events follow.
    #[arg(long, short)]
    library: Option<PathBuf>,
    #[command(flatten)]
    config: ConfigArgs,
}

#[derive(Subcommand)]
enum SynthCommand {
    /// A synthetic motion: bend-middle, bend-two, bend-both, rigid or twist.
    Motion(SynthMotionArgs),
    /// Skin a BVH motion capture onto a mesh (a character of tubes around the bones by default).
    Skin(SynthSkinArgs),
    /// Linear interpolation through key poses of the same connectivity.
    Interpolate(SynthInterpolateArgs),
}

#[derive(Args)]
struct SynthSkinArgs {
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
struct SynthInterpolateArgs {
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
struct SynthMotionArgs {
    /// bend-middle (the paper's cylinder bending in the middle), bend-two (upper part, then lower part),
    /// bend-both (two places at once, like a hip and a knee), rigid (rotation + translation only), twist (a
    /// square bar twisting).
    #[arg(value_parser = MotionKind::from_name)]
    kind: MotionKind,
    /// Output directory (created; refused if it holds anything, unless --force); frames are written as
    /// 0000.obj, 0001.obj, ...
    #[arg(short, long)]
    out: PathBuf,
    /// Write into a non-empty output directory, removing the recordings already in it first.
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

/// Writes `events` as a new JSON Lines log at `path` (stdout without one).
fn write_events(path: Option<&Path>, events: impl IntoIterator<Item = Event>) -> Result<()> {
    let mut sink = JsonLines::new(path);
    for e in events {
        sink.event(e)?;
    }
    sink.flush()?;
    Ok(())
}

fn progress_bar(total: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{prefix:>12} [{bar:30}] {pos}/{len} {msg} ({eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(what.to_string());
    bar
}

fn cmd_segment(args: SegmentArgs) -> Result<Outcome> {
    let config = args.config.load()?;
    let outputs = SegmentOutputs {
        strain: args.dump_strain,
        labels: args.dump_labels,
        st: args.dump_st,
        image: args.image,
        ply_dir: args.ply_dir,
        dot_dir: args.dot_dir,
        gltf: args.gltf_out,
        signature: args.dump_signature,
    };
    let post = match &args.library {
        Some(p) => Some(PostStage::with_codebook(Arc::new(Codebook::load(p)?), &PostSettings::from(&config))?),
        None => None,
    };
    let bar = progress_bar(0, "segment");
    let run =
        strainmatch::batch::segment_sequence_with(&args.seq, &config, outputs.keep(), post, &mut |done, total| {
            bar.set_length(total);
            bar.set_position(done);
        })?;
    bar.finish_and_clear();
    let mut tally = FrameTally::new(config.input.on_error);
    for e in &run.events {
        if let Some(warning) = tally.observe(e) {
            eprintln!("{warning}");
        }
    }
    write_events(args.events.as_deref(), run.events.iter().cloned())?;
    outputs.write(&args.seq, &config, &run)?;
    tracing::info!(sequence = %run.name, frames = run.frames.len(), key_frames = run.key_frames().len(), "segmented");
    Ok(tally.outcome())
}

fn cmd_synth(cmd: SynthCommand) -> Result<()> {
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
            prepare_out(&a.out, a.force)?;
            let seq = generate(a.kind, &params);
            write_obj_frames(&a.out, &seq.faces, &seq.frames)?;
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
                    // A point cache is one recording among others: only its own two files must be new.
                    let name = strainmatch::batch::sequence_name(&a.bvh);
                    let files = [format!("{name}.obj"), format!("{name}.pc2")];
                    strainmatch::outdir::prepare_files(&a.out, &[&files[0], &files[1]], a.force)?;
                    let mut w = BufWriter::new(fs::File::create(a.out.join(format!("{name}.obj")))?);
                    strainmatch::io::write_obj(&mut w, &seq.frames[0], &seq.faces)?;
                    w.flush()?;
                    let mut w = BufWriter::new(fs::File::create(a.out.join(format!("{name}.pc2")))?);
                    // One sample every `every` frames of the capture, which runs at 1 / frame_time fps.
                    strainmatch::io::pc2::write_pc2(&mut w, 0.0, a.every as f32, &seq.frames)?;
                    w.flush()?;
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
fn write_obj_frames(dir: &Path, faces: &[[u32; 3]], frames: &[Vec<strainmatch::math::Vec3>]) -> Result<()> {
    strainmatch::io::write_obj_frames(dir, faces, frames)
        .with_context(|| format!("writing frames to {}", dir.display()))
}

fn stderr_is_terminal() -> bool {
    use std::io::IsTerminal;
    std::io::stderr().is_terminal()
}

fn stdout_is_terminal() -> bool {
    use std::io::IsTerminal;
    std::io::stdout().is_terminal()
}

fn cmd_demo(args: DemoArgs) -> Result<Outcome> {
    let mut sets: Vec<String> = strainmatch::demo::DEMO_OVERRIDES.iter().map(|s| s.to_string()).collect();
    sets.extend(args.config.sets());
    let config = Config::load(args.config.config.as_deref(), &sets)?;
    let out = &args.out;
    fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    // The demo's view is its output: on stdout, no status line (the stream is fast). Matches come every
    // frame with the signature metric, so it shows a line per change of the best reference, as `watch` does.
    let view = (!args.quiet).then(|| (LiveView::new(false), live_view::ViewTarget::Stdout));
    let mut console = Console::new(view, false, FrameTally::new(config.input.on_error));
    if !args.quiet {
        println!(
            "strainmatch demo: a library of 3 motions × 4 variants (bend in the middle, bend at two places, twist"
        );
        println!(
            "at the end), then a live stream: bend-middle for 2 cycles, then twist. Best reference when it changes:"
        );
    }
    let result = strainmatch::demo::run_demo(&config, &mut |e| console.event(e))?;
    let outcome = console.finish();
    write_events(Some(&out.join("events.jsonl")), result.live_events.iter().cloned())?;
    result.codebook.save(out.join("library.json"))?;
    let r = &result.similarity;
    render::heat_map(&r.names, &r.rho, None).write_png(&out.join("similarity.png"))?;
    fs::write(out.join("similarity.csv"), matrix_csv(&r.names, &r.rho))?;
    let live = &result.live_run;
    live.figure("demo live stream: bend-middle, then twist").write_png(&out.join("space_time.png"))?;
    let latency = result.switch_latency();
    println!(
        "\nthe motion changed at frame {}; the live view switched to {} {}.",
        result.change_frame,
        result.live_classes.1,
        match (latency, result.switch_frames()) {
            (Some(k), Some(f)) => format!("after {f} frame(s), {k} match event(s)"),
            _ => "not at all".into(),
        }
    );
    println!(
        "wrote events.jsonl, library.json, similarity.png, similarity.csv and space_time.png to {}",
        out.display()
    );
    Ok(outcome)
}

/// [`report::segment_named`] with a progress bar and the warnings on stderr.
fn segment_named(
    args: &[String],
    config: &Config,
    keep_going: bool,
) -> Result<(Vec<strainmatch::batch::SequenceRun>, Outcome)> {
    let bar = progress_bar(args.len() as u64, "segment");
    let result = report::segment_named(args, config, keep_going, &|done, _| bar.set_position(done as u64), &mut |w| {
        bar.suspend(|| eprintln!("{w}"))
    });
    bar.finish_and_clear();
    Ok(result?)
}

fn cmd_library_build(args: LibraryBuildArgs) -> Result<Outcome> {
    let config = args.config.load()?;
    let (runs, outcome) = segment_named(&args.seqs, &config, args.keep_going)?;
    let bar = progress_bar(0, "embed");
    let progress = |done: usize, total: usize| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    };
    let codebook = strainmatch::batch::build_codebook(&runs, &config, Some(&progress))?;
    bar.finish_and_clear();
    codebook.save(&args.out).with_context(|| format!("writing {}", args.out.display()))?;
    let t = &codebook.training;
    eprintln!(
        "library {}: {} references, {} key-frame graphs ({} distinct), K = {}, {} principal components",
        args.out.display(),
        codebook.references.len(),
        t.graphs,
        t.distinct_graphs,
        codebook.k(),
        codebook.pca.components()
    );
    Ok(outcome)
}

fn cmd_library_show(args: LibraryShowArgs) -> Result<()> {
    args.config.load()?;
    let cb = strainmatch::codebook::Codebook::load(&args.library)?;
    let mut out = std::io::stdout().lock();
    writeln!(out, "library {}", args.library.display())?;
    writeln!(
        out,
        "K = {} clusters, D̄ = {:.4}, {} prototypes, {} principal components",
        cb.k(),
        cb.d_bar,
        cb.prototypes.len(),
        cb.pca.components()
    )?;
    writeln!(
        out,
        "GED: method {}, relabel cost {}, normalize {}, refine {}",
        cb.ged.method, cb.ged.relabel_cost, cb.ged.normalize, cb.ged.refine
    )?;
    writeln!(out, "training: {} graphs, {} distinct", cb.training.graphs, cb.training.distinct_graphs)?;
    for r in &cb.references {
        let labels: Vec<String> = r.labels.iter().map(|l| l.to_string()).collect();
        // Names come from the file: control characters (ANSI escapes, newlines) are shown escaped.
        writeln!(
            out,
            "{:<32} {:>4} key frames: {}",
            r.name.escape_debug().to_string(),
            r.labels.len(),
            labels.join(" ")
        )?;
    }
    Ok(())
}

fn cmd_similarity(args: SimilarityArgs) -> Result<Outcome> {
    let mut sets = args.config.sets();
    if let Some(m) = &args.mode {
        sets.push(format!("codebook.mode={m}"));
    }
    let config = Config::load(args.config.config.as_deref(), &sets)?;
    let (runs, outcome) = segment_named(&args.seqs, &config, args.keep_going)?;
    let report = strainmatch::batch::similarity(&runs, &config)?;
    match &args.out {
        Some(p) => {
            fs::write(p, matrix_csv(&report.names, &report.rho)).with_context(|| format!("writing {}", p.display()))?
        }
        None => {
            let mut out = std::io::stdout().lock();
            let w = report.names.iter().map(|n| n.len()).max().unwrap_or(4).max(4);
            write!(out, "{:w$}", "")?;
            for j in 0..report.names.len() {
                write!(out, " {j:>4}")?;
            }
            writeln!(out)?;
            for (i, row) in report.rho.iter().enumerate() {
                write!(out, "{:w$}", report.names[i])?;
                for v in row {
                    write!(out, " {:>4.0}", 100.0 * v)?;
                }
                writeln!(out, "   {i}")?;
            }
        }
    }
    if let Some(p) = &args.heatmap {
        render::heat_map(&report.names, &report.rho, None)
            .write_png(p)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &args.explain {
        fs::write(p, serde_json::to_string_pretty(&report)?).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(outcome)
}

/// The library of `--library` with its file's fingerprint (checkpoints remember which library they used).
fn load_library(path: Option<&Path>) -> Result<Option<(Arc<Codebook>, u64)>> {
    let Some(p) = path else { return Ok(None) };
    let bytes = fs::read(p).with_context(|| format!("reading {}", p.display()))?;
    let cb = Codebook::from_json_str_named(&String::from_utf8_lossy(&bytes), &p.display().to_string())?;
    Ok(Some((Arc::new(cb), strainmatch::checkpoint::fingerprint(&bytes))))
}

/// The first frame of the recording at `path`, if one reads (to check a checkpoint's recording on resume).
fn first_frame(path: &Path, config: &Config) -> Option<strainmatch::mesh::Frame> {
    let mut source = ReplaySource::open(path, &config.input, None).ok()?;
    std::iter::from_fn(|| source.next_item()).find_map(|item| match item {
        SourceItem::Frame(f) => Some(f),
        _ => None,
    })
}

/// Runs a live command: checks its state file, opens the source after what the state holds, and streams
/// events to the log (and the live view) until the source ends or a signal stops it.
fn run_live(
    recording: &Path,
    args: &LiveCommon,
    config: &Config,
    stop_reading_on_shutdown: bool,
    open: impl FnOnce(Option<u64>, Arc<AtomicBool>) -> Result<Box<dyn FrameSource>>,
) -> Result<Outcome> {
    if config.labels.sigma == strainmatch::config::SigmaPolicy::Global {
        return Err(strainmatch::labels::LabelError::GlobalNeedsSequence.into());
    }
    let shutdown = strainmatch::sources::shutdown_on_signals()?;
    let name = fs::canonicalize(recording).unwrap_or_else(|_| recording.to_path_buf()).display().to_string();
    let mut stream = Stream::new(name, config);
    stream.capacity = args.capacity;
    if let Some((codebook, fingerprint)) = load_library(args.library.as_deref())? {
        stream = stream.with_library(codebook, fingerprint);
    }
    let mut store = args.state.as_ref().map(FileStore::new);
    let probe = store.is_some().then(|| first_frame(recording, config)).flatten();
    let start =
        live::start(&stream, store.as_mut().map(|s| s as &mut dyn CheckpointStore), probe.as_ref(), args.restart)?;
    if let Start::Ended(_) = start {
        eprintln!(
            "{}: this stream already ended; nothing to resume (--restart runs it again)",
            args.state.as_deref().unwrap_or(Path::new("")).display()
        );
        return Ok(Outcome::clean());
    }
    let mut source = open(start.resume_after(), shutdown.clone())?;
    // The live view: on by default on a terminal. Its status line counts frames, so the chain emits frame
    // events for it; they go into the log only when events.frames asks for them.
    let target = live_view::view_target(args.quiet, args.events.is_none(), stdout_is_terminal(), stderr_is_terminal());
    stream.frame_events = target.is_some();
    let mut console =
        Console::new(target.map(|t| (LiveView::new(false), t)), true, FrameTally::new(config.input.on_error));
    let log_frames = config.events.frames;
    let mut sink = Inspect::new(JsonLines::new(args.events.as_deref()), |e: &Event| {
        console.event(e);
        log_frames || !matches!(e, Event::Frame { .. })
    });
    let flag = shutdown.clone();
    let items = std::iter::from_fn(move || {
        // A watch source drains what is complete and ends by itself on shutdown; a replay stops reading.
        if stop_reading_on_shutdown && flag.load(Ordering::Relaxed) {
            return None;
        }
        source.next_item()
    });
    let store = store.as_mut().map(|s| s as &mut dyn CheckpointStore);
    let outcome = live::run(&stream, start, items, &mut sink, store, Some(&shutdown))?;
    // Stopped before anything arrived: nothing to do but say what was not taken.
    for message in &outcome.untaken {
        eprintln!("strainmatch: {message}");
    }
    drop(sink);
    Ok(console.finish())
}

fn cmd_watch(args: LiveArgs) -> Result<Outcome> {
    let config = args.config.load()?;
    run_live(&args.dir, &args.live, &config, false, |resume_after, shutdown| {
        let source = WatchSource::start(&args.dir, &config.input, &config.watch, shutdown, resume_after)?;
        eprintln!("watching {} (SIGINT or SIGTERM to stop)", args.dir.display());
        Ok(Box::new(source))
    })
}

fn cmd_replay(args: ReplayArgs) -> Result<Outcome> {
    let config = args.config.load()?;
    run_live(&args.seq, &args.live, &config, true, |resume_after, _| {
        let mut source = ReplaySource::open(&args.seq, &config.input, resume_after)?;
        if args.realtime {
            source = source.with_pacing(Box::new(SystemClock::new()));
        }
        Ok(Box::new(source))
    })
}

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| c.downcast_ref::<std::io::Error>().is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe))
}

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(stderr_is_terminal())
        .init();
    let cli = Cli::parse();
    let clean = |r: Result<()>| r.map(|()| Outcome::clean());
    let result = match cli.command {
        Command::Demo(a) => cmd_demo(a),
        Command::Segment(a) => cmd_segment(a),
        Command::Library(LibraryCommand::Build(a)) => cmd_library_build(a),
        Command::Library(LibraryCommand::Show(a)) => clean(cmd_library_show(a)),
        Command::Similarity(a) => cmd_similarity(a),
        Command::Watch(a) => cmd_watch(a),
        Command::Replay(a) => cmd_replay(a),
        Command::Synth(c) => clean(cmd_synth(c)),
        Command::Eval(a) => eval_cmd::run(a),
        Command::Completions { shell } => clean(print_completions(shell)),
        Command::Man => clean(print_man_page()),
        Command::Config(a) => clean(print_config(&a.config)),
    };
    match result {
        Ok(outcome) => {
            for line in outcome.closing_lines() {
                eprintln!("{line}");
            }
            std::process::exit(outcome.exit_code());
        }
        Err(e) if is_broken_pipe(&e) => std::process::exit(report::EXIT_OK),
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(report::EXIT_FAILED);
        }
    }
}

fn print_completions(shell: clap_complete::Shell) -> Result<()> {
    use clap::CommandFactory;
    clap_complete::generate(shell, &mut Cli::command(), "strainmatch", &mut std::io::stdout().lock());
    Ok(())
}

/// The documented defaults file, built into the binary so that an installed `strainmatch` can show it.
const DEFAULT_CONFIG: &str = include_str!("../config/default.toml");

fn print_config(args: &ConfigArgs) -> Result<()> {
    let config = args.load()?;
    let mut out = std::io::stdout().lock();
    if args.config.is_none() && args.sets().is_empty() {
        out.write_all(DEFAULT_CONFIG.as_bytes())?;
    } else {
        writeln!(out, "# strainmatch: the effective configuration (defaults, preset, --config file, --set).")?;
        out.write_all(toml::to_string(&config)?.as_bytes())?;
    }
    Ok(())
}

fn print_man_page() -> Result<()> {
    use clap::CommandFactory;
    clap_mangen::Man::new(Cli::command()).render(&mut std::io::stdout().lock())?;
    Ok(())
}
