//! The pipeline end to end on synthetic motions: the evolving graphs the paper's cylinders should give,
//! σ policies, bad frames, and the threaded runtime against the direct driver.

use std::sync::Arc;

use strainmatch::config::{Config, LabelSettings, OnError, SigmaPolicy, StrainSettings};
use strainmatch::events::{Event, KeyFrame};
use strainmatch::graph::NodeKind;
use strainmatch::labels::{Labeler, StrainSum, sigma_from_mean};
use strainmatch::mesh::{Frame, Topology};
use strainmatch::pipeline::{Input, Pipeline, run_direct};
use strainmatch::strain::StrainStage;
use strainmatch::synth::{MotionKind, MotionParams, SynthSequence, generate};

fn inputs(seq: &SynthSequence) -> Vec<Input> {
    let faces = Arc::new(seq.faces.clone());
    seq.frames
        .iter()
        .enumerate()
        .map(|(i, p)| {
            Input::Frame(Frame {
                index: i as u64,
                time: i as f64 / 30.0,
                positions: p.clone(),
                faces: Some(faces.clone()),
                origin: format!("synthetic/{i:04}.obj"),
            })
        })
        .collect()
}

fn topology(seq: &SynthSequence) -> Topology {
    Topology::new(seq.frames[0].len(), seq.faces.clone()).unwrap()
}

/// Each frame's strain, straight from the strain stage.
fn strain_frames(seq: &SynthSequence, topo: &Topology) -> Vec<strainmatch::strain::StrainFrame> {
    let mut strain = StrainStage::new(topo, &StrainSettings::default());
    seq.frames
        .iter()
        .enumerate()
        .map(|(i, p)| {
            strain.push(&Frame {
                index: i as u64,
                time: i as f64 / 30.0,
                positions: p.clone(),
                faces: None,
                origin: String::new(),
            })
        })
        .collect()
}

fn key_frames(events: &[Event]) -> Vec<&KeyFrame> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::KeyFrame(k) => Some(k),
            _ => None,
        })
        .collect()
}

fn run(kind: MotionKind, params: &MotionParams, config: &Config) -> Vec<Event> {
    let seq = generate(kind, params);
    let pipeline = Pipeline::new(&topology(&seq), config).unwrap();
    run_direct(pipeline, inputs(&seq))
}

#[test]
fn middle_bend_gives_rigid_deformed_rigid() {
    let events = run(MotionKind::BendMiddle, &MotionParams::default(), &Config::default());
    let keys = key_frames(&events);
    assert!(keys.len() >= 2, "expected at least a first frame and a bend start, got {}", keys.len());
    assert_eq!(keys[0].frame, 0);
    assert_eq!(keys[0].graph.kinds(), vec![NodeKind::Rigid], "first frame is one rigid node");
    let bent = keys.iter().find(|k| k.graph.kinds().contains(&NodeKind::Deformed)).expect("a key frame with a bend");
    assert_eq!(
        bent.graph.kinds(),
        vec![NodeKind::Rigid, NodeKind::Deformed, NodeKind::Rigid],
        "at frame {}",
        bent.frame
    );
    assert_eq!(bent.graph.edges(), vec![[0, 1], [1, 2]]);
    // The deformed band sits in the middle of the cylinder (rings are numbered bottom to top).
    let n = topology(&generate(MotionKind::BendMiddle, &MotionParams::default())).triangle_count() as f64;
    let band = bent.graph.nodes().nth(1).unwrap();
    let start = band.first_triangle as f64 / n;
    assert!((0.3..0.6).contains(&start), "band starts at {start} of the triangles");
}

#[test]
fn two_bends_show_their_regions_in_the_order_they_start() {
    let events = run(MotionKind::BendTwo, &MotionParams { frames: 60, ..Default::default() }, &Config::default());
    let keys = key_frames(&events);
    let n = topology(&generate(MotionKind::BendTwo, &MotionParams::default())).triangle_count() as f64;
    // Position (fraction of the height) of the deformed nodes of each key frame that has any.
    let deformed_positions: Vec<Vec<f64>> = keys
        .iter()
        .map(|k| {
            k.graph.nodes().filter(|x| x.kind == NodeKind::Deformed).map(|x| x.first_triangle as f64 / n).collect()
        })
        .filter(|v: &Vec<f64>| !v.is_empty())
        .collect();
    assert!(deformed_positions.len() >= 2, "{deformed_positions:?}");
    assert!(deformed_positions[0].iter().all(|&z| z > 0.5), "upper part first: {deformed_positions:?}");
    let later_lower = deformed_positions.iter().skip(1).any(|v| v.iter().any(|&z| z < 0.5));
    assert!(later_lower, "then the lower part: {deformed_positions:?}");
}

