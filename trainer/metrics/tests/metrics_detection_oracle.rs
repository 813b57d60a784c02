//! Detection mAP/NDS against the official nuScenes devkit 1.2.0: the same predictions are
//! evaluated by `momad_metrics::evaluate_detection` and by the devkit (through
//! `tests/oracles/devkit_detection_eval.py`) on a devkit-loadable tree written by this test, and
//! every number — mAP, NDS, the five mean TP errors, each class's AP per threshold and TP errors —
//! must agree to 1e-6.

mod metrics_support;

use std::ffi::OsStr;
use std::fs::File;
use std::io::BufWriter;

use metrics_support::devkit_tree::{DevkitTree, SPLIT, VERSION};
use metrics_support::{ScratchDir, run_oracle};
use momad_dataloader::classes::DetClass;
use momad_metrics::detection::DEVKIT_CLASS_ORDER;
use momad_metrics::{
    DetectionConfig, DetectionMetrics, DetectionPrediction, DetectionResultsMeta, DetectionSample,
    evaluate_detection, write_detection_results,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;

const TOLERANCE: f64 = 1e-6;

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

fn yaw_quat(yaw: f64) -> [f64; 4] {
    [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()]
}

fn yaw_of(q: &[f64; 4]) -> f64 {
    2.0 * q[3].atan2(q[0])
}

/// A prediction equal to a GT box.
fn copy_of(g: &momad_metrics::DetectionGtBox, score: f64) -> DetectionPrediction {
    DetectionPrediction {
        class: g.class,
        translation: g.translation,
        size_wlh: g.size_wlh,
        rotation_wxyz: g.rotation_wxyz,
        velocity_xy: g.velocity_xy.unwrap_or([0.0, 0.0]),
        score,
        attribute: g.attribute.clone().unwrap_or_default(),
    }
}

fn with_predictions(
    gt: &[DetectionSample],
    mut f: impl FnMut(usize, &DetectionSample) -> Vec<DetectionPrediction>,
) -> Vec<DetectionSample> {
    gt.iter()
        .enumerate()
        .map(|(i, s)| DetectionSample {
            predictions: f(i, s),
            ..s.clone()
        })
        .collect()
}

/// Pred = GT, one score for all (every prediction tied).
fn perfect(gt: &[DetectionSample]) -> Vec<DetectionSample> {
    with_predictions(gt, |_, s| s.gt.iter().map(|g| copy_of(g, 0.9)).collect())
}

/// A random false positive around the ego.
fn false_positive(
    rng: &mut ChaCha8Rng,
    s: &DetectionSample,
    classes: &[DetClass],
) -> DetectionPrediction {
    let class = classes[rng.random_range(0..classes.len())];
    let (r, a) = (
        rng.random_range(0.0..55.0),
        rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
    );
    DetectionPrediction {
        class,
        translation: [
            s.ego_translation[0] + r * a.cos(),
            s.ego_translation[1] + r * a.sin(),
            1.0,
        ],
        size_wlh: [1.5, 3.0, 1.5],
        rotation_wxyz: yaw_quat(a),
        velocity_xy: [gauss(rng), gauss(rng)],
        score: rng.random_range(0.0..0.6),
        attribute: class.default_attribute().to_string(),
    }
}

/// σ = 0.4 m centre noise, size/yaw/velocity noise, wrong attributes, misses, 2 FPs per sample.
fn noisy(
    gt: &[DetectionSample],
    seed: u64,
    quantise: bool,
    classes: &[DetClass],
) -> Vec<DetectionSample> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    with_predictions(gt, |_, s| {
        let mut out = Vec::new();
        for g in s.gt.iter().filter(|g| classes.contains(&g.class)) {
            if rng.random::<f64>() < 0.15 {
                continue;
            }
            let mut p = copy_of(g, rng.random_range(0.05..1.0));
            p.translation[0] += 0.4 * gauss(&mut rng);
            p.translation[1] += 0.4 * gauss(&mut rng);
            for v in &mut p.size_wlh {
                *v *= 1.0 + 0.1 * gauss(&mut rng).clamp(-3.0, 3.0);
            }
            let flip = if g.class == DetClass::Barrier && rng.random::<f64>() < 0.5 {
                std::f64::consts::PI
            } else {
                0.0
            };
            p.rotation_wxyz = yaw_quat(yaw_of(&g.rotation_wxyz) + 0.2 * gauss(&mut rng) + flip);
            p.velocity_xy = [
                p.velocity_xy[0] + 0.5 * gauss(&mut rng),
                p.velocity_xy[1] + 0.5 * gauss(&mut rng),
            ];
            if rng.random::<f64>() < 0.2 {
                p.attribute = g.class.default_attribute().to_string();
            }
            if quantise {
                p.score = [0.25, 0.5, 0.75][rng.random_range(0..3)];
                if rng.random::<f64>() < 0.3 {
                    // A duplicate with the same score: which one is the TP depends on the index order.
                    let mut dup = p.clone();
                    dup.translation[0] += 0.3;
                    dup.velocity_xy[1] += 1.0;
                    out.push(dup);
                }
            }
            out.push(p);
        }
        for _ in 0..2 {
            let mut fp = false_positive(&mut rng, s, classes);
            if quantise {
                fp.score = [0.25, 0.5][rng.random_range(0..2)];
            }
            out.push(fp);
        }
        out
    })
}

