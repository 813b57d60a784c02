//! Map AP against `tests/oracles/map_ap_oracle.py`, a shapely/numpy re-statement of SparseDrive's
//! Chamfer AP (spec §7.3 "Map"): random GT lines and noisy, duplicated, mislabelled and false
//! predictions, plus edge cases (a class without GT or without predictions, tied scores,
//! predictions exactly at a threshold distance). Every class's AP at every threshold, the class
//! APs, mAP and the Chamfer distance of every same-class pair must agree.

mod metrics_support;

use metrics_support::{gauss, oracle_json};
use momad_dataloader::classes::MapClass;
use momad_metrics::map_ap::{MAP_INTERP_POINTS, chamfer_distance, resample_polyline};
use momad_metrics::{MapLine, MapPrediction, MapSample, evaluate_map};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};

/// Both sides compute in f64 (numpy float64), in a different order (shapely's interpolation,
/// numpy's pairwise sums): distances differ by ~1e-15 relative, and AP is a sum of count ratios
/// once the TP/FP decisions agree, while one flipped decision moves an AP by ≥ 1/(GT · preds)
/// ≫ 1e-9. The exact-threshold cases are built so that both compute the distance exactly.
const TOLERANCE: f64 = 1e-9;

struct Case {
    name: &'static str,
    samples: Vec<MapSample>,
}

fn class_of(i: usize) -> MapClass {
    MapClass::ALL[i % MapClass::COUNT]
}

/// A random polyline in a 60 m square; ped crossings are closed rectangles, others random walks
/// that now and then repeat a vertex (a zero-length segment).
fn random_line(rng: &mut ChaCha8Rng, class: MapClass) -> Vec<[f64; 2]> {
    let (x, y) = (rng.random_range(-30.0..30.0), rng.random_range(-30.0..30.0));
    if class == MapClass::PedCrossing {
        let (a, l, w) = (
            rng.random_range(-3.2..3.2f64),
            rng.random_range(3.0..12.0),
            rng.random_range(2.0..5.0),
        );
        let (u, v) = ([a.cos(), a.sin()], [-a.sin(), a.cos()]);
        let corner = |s: f64, t: f64| {
            [
                x + s * l * u[0] + t * w * v[0],
                y + s * l * u[1] + t * w * v[1],
            ]
        };
        return vec![
            corner(0.0, 0.0),
            corner(1.0, 0.0),
            corner(1.0, 1.0),
            corner(0.0, 1.0),
            corner(0.0, 0.0),
        ];
    }
    let mut heading = rng.random_range(-3.2..3.2f64);
    let mut p = [x, y];
    let mut out = vec![p];
    for _ in 0..rng.random_range(1..6) {
        heading += rng.random_range(-0.6..0.6);
        let step = rng.random_range(1.0..8.0);
        p = [p[0] + step * heading.cos(), p[1] + step * heading.sin()];
        out.push(p);
        if rng.random::<f64>() < 0.05 {
            out.push(p);
        }
    }
    out
}

/// A prediction of `gt`: vertices jittered by σ ∈ [0.05, 1.4) m, sometimes reversed, sometimes
/// with an extra midpoint, so that Chamfer distances fall on both sides of every threshold.
fn noisy_copy(rng: &mut ChaCha8Rng, gt: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let sigma = rng.random_range(0.05..1.4);
    let mut pts: Vec<[f64; 2]> = gt
        .iter()
        .map(|p| [p[0] + sigma * gauss(rng), p[1] + sigma * gauss(rng)])
        .collect();
    if rng.random::<f64>() < 0.3 {
        pts.reverse();
    }
    if rng.random::<f64>() < 0.3 {
        let m = [(pts[0][0] + pts[1][0]) / 2.0, (pts[0][1] + pts[1][1]) / 2.0];
        pts.insert(1, m);
    }
    pts
}

fn random_sample(
    rng: &mut ChaCha8Rng,
    index: usize,
    score: &mut dyn FnMut(&mut ChaCha8Rng) -> f64,
) -> MapSample {
    let mut gt = Vec::new();
    let mut predictions = Vec::new();
    for class in MapClass::ALL {
        for _ in 0..rng.random_range(0..4) {
            let points = random_line(rng, class);
            let copies = match rng.random::<f64>() {
                r if r < 0.2 => 0,
                r if r < 0.85 => 1,
                _ => 2,
            };
            for _ in 0..copies {
                // One in ten copies carries the wrong class.
                let label = if rng.random::<f64>() < 0.1 {
                    class_of(class.index() + 1)
                } else {
                    class
                };
                predictions.push(MapPrediction {
                    class: label,
                    points: noisy_copy(rng, &points),
                    score: score(rng),
                });
            }
            gt.push(MapLine { class, points });
        }
        for _ in 0..rng.random_range(0..3) {
            predictions.push(MapPrediction {
                class,
                points: random_line(rng, class),
                score: score(rng),
            });
        }
    }
    // List order independent of class order.
    for i in (1..predictions.len()).rev() {
        predictions.swap(i, rng.random_range(0..=i));
    }
    MapSample {
        token: format!("s{index}"),
        gt,
        predictions,
    }
}

