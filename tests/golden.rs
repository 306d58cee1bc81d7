//! Golden event logs: the demo's live stream and a real-like recording (a noisy two-bend motion followed by
//! a rigid turn, synthesised here and replayed from OBJ files as `strainmatch replay` reads them) give the
//! JSON Lines stored in `tests/golden/`. The schema is pinned: every key, type and string must match; numbers
//! must agree to 1e-9 (the strain kernel may use other instructions on another CPU). A schema or behaviour
//! change is a visible diff: regenerate with `UPDATE_GOLDEN=1 cargo test --release --test golden` and
//! review it.

use std::path::PathBuf;

use serde_json::Value;
use strainmatch::sinks::{MemorySink, Sink};
use strainmatch::synth::{MotionKind, MotionParams, concatenate};
use strainmatch::{Config, Session};

fn golden_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden").join(format!("{name}.jsonl"))
}

fn close(a: &Value, b: &Value, at: &str) -> Result<(), String> {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            if (x - y).abs() <= 1e-9 * x.abs().max(y.abs()).max(1.0) {
                Ok(())
            } else {
                Err(format!("{at}: {x} != {y}"))
            }
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
            x.iter().zip(y).enumerate().try_for_each(|(i, (x, y))| close(x, y, &format!("{at}[{i}]")))
        }
        (Value::Object(x), Value::Object(y)) if x.keys().eq(y.keys()) => {
            x.iter().try_for_each(|(k, v)| close(v, &y[k], &format!("{at}.{k}")))
        }
        _ if a == b => Ok(()),
        _ => Err(format!("{at}: {a} != {b}")),
    }
}

fn check(name: &str, lines: &[String]) {
    let path = golden_path(name);
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::write(&path, lines.join("\n") + "\n").unwrap();
        return;
    }
    let golden = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e}; generate it with UPDATE_GOLDEN=1", path.display()));
    let golden: Vec<&str> = golden.lines().collect();
    for (i, (now, then)) in lines.iter().zip(&golden).enumerate() {
        let (a, b): (Value, Value) = (serde_json::from_str(now).unwrap(), serde_json::from_str(then).unwrap());
        if let Err(e) = close(&a, &b, "") {
            panic!("{name} line {i} differs from the golden log ({e}):\n  now    {now}\n  golden {then}");
        }
    }
    assert_eq!(lines.len(), golden.len(), "{name}: {} events now, {} in the golden log", lines.len(), golden.len());
}

#[test]
fn the_demo_live_stream_gives_its_golden_log() {
    let sets: Vec<String> = strainmatch::demo::DEMO_OVERRIDES.iter().map(|s| s.to_string()).collect();
    let config = Config::from_toml_str("", "demo", &sets).unwrap();
    let result = strainmatch::demo::run_demo(&config, &mut |_| {}).unwrap();
    let mut sink = MemorySink::new();
    for e in result.live_events {
        sink.event(e).unwrap();
    }
    check("demo_live", &sink.lines());
}

#[test]
fn a_real_like_recording_replays_to_its_golden_log() {
    let params =
        MotionParams { frames: 40, speed: 2.0, around: 12, rings: 25, noise: 0.0005, seed: 11, ..Default::default() };
    let turn = MotionParams { frames: 20, ..params.clone() };
    let seq = concatenate(&[(MotionKind::BendTwo, params), (MotionKind::Rigid, turn)]).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("take");
    strainmatch::io::write_obj_frames(&recording, &seq.faces, &seq.frames).unwrap();
    let config = Config::from_toml_str("", "golden", &["events.frames=true".into()]).unwrap();
    let session = Session::replay(&recording, &config).unwrap();
    let mut sink = MemorySink::new();
    for e in session.events() {
        sink.event(e.clone()).unwrap();
    }
    check("real_like", &sink.lines());
}
