//! `eval` end to end on synthetic recordings written to a temporary ROOT/CLASS/SEQUENCE tree, the
//! `preset` key and its precedence, and the `eval` command's outputs. The metric functions themselves
//! are checked against hand-computed values in `src/eval.rs`.

use std::fs;
use std::path::Path;

use strainmatch::config::Config;
use strainmatch::eval::{EvalError, EvalOptions, discover, evaluate};
use strainmatch::synth::{MotionKind, MotionParams, generate};

fn write_sequence(dir: &Path, kind: MotionKind, params: &MotionParams) {
    fs::create_dir_all(dir).unwrap();
    let seq = generate(kind, params);
    for (i, p) in seq.frames.iter().enumerate() {
        let mut f = fs::File::create(dir.join(format!("{i:04}.obj"))).unwrap();
        strainmatch::io::write_obj(&mut f, p, &seq.faces).unwrap();
    }
}

fn small(phase: f64, speed: f64) -> MotionParams {
    MotionParams { around: 8, rings: 12, frames: 24, phase, speed, ..MotionParams::default() }
}

/// Two classes of two sequences (bend-middle and bend-two, at two phases) and one distractor.
fn tree(root: &Path) {
    write_sequence(&root.join("bend/a"), MotionKind::BendMiddle, &small(0.0, 1.0));
    write_sequence(&root.join("bend/b"), MotionKind::BendMiddle, &small(0.25, 1.0));
    write_sequence(&root.join("two/a"), MotionKind::BendTwo, &small(0.0, 1.0));
    write_sequence(&root.join("two/b"), MotionKind::BendTwo, &small(0.1, 1.0));
    write_sequence(&root.join("zz-rigid/r"), MotionKind::Rigid, &small(0.0, 1.0));
    fs::write(root.join("notes.txt"), "ignored").unwrap();
    fs::write(root.join("bend/README"), "ignored").unwrap();
}

#[test]
fn discover_orders_by_class_then_name_and_skips_files() {
    let tmp = tempfile::tempdir().unwrap();
    tree(tmp.path());
    let found = discover(tmp.path()).unwrap();
    let got: Vec<(String, String)> =
        found.iter().map(|s| (s.class.clone(), s.path.file_name().unwrap().to_string_lossy().into_owned())).collect();
    let want = [("bend", "a"), ("bend", "b"), ("two", "a"), ("two", "b"), ("zz-rigid", "r")];
    assert_eq!(got, want.map(|(c, n)| (c.to_string(), n.to_string())).to_vec());
}

#[test]
fn empty_roots_and_roots_without_queries_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let e = discover(tmp.path()).unwrap_err();
    assert!(matches!(e, EvalError::Empty(_)), "{e}");
    assert!(e.to_string().contains("one folder per class"), "{e}");
    write_sequence(&tmp.path().join("only/one"), MotionKind::BendMiddle, &small(0.0, 1.0));
    let e = evaluate(tmp.path(), &Config::default(), &EvalOptions::default(), &|_, _| {}).unwrap_err();
    assert!(matches!(e, EvalError::NoQueries(_)), "{e}");
    let e = discover(&tmp.path().join("missing")).unwrap_err();
    assert!(matches!(e, EvalError::List { .. }), "{e}");
}

#[test]
fn synthetic_classes_are_retrieved_and_the_report_is_consistent() {
    let tmp = tempfile::tempdir().unwrap();
    tree(tmp.path());
    let options = EvalOptions { stages: true, focus: vec!["bend".into()], ..Default::default() };
    for preset in ["strainmatch", "paper"] {
        let config = Config::load(None, &[format!("preset={preset}")]).unwrap();
        let r = evaluate(tmp.path(), &config, &options, &|_, _| {}).unwrap();
        eprintln!("{}", r.to_text());
        assert_eq!(r.classes, ["bend", "two", "zz-rigid"]);
        assert_eq!(r.class_of, [0, 0, 1, 1, 2]);
        assert_eq!(r.rho.len(), 5);
        // The rigid motion has no key frame past the first and scores nothing against a bend.
        let queries: usize = r.per_class.iter().map(|c| c.queries).sum();
        assert_eq!(queries, 4, "the class of one is a distractor");
        assert_eq!(r.sequences[4].nearest, None);
        // Chance: one same-class candidate among four others.
        assert_eq!(r.chance_nn_accuracy, 0.25);
        // A phase-shifted copy of the same motion is more alike than another motion: every query retrieves
        // its class, within > between.
        assert_eq!(r.retrieval.nn_accuracy, 1.0, "{preset}: {:?}", r.rho);
        assert!(r.retrieval.within > r.retrieval.between, "{preset}");
        let f = r.focus.as_ref().unwrap();
        assert_eq!((f.queries, f.nn_accuracy), (2, 1.0));
        // Stage diagnostics: six stages and the alignment (and the signature DTW with metric "signature"),
        // the last equal to the headline.
        let stages = if config.metric == strainmatch::config::Metric::Paper { 7 } else { 8 };
        assert_eq!(r.stages.len(), stages);
        assert_eq!(r.stages[stages - 1].retrieval, r.retrieval);
        assert_eq!(r.to_text().lines().nth(2).unwrap().split('|').next().unwrap().trim(), "1.000", "{}", r.to_text());
        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(json["config"]["preset"], preset);
    }
}

