//! The command line as a user meets it: frame errors are warnings with the documented exit codes, batch
//! commands refuse sequences with errors unless `--keep-going`, reference names are unique, `synth`
//! refuses a non-empty directory, every motion name and every flag the help text (and the README's
//! command table) mentions is accepted, the docs stay inside the repository, and `--version`, the
//! completions and the man page work.

use std::io::{BufWriter, Write};
use std::path::Path;
use std::process::{Command, Output};

use strainmatch::synth::{MotionKind, MotionParams, generate};

const BIN: &str = env!("CARGO_BIN_EXE_strainmatch");

fn run(args: &[&str], dir: &Path) -> Output {
    Command::new(BIN).args(args).current_dir(dir).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn write_frames(dir: &Path, kind: MotionKind, params: &MotionParams, first: usize) {
    let seq = generate(kind, params);
    std::fs::create_dir_all(dir).unwrap();
    for (i, pos) in seq.frames.iter().enumerate() {
        let mut w = BufWriter::new(std::fs::File::create(dir.join(format!("{:04}.obj", first + i))).unwrap());
        strainmatch::io::write_obj(&mut w, pos, &seq.faces).unwrap();
        w.flush().unwrap();
    }
}

/// The issue's directory: a first frame of one mesh, then five frames of another vertex count.
fn mixed_dir(root: &Path) -> std::path::PathBuf {
    let dir = root.join("mix");
    write_frames(
        &dir,
        MotionKind::BendMiddle,
        &MotionParams { frames: 1, around: 8, rings: 5, ..Default::default() },
        0,
    );
    write_frames(&dir, MotionKind::Twist, &MotionParams { frames: 5, around: 12, rings: 5, ..Default::default() }, 1);
    dir
}

fn good_dir(root: &Path, name: &str) -> std::path::PathBuf {
    let dir = root.join(name);
    write_frames(
        &dir,
        MotionKind::BendMiddle,
        &MotionParams { frames: 12, around: 8, rings: 9, ..Default::default() },
        0,
    );
    dir
}

#[test]
fn skipped_frames_are_warned_and_exit_3() {
    let tmp = tempfile::tempdir().unwrap();
    mixed_dir(tmp.path());
    let o = run(&["segment", "mix", "--events", "/dev/null"], tmp.path());
    assert_eq!(o.status.code(), Some(strainmatch::report::EXIT_SKIPPED), "{}", stderr(&o));
    let err = stderr(&o);
    assert_eq!(err.matches("warning: skipped mix/000").count(), 5, "{err}");
    assert!(err.contains("mix/0003.obj (frame 3): 60 vertices"), "file and message: {err}");
    assert!(err.contains("5 frames skipped (exit code 3)"), "the count at the end: {err}");
    // The same with logs on: the warnings do not depend on RUST_LOG.
    let o = Command::new(BIN)
        .args(["segment", "mix", "--events", "/dev/null"])
        .env("RUST_LOG", "info")
        .current_dir(tmp.path())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(3));
    assert!(!stderr(&o).contains('\x1b'), "no colour codes when stderr is piped: {}", stderr(&o));
}

#[test]
fn a_parse_error_names_file_and_line() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = good_dir(tmp.path(), "seq");
    let text = std::fs::read_to_string(dir.join("0003.obj")).unwrap();
    std::fs::write(dir.join("0003.obj"), text.replacen("v ", "v -0,1793 ", 1)).unwrap();
    let o = run(&["segment", "seq", "-o", "ev.jsonl"], tmp.path());
    assert_eq!(o.status.code(), Some(3));
    assert!(stderr(&o).contains("seq/0003.obj:1:"), "{}", stderr(&o));
    assert!(tmp.path().join("ev.jsonl").exists(), "-o is --events for segment");
}

