//! The `eval ROOT` command: retrieval quality of the similarity metric over ROOT/CLASS/SEQUENCE
//! ([`strainmatch::eval`]), written as text (stdout or `--text`), JSON (`--json`) and a heat map ordered by
//! class with class boundaries (`--heatmap`). Argument parsing and file output only; the library computes.

use std::fs;
use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use strainmatch::eval::{EvalOptions, evaluate};
use strainmatch::render;
use strainmatch::report::Outcome;

/// Arguments of `strainmatch eval`.
#[derive(Args)]
pub struct EvalArgs {
    /// A folder holding one folder per class, each holding sequences (directories of frames or .pc2 files).
    root: PathBuf,
    /// Write the whole report (matrix, per class, per sequence, the configuration) as JSON.
    #[arg(long, value_name = "F.json")]
    json: Option<PathBuf>,
    /// Write the similarity matrix as a heat map PNG, ordered by class, with class boundaries.
    #[arg(long, value_name = "F.png")]
    heatmap: Option<PathBuf>,
    /// Write the text report here instead of stdout.
    #[arg(short = 'o', long = "out", visible_alias = "text", value_name = "F.txt")]
    text: Option<PathBuf>,
    /// Also score retrieval at each stage (graph size, raw GED embedding, PCA, k-means labels, alignment),
    /// to show which stage loses the information (library mode; a second GED embedding).
    #[arg(long)]
    stages: bool,
    /// Comma-separated classes whose queries get a score of their own (e.g. walk,run,dash,bow).
    #[arg(long, value_delimiter = ',')]
    focus: Vec<String>,
    /// Skip recordings that cannot be read and use those with rejected frames without them (listed; exit
    /// code 3); without it, any such recording stops the command.
    #[arg(long)]
    keep_going: bool,
    /// TOML configuration file (`strainmatch config` prints every key with its default and what it does).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Override one key, e.g. --set preset=paper (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
}

/// Runs `strainmatch eval`.
pub fn run(args: EvalArgs) -> Result<Outcome> {
    let config = strainmatch::config::Config::load(args.config.as_deref(), &args.set)?;
    let options = EvalOptions { stages: args.stages, focus: args.focus.clone(), keep_going: args.keep_going };
    let bar = crate::progress_bar(0, "segment");
    let report = evaluate(&args.root, &config, &options, &|done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    for w in &report.warnings {
        eprintln!("{w}");
    }
    let text = report.to_text();
    match &args.text {
        Some(p) => fs::write(p, &text).with_context(|| format!("writing {}", p.display()))?,
        None => std::io::stdout().lock().write_all(text.as_bytes())?,
    }
    if let Some(p) = &args.json {
        fs::write(p, serde_json::to_string_pretty(&report)?).with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &args.heatmap {
        render::heat_map(&report.labels(), &report.rho, Some(&report.groups()))
            .write_png(p)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(report.outcome.clone())
}