#[test]
fn preset_paper_sets_the_paper_keys_and_explicit_keys_still_win() {
    let paper = Config::load(None, &["preset=paper".into()]).unwrap();
    let d = Config::default();
    assert_eq!(paper.preset.to_string(), "paper");
    assert_eq!(paper.ged.normalize.to_string(), "none");
    assert_eq!(paper.ged.refine.to_string(), "none");
    assert_eq!(paper.alignment.symbols.to_string(), "clusters");
    assert_eq!(paper.alignment.normalize.to_string(), "geometric");
    assert_eq!(paper.codebook.mode.to_string(), "library");
    assert_eq!(paper.labels.smoothing, 0);
    assert_eq!(paper.codebook.prototype_cap, 0, "the paper measures every training graph directly");
    assert_eq!(paper.metric.to_string(), "paper");
    // DESIGN's documented defaults stay.
    assert_eq!(paper.labels.sigma, d.labels.sigma);
    assert_eq!(paper.segments, d.segments);
    assert_eq!(paper.ged.relabel_cost, d.ged.relabel_cost);
    // --set after (or before) the preset wins over it.
    for sets in [["preset=paper", "ged.normalize=size"], ["ged.normalize=size", "preset=paper"]] {
        let c = Config::load(None, &sets.map(String::from)).unwrap();
        assert_eq!((c.preset.name(), c.ged.normalize.name()), ("paper", "size"));
    }
    // A file's keys win over its own preset; --set preset wins over the file's preset.
    let file = "preset = \"paper\"\n[ged]\nrefine = \"swap\"\n";
    let c = Config::from_toml_str(file, "f.toml", &[]).unwrap();
    assert_eq!((c.ged.refine.name(), c.ged.normalize.name()), ("swap", "none"));
    let c = Config::from_toml_str(file, "f.toml", &["preset=strainmatch".into()]).unwrap();
    assert_eq!(c.preset.to_string(), "strainmatch");
    assert_eq!(c.ged.normalize, d.ged.normalize);
    assert_eq!(c.ged.refine.to_string(), "swap");
    // The default preset is the built-in defaults.
    assert_eq!(Config::load(None, &["preset=strainmatch".into()]).unwrap(), d);
    let e = Config::load(None, &["preset=fast".into()]).unwrap_err();
    assert!(e.to_string().contains("strainmatch") && e.to_string().contains("paper"), "{e}");
}

#[test]
fn eval_command_writes_text_json_and_heat_map() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("root");
    tree(&root);
    let out = tmp.path();
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_strainmatch"))
        .arg("eval")
        .arg(&root)
        .args(["--focus", "bend,two", "--set", "preset=paper"])
        .arg("--json")
        .arg(out.join("r.json"))
        .arg("--heatmap")
        .arg(out.join("r.png"))
        .arg("--text")
        .arg(out.join("r.txt"))
        .status()
        .unwrap();
    assert!(status.success());
    let text = fs::read_to_string(out.join("r.txt")).unwrap();
    assert!(text.contains("preset paper") && text.contains("focus bend,two: 4 queries"), "{text}");
    let json: serde_json::Value = serde_json::from_slice(&fs::read(out.join("r.json")).unwrap()).unwrap();
    assert_eq!(json["classes"].as_array().unwrap().len(), 3);
    assert_eq!(&fs::read(out.join("r.png")).unwrap()[1..4], b"PNG");
}
