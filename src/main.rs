//! The `strainmatch` command line: parses arguments, loads the configuration, sets up logging and
//! progress bars, and calls the library. The only place that uses `anyhow`; a closed stdout (broken pipe)
//! is a clean exit.

use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use strainmatch::batch::{Keep, segment_sequence};
use strainmatch::config::Config;
use strainmatch::events::{Envelope, Event, SCHEMA_VERSION};
use strainmatch::render;
use strainmatch::synth::{MotionKind, MotionParams, generate};

#[derive(Parser)]
#[command(
    name = "strainmatch",
    version,
    about = "Tell, live, which known motions an animated triangle mesh is performing."
)]
#[command(long_about = "Tell, live, which known motions an animated triangle mesh is performing.\n\n\
    Implements Luo, Cordier & Seo, \"Similarity of Deforming Meshes Based on Spatio-temporal Segmentation\" \
    (3DOR 2014) as a streaming processor: per-triangle strain, deformed/rigid labels, spatio-temporal \
    segments, key-frame graphs, a codebook of graph labels and Smith-Waterman matching.\n\n\
    Logging: set RUST_LOG (e.g. RUST_LOG=strainmatch=debug).")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Options every command takes.
#[derive(Args, Clone, Default)]
struct ConfigArgs {
    /// TOML configuration file (every key is documented in config/default.toml).
    #[arg(long, value_name = "FILE", global = true)]
    config: Option<PathBuf>,
    /// Override one key, e.g. --set segments.max_lag=unlimited (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE", global = true)]
    set: Vec<String>,
}

impl ConfigArgs {
    fn load(&self) -> Result<Config> {
        Ok(Config::load(self.config.as_deref(), &self.set)?)
    }
}

#[derive(Subcommand)]
enum Command {
    /// Segment a recorded sequence: key-frame graph events as JSON Lines, and optional dumps and pictures.
    Segment(SegmentArgs),
    /// Write synthetic deforming meshes as a directory of OBJ frames.
    #[command(subcommand)]
    Synth(SynthCommand),
}

#[derive(Args)]
struct SegmentArgs {
    /// A directory of per-frame OBJ/PLY files (ordered by the last number in the name), or a .pc2 file.
    seq: PathBuf,
    /// Write events here instead of stdout.
    #[arg(long, value_name = "FILE")]
    events: Option<PathBuf>,
    /// Excess strain, frames × triangles, f64 NPY.
    #[arg(long, value_name = "F.npy")]
    dump_strain: Option<PathBuf>,
    /// Labels (1 = deformed), frames × triangles, u8 NPY.
    #[arg(long, value_name = "F.npy")]
    dump_labels: Option<PathBuf>,
    /// The ST mask (1 = inside a significant segment's rectangle), frames × triangles, u8 NPY.
    #[arg(long, value_name = "F.npy")]
    dump_st: Option<PathBuf>,
    /// The space-time picture (time → right, triangles ↓; red deformed, blue rigid, pink segmented,
    /// grey noise, yellow segment rectangles).
    #[arg(long, value_name = "F.png")]
    image: Option<PathBuf>,
    /// Write each key-frame graph as Graphviz DOT into this directory.
    #[arg(long, value_name = "DIR")]
    dot_dir: Option<PathBuf>,
    #[command(flatten)]
    config: ConfigArgs,
}

#[derive(Subcommand)]
enum SynthCommand {
    /// A synthetic motion: bend-middle, bend-two, rigid or twist.
    Motion(SynthMotionArgs),
}

#[derive(Args)]
struct SynthMotionArgs {
    /// bend-middle (the paper's cylinder bending in the middle), bend-two (upper part, then lower part),
    /// rigid (rotation + translation only), twist (a square bar twisting).
    #[arg(value_parser = parse_motion)]
    kind: MotionKind,
    /// Output directory (created); frames are written as 0000.obj, 0001.obj, ...
    #[arg(short, long)]
    out: PathBuf,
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
    /// Vertex noise, a fraction of the bounding-box diagonal.
    #[arg(long, default_value_t = MotionParams::default().noise)]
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

fn parse_motion(s: &str) -> Result<MotionKind, String> {
    MotionKind::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| {
        let names: Vec<&str> = MotionKind::ALL.iter().map(|k| k.name()).collect();
        format!("unknown motion {s:?}; one of {}", names.join(", "))
    })
}

