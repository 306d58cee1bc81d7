//! The batch commands: `segment`, `library build`, `library show`, `similarity` and `demo`. Argument
//! parsing, progress bars and file output only; the library computes ([`strainmatch::batch`],
//! [`strainmatch::export`], [`strainmatch::demo`]).

use std::fs;
use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};

use strainmatch::codebook::Codebook;
use strainmatch::config::Config;
use strainmatch::export::{SegmentOutputs, matrix_csv};
use strainmatch::live_view::{self, Console, LiveView};
use strainmatch::render;
use strainmatch::report::{self, FrameTally, Outcome};

use strainmatch::cluster::ClusterArgs;

use crate::{ConfigArgs, progress_bar, write_events};

#[derive(Args)]
pub(crate) struct DemoArgs {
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
pub(crate) enum LibraryCommand {
    /// Segment reference sequences and train a codebook over their key-frame graphs.
    Build(LibraryBuildArgs),
    /// Print a library: K, prototypes, and each reference's label sequence.
    Show(LibraryShowArgs),
}

#[derive(Args, Clone)]
pub(crate) struct LibraryBuildArgs {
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
    #[command(flatten)]
    pub(crate) cluster: ClusterArgs,
}

#[derive(Args)]
pub(crate) struct LibraryShowArgs {
    /// A library written by `library build`.
    library: PathBuf,
    #[command(flatten)]
    config: ConfigArgs,
}

#[derive(Args, Clone)]
pub(crate) struct SimilarityArgs {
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
    #[command(flatten)]
    pub(crate) cluster: ClusterArgs,
}

#[derive(Args)]
pub(crate) struct SegmentArgs {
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

pub(crate) fn cmd_segment(args: SegmentArgs) -> Result<Outcome> {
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
    let library = match &args.library {
        Some(p) => Some(Arc::new(Codebook::load(p)?)),
        None => None,
    };
    let bar = progress_bar(0, "segment");
    let run =
        strainmatch::batch::segment_sequence_with(&args.seq, &config, outputs.keep(), library, &mut |done, total| {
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

pub(crate) fn cmd_demo(args: DemoArgs) -> Result<Outcome> {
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
/// Runs `cmd(args)` on the cluster that `cluster` describes (docs/scaling.md): every worker runs the
/// command, the heavy loops are shared out, worker 0 of process 0 writes. One worker runs it right here.
pub(crate) fn on_cluster<A, T>(cluster: &ClusterArgs, args: A, cmd: fn(A) -> Result<T>) -> Result<T>
where
    A: Clone + Send + Sync + 'static,
    T: Send + 'static,
{
    let argv: Vec<String> = std::env::args().collect();
    let shape = cluster.shape(strainmatch::cluster::job_digest(&argv))?;
    if shape.is_single() {
        return cmd(args);
    }
    let results = strainmatch::cluster::run(&shape, move || cmd(args.clone()))?;
    let mut first = None;
    for (result, t) in results {
        eprintln!(
            "cluster worker {} of {}: {} exchanges, {} bytes sent to other workers, {} of them to other processes",
            t.worker,
            shape.peers(),
            t.exchanges,
            t.bytes_to_workers,
            t.bytes_to_processes
        );
        let value = result?;
        first.get_or_insert(value);
    }
    first.context("the cluster ran no worker")
}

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

pub(crate) fn cmd_library_build(args: LibraryBuildArgs) -> Result<Outcome> {
    let config = args.config.load()?;
    let (runs, outcome) = segment_named(&args.seqs, &config, args.keep_going)?;
    let bar = progress_bar(0, "embed");
    let progress = |done: usize, total: usize| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    };
    let codebook = strainmatch::batch::build_codebook(&runs, &config, Some(&progress))?;
    bar.finish_and_clear();
    if !strainmatch::cluster::is_root() {
        return Ok(outcome); // in a cluster, worker 0 of process 0 writes
    }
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

pub(crate) fn cmd_library_show(args: LibraryShowArgs) -> Result<()> {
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

pub(crate) fn cmd_similarity(args: SimilarityArgs) -> Result<Outcome> {
    let mut sets = args.config.sets();
    if let Some(m) = &args.mode {
        sets.push(format!("codebook.mode={m}"));
    }
    let config = Config::load(args.config.config.as_deref(), &sets)?;
    let (runs, outcome) = segment_named(&args.seqs, &config, args.keep_going)?;
    let report = strainmatch::batch::similarity_with(&runs, &config, args.explain.is_some())?;
    if !strainmatch::cluster::is_root() {
        return Ok(outcome); // in a cluster, worker 0 of process 0 writes
    }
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
