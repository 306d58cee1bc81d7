//! The demo end to end: its library separates the motions, and its live view switches to the right
//! reference within a few key frames after the live motion changes.

use strainmatch::config::Config;
use strainmatch::demo::{class_of, run_demo};
use strainmatch::events::Event;

fn demo_config() -> Config {
    Config::from_toml_str(
        "",
        "demo",
        &strainmatch::demo::DEMO_OVERRIDES.iter().map(|s| s.to_string()).collect::<Vec<_>>(),
    )
    .unwrap()
}

#[test]
fn live_view_switches_to_the_second_motion_within_a_few_key_frames() {
    let mut seen = 0;
    let result = run_demo(&demo_config(), &mut |_| seen += 1).unwrap();
    assert_eq!(seen, result.live_events.len());
    let best = result.best_over_time();
    for b in &best {
        eprintln!("{b:?}");
    }
    assert!(!best.is_empty(), "the live run produced match events");
    // Before the change the best match is the first motion's class, most of the time.
    let before: Vec<_> = best.iter().filter(|(f, _, _)| *f <= result.change_frame).collect();
    let right = before.iter().filter(|(_, r, _)| class_of(r) == result.live_classes.0).count();
    assert!(2 * right > before.len(), "before the change: {before:?}");
    let latency = result.switch_latency().expect("the live view switches to the second motion");
    let frames = result.switch_frames().expect("the live view switches to the second motion");
    eprintln!("switched {frames} frames ({latency} match events) after the change");
    // Issue 10: per-frame matching on signatures switches within 10 frames of the change.
    assert!(frames <= 10, "switched after {frames} frames: {best:?}");
    let keys = result.live_events.iter().filter(|e| matches!(e, Event::KeyFrame(k) if k.label.is_some())).count();
    assert!(keys >= 6, "labelled key frames: {keys}");
}

#[test]
fn paper_metric_live_view_switches_within_a_few_key_frames() {
    let mut config = demo_config();
    config.metric = strainmatch::config::Metric::Paper;
    let result = run_demo(&config, &mut |_| {}).unwrap();
    let latency = result.switch_latency().expect("the live view switches to the second motion");
    assert!(latency <= 4, "switched after {latency} key frames");
    assert!(result.live_events.iter().all(|e| !matches!(e, Event::Match { metric: Some(_), .. })));
}

#[test]
fn library_similarity_is_higher_within_a_motion_than_between() {
    for metric in ["paper", "fused"] {
        library_similarity_separates_motions(metric);
    }
}

fn library_similarity_separates_motions(metric: &str) {
    let mut config = demo_config();
    config.metric = metric.parse().unwrap();
    let result = run_demo(&config, &mut |_| {}).unwrap();
    let r = &result.similarity;
    let (mut within, mut between) = (Vec::new(), Vec::new());
    for i in 0..r.names.len() {
        for j in i + 1..r.names.len() {
            if class_of(&r.names[i]) == class_of(&r.names[j]) {
                within.push(r.rho[i][j])
            } else {
                between.push(r.rho[i][j])
            }
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    eprintln!("{metric}: within {:.3} between {:.3}", mean(&within), mean(&between));
    assert!(mean(&within) > mean(&between) + 0.05, "within {} vs between {}", mean(&within), mean(&between));
}