#[test]
fn rigid_motion_has_no_segments() {
    let events = run(MotionKind::Rigid, &MotionParams::default(), &Config::default());
    let keys = key_frames(&events);
    assert_eq!(keys.len(), 1, "only the first frame is a key frame");
    assert_eq!(keys[0].graph.kinds(), vec![NodeKind::Rigid]);
    assert!(events.iter().all(|e| !matches!(e, Event::SegmentStarted { .. })));
}

#[test]
fn running_sigma_at_frame_p_equals_global_sigma_over_frames_up_to_p() {
    let seq = generate(MotionKind::Twist, &MotionParams { frames: 12, ..Default::default() });
    let topo = topology(&seq);
    let strains = strain_frames(&seq, &topo);
    // Without smoothing (the paper) and with it: σ is taken over the strain the labels see.
    for smoothing in [0, 4] {
        let settings = LabelSettings { smoothing, ..LabelSettings::default() };
        let mut prep = Labeler::with_global_mean(&topo, &settings, 0.0);
        let prepared: Vec<Vec<f64>> = strains
            .iter()
            .map(|s| {
                let mut v = s.strain.clone();
                prep.prepare(&mut v);
                v
            })
            .collect();
        let mut running = Labeler::new(&topo, &settings).unwrap();
        for p in 0..strains.len() {
            let got = running.push(strains[p].clone()).sigma;
            let mut global = StrainSum::default();
            for s in &prepared[..=p] {
                global.add_frame(s);
            }
            let want = sigma_from_mean(global.mean(), &settings);
            let batch = Labeler::with_global_mean(
                &topo,
                &LabelSettings { sigma: SigmaPolicy::Global, ..settings.clone() },
                global.mean(),
            )
            .push(strains[p].clone())
            .sigma;
            assert!(
                (got - want).abs() <= 1e-12 * want,
                "smoothing {smoothing}, frame {p}: running {got} vs global {want}"
            );
            assert_eq!(batch, want);
        }
    }
}

#[test]
fn window_and_fixed_sigma() {
    let seq = generate(MotionKind::Twist, &MotionParams { frames: 10, ..Default::default() });
    let topo = topology(&seq);
    let strains = strain_frames(&seq, &topo);
    // Unsmoothed, so that the oracle can use the raw strain.
    let w = LabelSettings { sigma: SigmaPolicy::Window(3), smoothing: 0, ..Default::default() };
    let mut l = Labeler::new(&topo, &w).unwrap();
    for p in 0..strains.len() {
        let got = l.push(strains[p].clone()).sigma;
        let mut sum = StrainSum::default();
        for s in &strains[p.saturating_sub(2)..=p] {
            sum.add_frame(&s.strain);
        }
        assert!((got - sigma_from_mean(sum.mean(), &w)).abs() <= 1e-12 * got.max(1e-300), "frame {p}");
    }
    let f = LabelSettings { sigma: SigmaPolicy::Fixed(0.25), smoothing: 0, ..Default::default() };
    let mut l = Labeler::new(&topo, &f).unwrap();
    let out = l.push(strains[3].clone());
    assert_eq!(out.sigma, 0.25);
    let thr = 0.25 * (2.0f64 * 2.0f64.ln()).sqrt();
    let want: Vec<bool> = strains[3].strain.iter().map(|&e| e > thr).collect();
    assert_eq!(out.deformed, want);
}

/// A sequence with a frame of each kind of fault spliced in.
fn faulty_inputs() -> (Topology, Vec<Input>) {
    let seq = generate(MotionKind::BendMiddle, &MotionParams { frames: 12, ..Default::default() });
    let topo = topology(&seq);
    let mut ins = inputs(&seq);
    if let Input::Frame(f) = &mut ins[3] {
        f.positions.pop();
    }
    if let Input::Frame(f) = &mut ins[5] {
        f.positions[7][1] = f64::NAN;
    }
    if let Input::Frame(f) = &mut ins[7] {
        let mut faces = (*topo.shared_faces().as_ref()).clone();
        faces.swap(0, 1);
        f.faces = Some(Arc::new(faces));
    }
    ins.insert(
        9,
        Input::Error { origin: "synthetic/broken.obj".into(), message: "line 3: not a number".into(), position: None },
    );
    (topo, ins)
}

fn errors(events: &[Event]) -> Vec<String> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::FrameError { message, .. } => Some(message.clone()),
            _ => None,
        })
        .collect()
}

#[test]
fn bad_frames_are_reported_and_the_stream_goes_on() {
    let (topo, ins) = faulty_inputs();
    let events = run_direct(Pipeline::new(&topo, &Config::default()).unwrap(), ins);
    let errs = errors(&events);
    assert_eq!(errs.len(), 4, "{errs:?}");
    assert!(errs[0].contains("0003.obj") && errs[0].contains("vertices"), "{}", errs[0]);
    assert!(errs[1].contains("0005.obj") && errs[1].contains("vertex 7"), "{}", errs[1]);
    assert!(errs[2].contains("0007.obj") && errs[2].contains("face 0"), "{}", errs[2]);
    assert!(errs[3].contains("not a number"), "{}", errs[3]);
    match events.last() {
        Some(Event::Summary { frames, errors, .. }) => {
            assert_eq!((*frames, *errors), (9, 4));
        }
        other => panic!("last event should be the summary, got {other:?}"),
    }
}