#[test]
fn on_error_stop_exits_4_and_keeps_what_came_before() {
    let tmp = tempfile::tempdir().unwrap();
    mixed_dir(tmp.path());
    let o = run(&["segment", "mix", "--set", "input.on_error=stop"], tmp.path());
    assert_eq!(o.status.code(), Some(strainmatch::report::EXIT_STOPPED), "{}", stderr(&o));
    assert!(stderr(&o).contains("warning: skipped mix/0001.obj"), "{}", stderr(&o));
    assert!(stderr(&o).contains("stopped at a bad frame"));
    assert!(stdout(&o).contains(r#""type":"summary""#), "the events before the stop are written");
}

#[test]
fn a_truncated_pc2_is_warned_and_exits_3() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = generate(MotionKind::BendMiddle, &MotionParams { frames: 6, around: 8, rings: 5, ..Default::default() });
    let mut bytes = Vec::new();
    strainmatch::io::pc2::write_pc2(&mut bytes, 0.0, 1.0, &seq.frames).unwrap();
    bytes.truncate(bytes.len() - 20);
    std::fs::write(tmp.path().join("cut.pc2"), &bytes).unwrap();
    let mut w = BufWriter::new(std::fs::File::create(tmp.path().join("cut.obj")).unwrap());
    strainmatch::io::write_obj(&mut w, &seq.frames[0], &seq.faces).unwrap();
    w.flush().unwrap();
    drop(w);
    let o = run(&["segment", "cut.pc2", "--events", "/dev/null"], tmp.path());
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(stderr(&o).contains("warning: skipped") && stderr(&o).contains("cut.pc2"), "{}", stderr(&o));
}

#[test]
fn batch_commands_refuse_sequences_with_errors_unless_keep_going() {
    let tmp = tempfile::tempdir().unwrap();
    mixed_dir(tmp.path());
    good_dir(tmp.path(), "good");
    let o = run(&["library", "build", "good", "mix", "-o", "lib.json"], tmp.path());
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("--keep-going") && stderr(&o).contains("mix: 5 frame(s) rejected"), "{}", stderr(&o));
    assert!(!tmp.path().join("lib.json").exists(), "nothing written");
    let o = run(&["library", "build", "good", "mix", "nowhere", "-o", "lib.json", "--keep-going"], tmp.path());
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("skipped sequence nowhere: nowhere: no such file or directory"), "{err}");
    assert!(err.contains("truncated sequence mix"), "{err}");
    let lib = std::fs::read_to_string(tmp.path().join("lib.json")).unwrap();
    assert!(lib.contains(r#""good""#) && lib.contains(r#""mix""#));
    let o = run(&["similarity", "good", "mix"], tmp.path());
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let o = run(&["similarity", "good", "mix", "--keep-going"], tmp.path());
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
}

#[test]
fn a_name_collision_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    good_dir(&tmp.path().join("a"), "take");
    good_dir(&tmp.path().join("b"), "take");
    let o = run(&["library", "build", "a/take", "b/take", "-o", "lib.json"], tmp.path());
    assert!(o.status.success(), "{}", stderr(&o));
    let lib = std::fs::read_to_string(tmp.path().join("lib.json")).unwrap();
    assert!(lib.contains(r#""a/take""#) && lib.contains(r#""b/take""#), "unique default names");
    let o = run(&["library", "build", "x=a/take", "x=b/take", "-o", "lib2.json"], tmp.path());
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("a/take and b/take"), "both paths: {}", stderr(&o));
    let o = run(&["library", "build", "walk=a/take", "b/take", "-o", "lib3.json"], tmp.path());
    assert!(o.status.success(), "{}", stderr(&o));
    let show = run(&["library", "show", "lib3.json", "--set", "labels.smoothing=0"], tmp.path());
    assert!(show.status.success(), "{}", stderr(&show));
    assert!(stdout(&show).contains("walk ") && stdout(&show).contains("take "), "{}", stdout(&show));
}

#[test]
fn synth_into_a_non_empty_directory_is_refused_unless_forced() {
    let tmp = tempfile::tempdir().unwrap();
    let o =
        run(&["synth", "motion", "rigid", "-o", "bb", "--frames", "5", "--around", "8", "--rings", "5"], tmp.path());
    assert!(o.status.success());
    let o =
        run(&["synth", "motion", "twist", "-o", "bb", "--frames", "3", "--around", "8", "--rings", "5"], tmp.path());
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("not empty") && stderr(&o).contains("--force"), "{}", stderr(&o));
    assert_eq!(std::fs::read_dir(tmp.path().join("bb")).unwrap().count(), 5, "untouched");
    let o = run(
        &["synth", "motion", "twist", "-o", "bb", "--frames", "3", "--around", "8", "--rings", "5", "--force"],
        tmp.path(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read_dir(tmp.path().join("bb")).unwrap().count(), 3, "one sequence, not a mixture");
}

#[test]
fn path_errors_say_what_is_wrong() {
    let tmp = tempfile::tempdir().unwrap();
    let o = run(&["segment", "nowhere"], tmp.path());
    assert!(stderr(&o).contains("nowhere: no such file or directory"), "{}", stderr(&o));
    std::fs::write(tmp.path().join("lone.pc2"), b"x").unwrap();
    let o = run(&["segment", "lone.pc2"], tmp.path());
    assert!(stderr(&o).contains("lone.obj") && !stderr(&o).contains("explicitly"), "{}", stderr(&o));
    std::fs::write(tmp.path().join("lib.json"), b"{}").unwrap();
    let o = run(&["library", "show", "lib.json"], tmp.path());
    assert!(stderr(&o).contains("library lib.json"), "the CLI's word: {}", stderr(&o));
    let o = run(&["synth", "motion", "rigid", "-o", "n", "--noise", "-1"], tmp.path());
    assert!(stderr(&o).contains("at least 0") && !stderr(&o).contains("-- -1"), "{}", stderr(&o));
}

fn help(args: &[&str]) -> String {
    let mut a: Vec<&str> = args.to_vec();
    a.push("--help");
    let o = Command::new(BIN).args(&a).output().unwrap();
    assert!(o.status.success(), "{a:?}");
    stdout(&o)
}

/// The `--long` flags a help text declares in its Options section.
fn declared_flags(help: &str) -> Vec<String> {
    let mut out = vec!["--help".to_string(), "--version".to_string()];
    for line in help.lines() {
        let t = line.trim_start();
        let t = if t.len() > 4 && t.starts_with('-') && &t[2..4] == ", " { &t[4..] } else { t };
        if let Some(rest) = t.strip_prefix("--") {
            let name: String = rest.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '-').collect();
            out.push(format!("--{name}"));
        }
        if let Some(i) = t.find("[alias: ").map(|i| i + 8).or_else(|| t.find("[aliases: ").map(|i| i + 10)) {
            for a in t[i..].trim_end_matches(']').split(", ") {
                out.push(format!("--{}", a.trim_start_matches("--")));
            }
        }
    }
    out
}

