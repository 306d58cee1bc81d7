//! The `strainmatch` command line: parses arguments, loads the configuration, sets up logging and
//! progress bars, and calls the library. The only place that uses `anyhow`; a closed stdout (broken pipe)
//! is a clean exit.

use std::io::Write;
use std::path::{Path, PathBuf};

mod batch_cmd;
mod eval_cmd;
mod live_cmd;
mod synth_cmd;

use batch_cmd::{
    DemoArgs, LibraryCommand, SegmentArgs, SimilarityArgs, cmd_demo, cmd_library_build, cmd_library_show, cmd_segment,
    cmd_similarity, on_cluster,
};
use live_cmd::{LiveArgs, ReplayArgs, cmd_replay, cmd_watch};
use synth_cmd::{SynthCommand, cmd_synth};

use anyhow::Result;
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use strainmatch::config::Config;
use strainmatch::events::Event;
use strainmatch::report::{self, Outcome};
use strainmatch::sinks::{JsonLines, Sink};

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
pub(crate) struct ConfigArgs {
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
    pub(crate) fn load(&self) -> Result<Config> {
        Ok(Config::load(self.config.as_deref(), &self.sets())?)
    }

    /// `--set` overrides with `--animation` and `--fps` appended as theirs.
    pub(crate) fn sets(&self) -> Vec<String> {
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

/// Writes `events` as a new JSON Lines log at `path` (stdout without one).
pub(crate) fn write_events(path: Option<&Path>, events: impl IntoIterator<Item = Event>) -> Result<()> {
    let mut sink = JsonLines::new(path);
    for e in events {
        sink.event(e)?;
    }
    sink.flush()?;
    Ok(())
}

pub(crate) fn progress_bar(total: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{prefix:>12} [{bar:30}] {pos}/{len} {msg} ({eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(what.to_string());
    if !strainmatch::cluster::is_root() {
        // In a cluster only worker 0 of process 0 shows progress (its own share).
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar
}

pub(crate) fn stderr_is_terminal() -> bool {
    use std::io::IsTerminal;
    std::io::stderr().is_terminal()
}

pub(crate) fn stdout_is_terminal() -> bool {
    use std::io::IsTerminal;
    std::io::stdout().is_terminal()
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
        Command::Library(LibraryCommand::Build(a)) => on_cluster(&a.cluster.clone(), a, cmd_library_build),
        Command::Library(LibraryCommand::Show(a)) => clean(cmd_library_show(a)),
        Command::Similarity(a) => on_cluster(&a.cluster.clone(), a, cmd_similarity),
        Command::Watch(a) => cmd_watch(a),
        Command::Replay(a) => cmd_replay(a),
        Command::Synth(c) => clean(cmd_synth(c)),
        Command::Eval(a) => on_cluster(&a.cluster.clone(), a, eval_cmd::run),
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
