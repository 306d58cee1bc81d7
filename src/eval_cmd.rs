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
#[derive(Args, Clone)]
pub struct EvalArgs {
    /// A folder holding one folder per class, each holding sequences (directories of frames or .pc2 files).
    #[arg(required_unless_present = "invariance")]
    root: Option<PathBuf>,
    /// Instead of ROOT: the invariance suite on these recordings (rigid copy, 1-to-4 subdivision, half and
    /// double speed, another phase, reversal, 0.01 % and 0.1 % vertex noise, 30 → 24 fps): ρ of each variant
    /// against the original, and whether it is above every --distractor.
    #[arg(long, num_args = 1.., value_name = "SEQ", conflicts_with = "root")]
    invariance: Vec<PathBuf>,
    /// Recordings the invariance variants must outrank (repeatable).
    #[arg(long, value_name = "SEQ")]
    distractor: Vec<PathBuf>,
    /// Write the whole report (matrix, per class, per sequence, the configuration) as JSON.
    #[arg(long, value_name = "F.json")]
    json: Option<PathBuf>,
    /// Write the similarity matrix as a heat map PNG, ordered by class, with class boundaries.
    #[arg(long, value_name = "F.png")]
    heatmap: Option<PathBuf>,
    /// Write the nearest-neighbour confusion matrix as a PNG (rows: query class, each row's share per class).
    #[arg(long, value_name = "F.png")]
    confusion: Option<PathBuf>,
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
    /// Workers, processes and host file of a cluster (docs/scaling.md).
    #[command(flatten)]
    pub cluster: strainmatch::cluster::ClusterArgs,
}

/// Writes the text report (to `--out` or stdout) and, with `--json`, the whole report as JSON.
fn write_reports(args: &EvalArgs, text: &str, report: &impl serde::Serialize) -> Result<()> {
    match &args.text {
        Some(p) => fs::write(p, text).with_context(|| format!("writing {}", p.display()))?,
        None => std::io::stdout().lock().write_all(text.as_bytes())?,
    }
    if let Some(p) = &args.json {
        fs::write(p, serde_json::to_string_pretty(report)?).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

/// Runs `strainmatch eval`.
pub fn run(args: EvalArgs) -> Result<Outcome> {
    let config = strainmatch::config::Config::load(args.config.as_deref(), &args.set)?;
    let Some(root) = &args.root else {
        let report = strainmatch::invariance::run_invariance(&args.invariance, &args.distractor, &config)?;
        if !strainmatch::cluster::is_root() {
            return Ok(Outcome::clean()); // in a cluster, worker 0 of process 0 writes
        }
        write_reports(&args, &report.to_text(), &report)?;
        return Ok(Outcome::clean());
    };
    let options = EvalOptions { stages: args.stages, focus: args.focus.clone(), keep_going: args.keep_going };
    let bar = crate::progress_bar(0, "segment");
    let report = evaluate(root, &config, &options, &|done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    if !strainmatch::cluster::is_root() {
        return Ok(report.outcome.clone()); // in a cluster, worker 0 of process 0 writes
    }
    for w in &report.warnings {
        eprintln!("{w}");
    }
    write_reports(&args, &report.to_text(), &report)?;
    if let Some(p) = &args.heatmap {
        render::heat_map(&report.labels(), &report.rho, Some(&report.groups()))
            .write_png(p)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &args.confusion {
        let shares: Vec<Vec<f64>> = report
            .confusion
            .iter()
            .map(|row| {
                let total: usize = row.iter().sum();
                row.iter().map(|&x| if total == 0 { 0.0 } else { x as f64 / total as f64 }).collect()
            })
            .collect();
        render::heat_map(&report.classes, &shares, None)
            .write_png(p)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(report.outcome.clone())
}
