//! Project hygiene: every Rust file opens with a `//!` doc, `config/default.toml` equals the built-in
//! defaults, and every file in `config/` loads.

use std::path::{Path, PathBuf};

use strainmatch::config::Config;

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            if p.file_name().is_some_and(|n| n == "target" || n == "corpus" || n == "artifacts") {
                continue;
            }
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn every_rust_file_opens_with_a_module_doc() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for d in ["src", "tests", "benches", "examples", "fuzz/fuzz_targets"] {
        rust_files(&root.join(d), &mut files);
    }
    assert!(files.len() > 10, "found only {} files", files.len());
    let missing: Vec<String> = files
        .iter()
        .filter(|f| !std::fs::read_to_string(f).unwrap_or_default().trim_start().starts_with("//!"))
        .map(|f| f.display().to_string())
        .collect();
    assert!(missing.is_empty(), "files without a //! doc: {missing:?}");
}

#[test]
fn default_toml_equals_the_built_in_defaults() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/default.toml");
    let loaded = Config::load(Some(&path), &[]).unwrap();
    assert_eq!(loaded, Config::default());
    // And it names every key: serialising the defaults gives no key the file lacks.
    let text = std::fs::read_to_string(&path).unwrap();
    let file: toml::Table = text.parse().unwrap();
    let defaults: toml::Table = toml::Value::try_from(Config::default()).unwrap().try_into().unwrap();
    for (section, table) in &defaults {
        let Some(t) = table.as_table() else {
            assert!(file.contains_key(section), "default.toml lacks top-level key {section}");
            continue;
        };
        for key in t.keys() {
            let present = file.get(section).and_then(|s| s.as_table()).is_some_and(|s| s.contains_key(key));
            assert!(present, "config/default.toml lacks [{section}] {key}");
        }
    }
}

#[test]
fn every_config_file_loads() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap().flatten() {
        if e.path().extension().is_some_and(|x| x == "toml") {
            Config::load(Some(&e.path()), &[]).unwrap_or_else(|err| panic!("{}: {err}", e.path().display()));
            n += 1;
        }
    }
    assert!(n >= 1);
}