/// Writes events as JSON Lines with sequence numbers.
struct EventWriter {
    out: Box<dyn Write>,
    seq: u64,
}

impl EventWriter {
    fn open(path: Option<&Path>) -> Result<Self> {
        let out: Box<dyn Write> = match path {
            Some(p) => {
                Box::new(BufWriter::new(fs::File::create(p).with_context(|| format!("creating {}", p.display()))?))
            }
            None => Box::new(BufWriter::new(std::io::stdout().lock())),
        };
        Ok(Self { out, seq: 0 })
    }

    fn write(&mut self, event: Event) -> std::io::Result<()> {
        let env = Envelope { v: SCHEMA_VERSION, seq: self.seq, event };
        self.seq += 1;
        writeln!(self.out, "{}", env.to_json_line())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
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

fn cmd_segment(args: SegmentArgs) -> Result<()> {
    let config = args.config.load()?;
    let keep = Keep {
        strain: args.dump_strain.is_some(),
        labels: args.dump_labels.is_some() || args.image.is_some(),
        st: args.dump_st.is_some() || args.image.is_some(),
    };
    let bar = progress_bar(0, "segment");
    let run = segment_sequence(&args.seq, &config, keep, &mut |done, total| {
        bar.set_length(total);
        bar.set_position(done);
    })?;
    bar.finish_and_clear();
    let mut writer = EventWriter::open(args.events.as_deref())?;
    let key_frames = run.key_frames().len();
    for e in run.events.iter().cloned() {
        writer.write(e)?;
    }
    writer.flush()?;
    let (rows, n) = (run.frames.len(), run.topology.triangle_count());
    if let Some(p) = &args.dump_strain {
        let flat: Vec<f64> = run.strain.iter().flatten().copied().collect();
        strainmatch::io::npy::write_npy_f64(p, rows, n, &flat).with_context(|| format!("writing {}", p.display()))?;
    }
    let as_u8 = |m: &[Vec<bool>]| -> Vec<u8> { m.iter().flatten().map(|&b| b as u8).collect() };
    if let Some(p) = &args.dump_labels {
        strainmatch::io::npy::write_npy_u8(p, rows, n, &as_u8(&run.labels))
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &args.dump_st {
        strainmatch::io::npy::write_npy_u8(p, rows, n, &as_u8(&run.st))
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &args.image {
        let img = render::space_time_image(&run.labels, &run.st, &run.segment_boxes(), 1200);
        img.write_png(p).with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(dir) = &args.dot_dir {
        fs::create_dir_all(dir)?;
        for k in run.key_frames() {
            let name = format!("key_{:05}", k.frame);
            fs::write(dir.join(format!("{name}.dot")), k.graph.to_dot(&name))?;
        }
    }
    tracing::info!(sequence = %run.name, frames = rows, triangles = n, key_frames, "segmented");
    Ok(())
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
            };
            if params.frames == 0 {
                bail!("--frames must be at least 1");
            }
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
    }
}

/// Writes frames as `DIR/0000.obj`, `DIR/0001.obj`, ...
fn write_obj_frames(dir: &Path, faces: &[[u32; 3]], frames: &[Vec<strainmatch::math::Vec3>]) -> Result<()> {
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    for (i, pos) in frames.iter().enumerate() {
        let path = dir.join(format!("{i:04}.obj"));
        let mut w = BufWriter::new(fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?);
        strainmatch::io::write_obj(&mut w, pos, faces)?;
        w.flush()?;
    }
    Ok(())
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
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Segment(a) => cmd_segment(a),
        Command::Synth(c) => cmd_synth(c),
    };
    if let Err(e) = result {
        if is_broken_pipe(&e) {
            std::process::exit(0);
        }
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