/// A 10 m line along x at height `y`.
fn hline(y: f64) -> Vec<[f64; 2]> {
    vec![[0.0, y], [10.0, y]]
}

fn gt(class: MapClass, points: Vec<[f64; 2]>) -> MapLine {
    MapLine { class, points }
}

fn pred(class: MapClass, points: Vec<[f64; 2]>, score: f64) -> MapPrediction {
    MapPrediction {
        class,
        points,
        score,
    }
}

fn sample(token: &str, gt: Vec<MapLine>, predictions: Vec<MapPrediction>) -> MapSample {
    MapSample {
        token: token.into(),
        gt,
        predictions,
    }
}

/// Horizontal 10 m lines offset by exactly 0.5 / 1.0 / 1.5 m from their GT (both sides compute
/// the distance exactly: equal x after resampling, |Δy| exact), and by 2⁻³⁰ m more. 1.5 m is also
/// the edge of momad's bounding-box pruning.
fn exact_threshold_case() -> Vec<MapSample> {
    let tiny = 2f64.powi(-30);
    let mut samples = Vec::new();
    for (k, class) in MapClass::ALL.into_iter().enumerate() {
        let thr = [0.5, 1.0, 1.5][k];
        samples.push(sample(
            &format!("at-{thr}"),
            vec![gt(class, hline(0.0)), gt(class, hline(40.0))],
            vec![
                pred(class, hline(thr), 0.9),
                pred(class, hline(40.0 - thr - tiny), 0.8),
            ],
        ));
    }
    samples
}

/// Scores tied inside a sample (which prediction covers the shared GT) and across samples (the
/// TP/FP order of equal scores in the PR curve).
fn tie_case() -> Vec<MapSample> {
    let d = MapClass::Divider;
    let b = MapClass::Boundary;
    vec![
        sample(
            "fp-first",
            vec![],
            vec![pred(b, hline(5.0), 0.7), pred(d, hline(0.2), 0.6)],
        ),
        sample(
            "shared-gt",
            vec![gt(d, hline(0.0)), gt(b, hline(20.0))],
            // Both nearest to the divider GT: at 1.0 m the first listed covers it, at 0.5 m only
            // the first is close enough.
            vec![
                pred(d, hline(0.3), 0.6),
                pred(d, hline(0.8), 0.6),
                pred(b, hline(20.4), 0.7),
            ],
        ),
    ]
}

fn cases() -> Vec<Case> {
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let random = (0..60)
        .map(|i| random_sample(&mut rng, i, &mut |r| r.random_range(0.0..1.0)))
        .collect();
    let coarse = (0..25)
        .map(|i| {
            random_sample(&mut rng, i, &mut |r| {
                [0.3, 0.5, 0.7, 0.9][r.random_range(0..4)]
            })
        })
        .collect();
    let d = MapClass::Divider;
    let p = MapClass::PedCrossing;
    vec![
        Case {
            name: "random",
            samples: random,
        },
        Case {
            name: "random_tied_scores",
            samples: coarse,
        },
        Case {
            name: "exact_thresholds",
            samples: exact_threshold_case(),
        },
        Case {
            name: "ties",
            samples: tie_case(),
        },
        Case {
            // Ped crossing: predictions, no GT. Divider: GT, no predictions. Boundary: nothing.
            name: "class_without_gt_or_predictions",
            samples: vec![
                sample("a", vec![gt(d, hline(0.0))], vec![pred(p, hline(0.0), 0.9)]),
                sample("b", vec![], vec![pred(p, hline(3.0), 0.4)]),
            ],
        },
        Case {
            name: "no_predictions",
            samples: vec![
                sample("a", vec![gt(d, hline(0.0)), gt(p, hline(5.0))], vec![]),
                sample("b", vec![], vec![]),
            ],
        },
    ]
}

fn assert_close(what: &str, got: f64, want: f64) {
    assert!(
        (got - want).abs() <= TOLERANCE * want.abs().max(1.0),
        "{what}: momad {got} vs oracle {want}"
    );
}