#[test]
fn bad_frames_stop_the_stream_when_configured_and_keep_earlier_results() {
    let (topo, ins) = faulty_inputs();
    let mut config = Config::default();
    config.input.on_error = OnError::Stop;
    let events = run_direct(Pipeline::new(&topo, &config).unwrap(), ins);
    assert_eq!(errors(&events).len(), 1);
    assert!(key_frames(&events).iter().any(|k| k.frame == 0), "the first key frame is kept");
    match events.last() {
        Some(Event::Summary { frames, errors, .. }) => assert_eq!((*frames, *errors), (3, 1)),
        other => panic!("{other:?}"),
    }
}

#[test]
fn out_of_order_frames_are_rejected() {
    let seq = generate(MotionKind::BendMiddle, &MotionParams { frames: 6, ..Default::default() });
    let mut ins = inputs(&seq);
    ins.swap(2, 3);
    let events = run_direct(Pipeline::new(&topology(&seq), &Config::default()).unwrap(), ins);
    let errs = errors(&events);
    assert_eq!(errs.len(), 1);
    assert!(errs[0].contains("0002.obj") && errs[0].contains("after frame 3"), "{}", errs[0]);
}

#[test]
fn threaded_runtime_equals_direct_driver() {
    let mut config = Config::default();
    config.events.frames = true;
    for kind in [MotionKind::BendTwo, MotionKind::Twist] {
        let seq = generate(kind, &MotionParams { frames: 30, noise: 0.001, ..Default::default() });
        let topo = topology(&seq);
        let (_, faulty) = faulty_inputs();
        let direct = run_direct(Pipeline::new(&topo, &config).unwrap(), inputs(&seq));
        for capacity in [1, 64] {
            let mut threaded = Vec::new();
            Pipeline::new(&topo, &config)
                .unwrap()
                .run_threaded(inputs(&seq), capacity, |e| {
                    threaded.push(e);
                    Ok::<(), ()>(())
                })
                .unwrap();
            assert_eq!(threaded, direct, "{kind:?}, capacity {capacity}");
        }
        // And with faults, under both error policies.
        let ftopo = faulty_inputs().0;
        for on_error in [OnError::Skip, OnError::Stop] {
            let mut c = config.clone();
            c.input.on_error = on_error;
            let direct = run_direct(Pipeline::new(&ftopo, &c).unwrap(), faulty.clone());
            let mut threaded = Vec::new();
            Pipeline::new(&ftopo, &c)
                .unwrap()
                .run_threaded(faulty.clone(), 1, |e| {
                    threaded.push(e);
                    Ok::<(), ()>(())
                })
                .unwrap();
            assert_eq!(threaded, direct, "faulty input, {on_error:?}");
        }
    }
}

#[test]
fn a_failing_sink_stops_the_threads() {
    let seq = generate(MotionKind::BendMiddle, &MotionParams { frames: 200, ..Default::default() });
    let topo = topology(&seq);
    let mut config = Config::default();
    config.events.frames = true;
    let mut seen = 0;
    let r = Pipeline::new(&topo, &config).unwrap().run_threaded(inputs(&seq), 1, |_| {
        seen += 1;
        if seen == 5 { Err("sink closed") } else { Ok(()) }
    });
    assert_eq!(r, Err("sink closed"));
}

#[test]
fn resampling_to_half_the_rate_halves_the_frames_in_both_drivers() {
    let seq = generate(MotionKind::BendTwo, &MotionParams { frames: 41, ..Default::default() });
    let topo = topology(&seq);
    let mut config = Config::default();
    config.events.frames = true;
    config.resample.fps = 15.0;
    let direct = run_direct(Pipeline::new(&topo, &config).unwrap(), inputs(&seq));
    let times: Vec<f64> = direct
        .iter()
        .filter_map(|e| match e {
            Event::Frame { time, .. } => Some(*time),
            _ => None,
        })
        .collect();
    // 41 frames at 30 fps span 0 ..= 4/3 s: 21 frames at 15 fps.
    assert_eq!(times.len(), 21);
    for (k, t) in times.iter().enumerate() {
        assert!((t - k as f64 / 15.0).abs() < 1e-12, "frame {k} at {t}");
    }
    let mut threaded = Vec::new();
    Pipeline::new(&topo, &config)
        .unwrap()
        .run_threaded(inputs(&seq), 2, |e| {
            threaded.push(e);
            Ok::<(), ()>(())
        })
        .unwrap();
    assert_eq!(threaded, direct);
}