/// Every `--flag` a text mentions.
fn mentioned_flags(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let b = text.as_bytes();
    for i in 0..b.len().saturating_sub(2) {
        if b[i] == b'-'
            && b[i + 1] == b'-'
            && b[i + 2].is_ascii_lowercase()
            && (i == 0 || !b[i - 1].is_ascii_alphanumeric() && b[i - 1] != b'-')
        {
            let name: String = text[i + 2..].chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '-').collect();
            out.push(format!("--{}", name.trim_end_matches('-')));
        }
    }
    out
}

const COMMANDS: &[&[&str]] = &[
    &["demo"],
    &["segment"],
    &["library", "build"],
    &["library", "show"],
    &["similarity"],
    &["watch"],
    &["replay"],
    &["synth", "motion"],
    &["synth", "skin"],
    &["synth", "interpolate"],
    &["eval"],
    &["completions"],
    &["man"],
];

#[test]
fn every_flag_the_help_mentions_is_accepted() {
    let top = help(&[]);
    assert!(mentioned_flags(&top).contains(&"--out".to_string()));
    // The top-level help promises -o/--out to every command that writes a result.
    for c in COMMANDS.iter().filter(|c| !matches!(c[0], "completions" | "man") && c.get(1) != Some(&"show")) {
        let declared = declared_flags(&help(c));
        for flag in ["--out", "--set", "--config"] {
            assert!(declared.contains(&flag.to_string()), "`{}` lacks {flag}", c.join(" "));
        }
    }
    for c in COMMANDS {
        let text = help(c);
        let declared = declared_flags(&text);
        for flag in mentioned_flags(&text) {
            assert!(declared.contains(&flag), "`{} --help` mentions {flag}, which it does not accept", c.join(" "));
        }
    }
}

#[test]
fn every_flag_the_readme_table_mentions_is_accepted() {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    let mut rows = 0;
    for line in readme.lines().filter(|l| l.starts_with("| `")) {
        let cell = line[3..].split('`').next().unwrap_or("");
        let words: Vec<&str> =
            cell.split_whitespace().take_while(|w| w.chars().all(|c| c.is_ascii_lowercase())).collect();
        let Some(cmd) = COMMANDS.iter().find(|c| words.starts_with(c) && (words.len() == c.len() || c.len() == 2))
        else {
            continue;
        };
        rows += 1;
        let declared = declared_flags(&help(cmd));
        for flag in mentioned_flags(line) {
            assert!(declared.contains(&flag), "README row `{}` mentions {flag}: not accepted", cmd.join(" "));
        }
    }
    assert!(rows >= 10, "found the README's command table ({rows} rows)");
}