/// Perfect in-range predictions plus FPs exactly at, just inside and beyond each class range.
fn out_of_range(gt: &[DetectionSample]) -> Vec<DetectionSample> {
    with_predictions(gt, |i, s| {
        let mut out: Vec<DetectionPrediction> = s.gt.iter().map(|g| copy_of(g, 0.6)).collect();
        for (k, class) in DetClass::ALL.into_iter().enumerate() {
            let r = class.eval_range();
            // (r·0.6, r·0.8) has length r; with ego coordinates in quarter metres these are exact
            // in the straight scene.
            for (j, scale) in [1.0, 0.999, 1.2].into_iter().enumerate() {
                let d = [0.6 * r * scale, 0.8 * r * scale];
                out.push(DetectionPrediction {
                    class,
                    translation: [
                        s.ego_translation[0] + d[0],
                        s.ego_translation[1] + d[1],
                        1.0,
                    ],
                    size_wlh: [1.0, 1.0, 1.0],
                    rotation_wxyz: [1.0, 0.0, 0.0, 0.0],
                    velocity_xy: [0.0, 0.0],
                    score: 0.1 + 0.01 * ((i * 31 + k * 3 + j) % 50) as f64,
                    attribute: String::new(),
                });
            }
        }
        out
    })
}

/// Only cars and pedestrians are predicted (noisy); one sample has no predictions at all.
fn missing_classes(gt: &[DetectionSample], seed: u64) -> Vec<DetectionSample> {
    let mut v = noisy(gt, seed, false, &[DetClass::Car, DetClass::Pedestrian]);
    v[3].predictions.clear();
    v
}

/// Exact positions, random velocities and attributes, all scores equal (GT velocities NaN for
/// single annotations and 2 s gaps).
fn velocity_errors(gt: &[DetectionSample], seed: u64) -> Vec<DetectionSample> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    with_predictions(gt, |_, s| {
        s.gt.iter()
            .map(|g| {
                let mut p = copy_of(g, 0.5);
                p.velocity_xy = [3.0 * gauss(&mut rng), 3.0 * gauss(&mut rng)];
                if rng.random::<f64>() < 0.5 {
                    p.attribute = g.class.default_attribute().to_string();
                }
                p
            })
            .collect()
    })
}

fn num(v: &Value) -> Option<f64> {
    v.as_f64()
}

/// Compares one summary; returns the largest absolute deviation.
fn compare(name: &str, ours: &DetectionMetrics, devkit: &Value) -> f64 {
    let mut max_dev = 0.0f64;
    let mut check = |what: String, a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) => {
            let d = (a - b).abs();
            assert!(
                d <= TOLERANCE,
                "{name}: {what}: momad {a} vs devkit {b} (|Δ| = {d:e})"
            );
            max_dev = max_dev.max(d);
        }
        (None, None) => {}
        _ => panic!("{name}: {what}: momad {a:?} vs devkit {b:?} (NaN pattern differs)"),
    };
    check(
        "mean_ap".into(),
        Some(ours.mean_ap),
        num(&devkit["mean_ap"]),
    );
    check(
        "nd_score".into(),
        Some(ours.nd_score),
        num(&devkit["nd_score"]),
    );
    let metric = |e: &momad_metrics::detection::TpErrors, m: &str| match m {
        "trans_err" => e.trans_err,
        "scale_err" => e.scale_err,
        "orient_err" => e.orient_err,
        "vel_err" => e.vel_err,
        _ => e.attr_err,
    };
    for m in [
        "trans_err",
        "scale_err",
        "orient_err",
        "vel_err",
        "attr_err",
    ] {
        check(
            format!("tp_errors.{m}"),
            metric(&ours.tp_errors, m),
            num(&devkit["tp_errors"][m]),
        );
    }
    for c in &ours.classes {
        let cname = c.class.name();
        for t in &c.ap {
            let key = format!("{:?}", t.dist_th);
            check(
                format!("label_aps.{cname}.{key}"),
                Some(t.ap),
                num(&devkit["label_aps"][cname][&key]),
            );
        }
        check(
            format!("mean_dist_aps.{cname}"),
            Some(c.mean_ap),
            num(&devkit["mean_dist_aps"][cname]),
        );
        for m in [
            "trans_err",
            "scale_err",
            "orient_err",
            "vel_err",
            "attr_err",
        ] {
            check(
                format!("label_tp_errors.{cname}.{m}"),
                metric(&c.tp_errors, m),
                num(&devkit["label_tp_errors"][cname][m]),
            );
        }
    }
    max_dev
}