#[test]
fn map_ap_matches_the_reference_definition() {
    let cases = cases();
    let input = json!({
        "cases": cases.iter().map(|c| json!({"name": c.name, "samples": c.samples})).collect::<Vec<_>>(),
    });
    let out: Value = oracle_json("map_ap_oracle.py", "metrics-map-ap-oracle", &input);

    // How often an AP lies strictly inside (0, 1), and how the random pairs spread over the
    // thresholds: the comparison must exercise partial matches and every threshold.
    let mut partial_aps = 0;
    let mut pairs_by_band = [0usize; 4];
    for (case, want) in cases.iter().zip(out["cases"].as_array().expect("cases")) {
        let name = case.name;
        assert_eq!(want["name"], name, "oracle case order");
        let got = evaluate_map(&case.samples).unwrap_or_else(|e| panic!("{name}: {e}"));
        for c in &got.classes {
            let w = &want["classes"][c.class.name()];
            let ctx = format!("{name}/{}", c.class.name());
            assert_eq!(
                c.num_gts as u64,
                w["num_gts"].as_u64().expect("num_gts"),
                "{ctx}: num_gts"
            );
            assert_eq!(
                c.num_preds as u64,
                w["num_preds"].as_u64().expect("num_preds"),
                "{ctx}: num_preds"
            );
            for (t, ap) in c.ap_by_threshold.iter().enumerate() {
                let want_ap = w["ap_by_threshold"][t].as_f64().expect("ap");
                assert_close(&format!("{ctx}: AP@{}", got.thresholds[t]), *ap, want_ap);
                partial_aps += usize::from(*ap > 0.0 && *ap < 1.0);
            }
            assert_close(&format!("{ctx}: AP"), c.ap, w["ap"].as_f64().expect("ap"));
        }
        assert_close(
            &format!("{name}: mAP"),
            got.mean_ap,
            want["mean_ap"].as_f64().expect("mAP"),
        );

        for (si, s) in case.samples.iter().enumerate() {
            let gts: Vec<_> =
                s.gt.iter()
                    .map(|g| resample_polyline(&g.points, MAP_INTERP_POINTS))
                    .collect();
            for (pi, p) in s.predictions.iter().enumerate() {
                let line = resample_polyline(&p.points, MAP_INTERP_POINTS);
                for (gi, g) in s.gt.iter().enumerate() {
                    let w = &want["chamfer"][si][pi][gi];
                    if g.class != p.class {
                        assert!(w.is_null(), "{name}: sample {si} pred {pi} gt {gi}");
                        continue;
                    }
                    let want_d = w.as_f64().expect("chamfer");
                    assert_close(
                        &format!("{name}: Chamfer of sample {si} pred {pi} gt {gi}"),
                        chamfer_distance(&line, &gts[gi]),
                        want_d,
                    );
                    if name == "random" {
                        pairs_by_band[[0.5, 1.0, 1.5].iter().filter(|t| want_d > **t).count()] += 1;
                    }
                }
            }
        }
    }
    assert!(
        partial_aps >= 10,
        "only {partial_aps} APs strictly between 0 and 1"
    );
    assert!(
        pairs_by_band.iter().all(|n| *n >= 10),
        "random Chamfer distances by band ≤0.5 / ≤1 / ≤1.5 / >1.5: {pairs_by_band:?}"
    );

    // The edge cases' expected values, so that the oracle's own reading is pinned too.
    let ap_of = |case: &str, class: &str| -> Vec<f64> {
        let c = out["cases"]
            .as_array()
            .expect("cases")
            .iter()
            .find(|c| c["name"] == case)
            .expect("case");
        serde_json::from_value(c["classes"][class]["ap_by_threshold"].clone()).expect("aps")
    };
    // Offset exactly at the threshold: TP there (inclusive); 2⁻³⁰ m beyond: FP there.
    assert_eq!(
        ap_of("exact_thresholds", "ped_crossing"),
        vec![0.5, 1.0, 1.0]
    );
    assert_eq!(ap_of("exact_thresholds", "divider"), vec![0.0, 0.5, 1.0]);
    assert_eq!(ap_of("exact_thresholds", "boundary"), vec![0.0, 0.0, 0.5]);
    // Tied at 0.6: sample 0's FP, then the first listed of the two sharing the GT (the TP), then
    // the second; the other orders give 1/3 or 1 at 1.0 m.
    assert_eq!(ap_of("ties", "divider"), vec![0.5, 0.5, 0.5]);
    // Tied at 0.7: sample 0's FP ranks before sample 1's TP, so precision is 1/2 at recall 1.
    assert_eq!(ap_of("ties", "boundary"), vec![0.5, 0.5, 0.5]);
    assert_eq!(
        ap_of("class_without_gt_or_predictions", "ped_crossing"),
        vec![0.0; 3]
    );
    eprintln!(
        "map AP oracle agreement on {} cases; {partial_aps} partial APs; random Chamfer bands {pairs_by_band:?}",
        cases.len()
    );
}