#[test]
fn every_motion_name_the_help_mentions_is_accepted() {
    let synth = help(&["synth"]);
    let listed = synth.split("A synthetic motion: ").nth(1).expect("synth help lists the motions");
    let listed = listed.lines().next().unwrap().trim_end_matches('.');
    let from_synth: Vec<String> = listed.replace(" or ", ", ").split(", ").map(|s| s.trim().to_string()).collect();
    let motion = help(&["synth", "motion"]);
    let kind = motion.split("<KIND>").nth(2).or_else(|| motion.split("<KIND>").nth(1)).unwrap();
    let kind = kind.split("Options:").next().unwrap();
    // Each motion is documented as `name (what it does)`.
    let flat = kind.split_whitespace().collect::<Vec<_>>().join(" ");
    let mut from_motion: Vec<String> = Vec::new();
    for part in flat.split(" (").collect::<Vec<_>>().iter().take(flat.matches(" (").count()) {
        let word = part.rsplit([' ', ',']).next().unwrap().trim_start_matches(')');
        from_motion.push(word.to_string());
    }
    from_motion.retain(|w| !w.is_empty());
    assert_eq!(from_synth, from_motion, "`synth --help` and `synth motion --help` list the same motions");
    assert!(from_synth.contains(&"bend-both".to_string()), "bend-both is documented (and was refused)");
    let tmp = tempfile::tempdir().unwrap();
    for name in &from_synth {
        let o =
            run(&["synth", "motion", name, "-o", name, "--frames", "2", "--around", "8", "--rings", "3"], tmp.path());
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        assert_eq!(std::fs::read_dir(tmp.path().join(name)).unwrap().count(), 2);
    }
}

#[test]
fn docs_and_help_stay_inside_the_repository() {
    let root = env!("CARGO_MANIFEST_DIR");
    let mut texts = vec![
        ("README.md".to_string(), std::fs::read_to_string(format!("{root}/README.md")).unwrap()),
        ("--help".to_string(), help(&[])),
    ];
    for c in COMMANDS {
        texts.push((format!("{} --help", c.join(" ")), help(c)));
    }
    for entry in std::fs::read_dir(format!("{root}/docs")).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "md") {
            texts.push((p.display().to_string(), std::fs::read_to_string(&p).unwrap()));
        }
    }
    for (what, text) in &texts {
        assert!(!text.contains("../shared/DESIGN") && !text.contains("shared/DESIGN.md"), "{what} points outside");
        if what.contains("--help") {
            assert!(!text.contains("config/default.toml"), "{what}: an installed binary has no config/default.toml");
        }
    }
    assert!(std::path::Path::new(&format!("{root}/docs/method.md")).exists());
}

#[test]
fn version_completions_and_man_page() {
    let tmp = tempfile::tempdir().unwrap();
    let v = run(&["--version"], tmp.path());
    let v = stdout(&v);
    assert!(v.starts_with(&format!("strainmatch {}", env!("CARGO_PKG_VERSION"))), "{v}");
    assert!(v.contains("commit "), "version and commit: {v}");
    for shell in ["bash", "zsh", "fish"] {
        let o = run(&["completions", shell], tmp.path());
        assert!(o.status.success());
        assert!(stdout(&o).contains("keep-going") && stdout(&o).contains("similarity"), "{shell}");
    }
    let man = run(&["man"], tmp.path());
    assert!(man.status.success());
    assert!(stdout(&man).starts_with(".ie") || stdout(&man).contains(".TH strainmatch"), "roff");
    let help = help(&[]);
    assert!(help.contains("Exit codes: 0"), "the exit codes are in --help");
}