#[test]
fn detection_metrics_match_the_nuscenes_devkit() {
    let scratch = ScratchDir::new("metrics-detection-oracle");
    let root = scratch.path().join("nuscenes");
    let tree = DevkitTree::generate(7);
    tree.write(&root)
        .unwrap_or_else(|e| panic!("cannot write the devkit tree under {}: {e}", root.display()));
    let gt = tree.detection_samples();

    // The world exercises the filters it is meant to.
    let cfg = DetectionConfig::default();
    let bicycles = |samples: &[DetectionSample]| {
        evaluate_detection(&perfect(samples), &cfg)
            .expect("valid predictions")
            .class(DetClass::Bicycle)
            .map(|c| c.num_gt)
    };
    let without_racks: Vec<DetectionSample> = gt
        .iter()
        .map(|s| DetectionSample {
            bicycle_racks: vec![],
            ..s.clone()
        })
        .collect();
    let (kept, unfiltered) = (
        bicycles(&gt).unwrap_or(0),
        bicycles(&without_racks).unwrap_or(0),
    );
    assert_eq!(
        unfiltered - kept,
        12,
        "the rack filter should drop the 12 racked bicycle annotations"
    );
    assert!(
        gt.iter()
            .flat_map(|s| &s.gt)
            .any(|g| g.velocity_xy.is_none()),
        "some GT velocities must be NaN"
    );
    assert!(
        gt.iter().flat_map(|s| &s.gt).any(|g| g.num_pts == 0),
        "some GT boxes must have no points"
    );

    let sets: Vec<(&str, Vec<DetectionSample>)> = vec![
        ("perfect", perfect(&gt)),
        ("noisy", noisy(&gt, 1, false, &DetClass::ALL)),
        ("ties", noisy(&gt, 2, true, &DetClass::ALL)),
        ("out_of_range", out_of_range(&gt)),
        ("missing_classes", missing_classes(&gt, 3)),
        ("velocity_errors", velocity_errors(&gt, 4)),
    ];
    let mut paths = Vec::new();
    for (name, samples) in &sets {
        let path = scratch.path().join(format!("results_{name}.json"));
        let file =
            File::create(&path).unwrap_or_else(|e| panic!("cannot create {}: {e}", path.display()));
        write_detection_results(
            BufWriter::new(file),
            DetectionResultsMeta::default(),
            samples,
        )
        .unwrap_or_else(|e| panic!("{name}: {e}"));
        paths.push(path);
    }
    let out = scratch.path().join("devkit.json");
    let work = scratch.path().join("work");
    let mut args: Vec<&OsStr> = vec![
        OsStr::new("--dataroot"),
        root.as_os_str(),
        OsStr::new("--version"),
        OsStr::new(VERSION),
        OsStr::new("--eval-set"),
        OsStr::new(SPLIT),
        OsStr::new("--out"),
        out.as_os_str(),
        OsStr::new("--work-dir"),
        work.as_os_str(),
    ];
    args.extend(paths.iter().map(|p| p.as_os_str()));
    run_oracle("devkit_detection_eval.py", &args);
    let text = std::fs::read_to_string(&out)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", out.display()));
    let devkit: Vec<Value> =
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("bad oracle output: {e}"));
    assert_eq!(devkit.len(), sets.len());

    for ((name, samples), d) in sets.iter().zip(&devkit) {
        let ours = evaluate_detection(samples, &cfg).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(
            ours.classes.iter().map(|c| c.class).collect::<Vec<_>>(),
            DEVKIT_CLASS_ORDER.to_vec()
        );
        let dev = compare(name, &ours, d);
        eprintln!(
            "{name:>16}: mAP {:.6} NDS {:.6} — max |momad − devkit| = {dev:e}",
            ours.mean_ap, ours.nd_score
        );
    }
}