#[test]
fn demo_output_goes_to_stdout() {
    let tmp = tempfile::tempdir().unwrap();
    let o = run(&["demo", "-o", "d"], tmp.path());
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("the motion changed at frame") && out.contains('▶'), "{out}");
    let png = std::fs::read(tmp.path().join("d/space_time.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
}

/// `strainmatch config` shows every key documented (the defaults file, also for an installed binary), and
/// with overrides the effective configuration, which loads back as the same configuration.
#[test]
fn config_prints_the_documented_defaults_and_the_effective_configuration() {
    let dir = tempfile::tempdir().unwrap();
    let o = run(&["config"], dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    let documented = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml")).unwrap();
    assert_eq!(stdout(&o), documented);

    let sets = ["preset=paper", "labels.tau=0.4", "segments.max_lag=unlimited"];
    let mut args = vec!["config"];
    for s in &sets {
        args.extend(["--set", s]);
    }
    let o = run(&args, dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    let file = dir.path().join("effective.toml");
    std::fs::write(&file, stdout(&o)).unwrap();
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let expected = strainmatch::config::Config::load(None, &sets).unwrap();
    let reloaded = strainmatch::config::Config::load(Some(&file), &[]).unwrap();
    assert_eq!(reloaded, expected);
    assert_ne!(reloaded, strainmatch::config::Config::default());

    let o = run(&["config", "--set", "labels.tau=abc"], dir.path());
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("labels.tau"), "{}", stderr(&o));
}

/// Regression (found at the issue 9 merge): with the default metric, `segment --library` emitted no match at
/// all (the key-frame matcher is quiet under `signature` and the per-frame matcher was only installed by the
/// live commands). It now gives exactly the match events a replay of the same frames gives.
#[test]
fn segment_with_a_library_gives_the_matches_of_a_replay() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    let params = MotionParams { frames: 24, around: 8, rings: 9, ..Default::default() };
    write_frames(&root.join("bend"), MotionKind::BendMiddle, &params, 0);
    write_frames(&root.join("twist"), MotionKind::Twist, &params, 0);
    let live = MotionParams { frames: 20, phase: 0.3, ..params };
    write_frames(&root.join("live"), MotionKind::Twist, &live, 0);
    let o = run(&["library", "build", "bend", "twist", "-o", "lib.json"], root);
    assert!(o.status.success(), "{}", stderr(&o));
    let matches = |events: &str| -> Vec<String> {
        std::fs::read_to_string(root.join(events))
            .unwrap()
            .lines()
            .filter(|l| l.contains(r#""type":"match""#))
            .map(|l| l.split_once(",\"type\"").unwrap().1.to_string())
            .collect()
    };
    let o = run(&["segment", "live", "--library", "lib.json", "-o", "segment.jsonl"], root);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(&["replay", "live", "--library", "lib.json", "-o", "replay.jsonl", "--quiet"], root);
    assert!(o.status.success(), "{}", stderr(&o));
    let (batch, replayed) = (matches("segment.jsonl"), matches("replay.jsonl"));
    assert!(batch.len() >= 2, "{batch:?}");
    assert!(batch.iter().all(|m| m.contains(r#""metric":"signature""#)), "{batch:?}");
    assert_eq!(batch, replayed);
    assert!(batch.last().unwrap().contains(r#""best":[{"reference":"twist""#), "{:?}", batch.last());
}

#[test]
fn similarity_without_explain_gives_the_matrix_of_similarity_with_explain() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    for (name, kind) in [("a", MotionKind::BendTwo), ("b", MotionKind::Twist), ("c", MotionKind::BendBoth)] {
        write_frames(
            &root.join(name),
            kind,
            &MotionParams { frames: 16, around: 8, rings: 9, ..Default::default() },
            0,
        );
    }
    let plain = run(&["similarity", "a", "b", "c", "-o", "plain.csv"], root);
    assert!(plain.status.success(), "{}", stderr(&plain));
    let explained = run(&["similarity", "a", "b", "c", "-o", "explained.csv", "--explain", "e.json"], root);
    assert!(explained.status.success(), "{}", stderr(&explained));
    let read = |f: &str| std::fs::read(root.join(f)).unwrap();
    assert_eq!(read("plain.csv"), read("explained.csv"));
    // The explanation still holds every pair's aligned frames.
    let e: serde_json::Value = serde_json::from_slice(&read("e.json")).unwrap();
    let pairs = e["pairs"].as_array().expect("pairs");
    assert_eq!(pairs.len(), 3);
    assert!(pairs.iter().all(|p| !p["aligned"].as_array().expect("aligned").is_empty()), "{e}");
}
