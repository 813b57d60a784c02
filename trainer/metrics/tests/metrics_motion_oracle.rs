//! Motion minADE / minFDE / MR / EPA against `tests/oracles/motion_metrics_oracle.py`, a numpy
//! re-statement of SparseDrive's UniAD-style motion evaluator (spec §7.3 "Motion") on the devkit
//! pieces it calls. Random agents with 6-mode forecasts whose best mode differs per metric, plus
//! edge cases: the best-ADE mode is neither the best-FDE nor the best-max mode, no GT of a class,
//! no predictions, no match, tied scores, and a distance, error, score or range exactly at its
//! threshold. Every class's counts and metrics must agree.

mod metrics_support;

use metrics_support::{gauss, oracle_json};
use momad_dataloader::classes::DetClass;
use momad_metrics::motion::{MotionClass, MotionClassMetrics};
use momad_metrics::{MotionConfig, MotionGt, MotionPrediction, MotionSample, evaluate_motion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};

/// Both sides compute in f64 (numpy float64); the errors are means of cumulative means over
/// interpolated curves, equal up to ~1e-15 relative once the matching decisions agree, and one
/// differing decision moves a metric by far more than 1e-9. The threshold cases are built from
/// exactly representable distances.
const TOLERANCE: f64 = 1e-9;
const STEPS: usize = 12;
const MODES: usize = 6;

struct Case {
    name: &'static str,
    samples: Vec<MotionSample>,
}

/// A smooth 12-step path from `start`.
fn random_path(rng: &mut ChaCha8Rng, start: [f64; 2], max_speed: f64) -> Vec<[f64; 2]> {
    let speed = rng.random_range(0.0..max_speed);
    let turn = rng.random_range(-0.15..0.15);
    let mut heading = rng.random_range(-3.2..3.2f64);
    let mut p = start;
    (0..STEPS)
        .map(|_| {
            heading += turn;
            p = [p[0] + speed * heading.cos(), p[1] + speed * heading.sin()];
            p
        })
        .collect()
}

/// Six modes around `path`: each drifts by `a + b·t` laterally and by a speed error, with
/// independent signs and sizes, so the mode with the best mean error is often not the one with
/// the best final or worst-step error.
fn random_modes(rng: &mut ChaCha8Rng, path: &[[f64; 2]]) -> Vec<Vec<[f64; 2]>> {
    (0..MODES)
        .map(|_| {
            let (a, b) = (rng.random_range(-2.0..2.0), rng.random_range(-0.4..0.4));
            let (sa, sb) = (rng.random_range(-1.0..1.0), rng.random_range(-0.3..0.3));
            path.iter()
                .enumerate()
                .map(|(t, p)| {
                    let t = t as f64;
                    [
                        p[0] + a + b * t + 0.05 * gauss(rng),
                        p[1] + sa + sb * t + 0.05 * gauss(rng),
                    ]
                })
                .collect()
        })
        .collect()
}

fn random_sample(
    rng: &mut ChaCha8Rng,
    index: usize,
    score: &mut dyn FnMut(&mut ChaCha8Rng) -> f64,
) -> MotionSample {
    let ego = [
        rng.random_range(-500.0..500.0),
        rng.random_range(-500.0..500.0),
        0.0,
    ];
    let mut gt = Vec::new();
    let mut predictions = Vec::new();
    for _ in 0..rng.random_range(0..9) {
        let class = DetClass::ALL[rng.random_range(0..DetClass::COUNT)];
        let (r, a) = (rng.random_range(0.0..58.0), rng.random_range(-3.2..3.2f64));
        let centre = [ego[0] + r * a.cos(), ego[1] + r * a.sin(), 1.0];
        let max_speed = if class == DetClass::Pedestrian {
            1.0
        } else {
            6.0
        };
        let path = random_path(rng, [centre[0], centre[1]], max_speed);
        let valid = match rng.random::<f64>() {
            v if v < 0.05 => 0,
            v if v < 0.3 => rng.random_range(1..STEPS),
            _ => STEPS,
        };
        gt.push(MotionGt {
            class,
            translation: centre,
            num_pts: if rng.random::<f64>() < 0.08 {
                0
            } else {
                rng.random_range(1..200)
            },
            future: path[..valid].to_vec(),
        });
        for _ in 0..[0, 1, 1, 1, 2][rng.random_range(0..5)] {
            // Same class mostly; a sibling of the same motion class or a wrong one now and then.
            let label = match rng.random::<f64>() {
                v if v < 0.8 => class,
                v if v < 0.9 => DetClass::Bicycle,
                _ => DetClass::ALL[rng.random_range(0..DetClass::COUNT)],
            };
            let sigma = rng.random_range(0.1..1.5);
            predictions.push(MotionPrediction {
                class: label,
                translation: [
                    centre[0] + sigma * gauss(rng),
                    centre[1] + sigma * gauss(rng),
                    1.0,
                ],
                score: score(rng),
                modes: random_modes(rng, &path),
            });
        }
    }
    for _ in 0..rng.random_range(0..3) {
        let (r, a) = (rng.random_range(0.0..55.0), rng.random_range(-3.2..3.2f64));
        let start = [ego[0] + r * a.cos(), ego[1] + r * a.sin()];
        let path = random_path(rng, start, 5.0);
        predictions.push(MotionPrediction {
            class: [DetClass::Car, DetClass::Pedestrian, DetClass::Truck][rng.random_range(0..3)],
            translation: [start[0], start[1], 1.0],
            score: score(rng),
            modes: random_modes(rng, &path),
        });
    }
    MotionSample {
        token: format!("s{index}"),
        ego_translation: ego,
        gt,
        predictions,
    }
}

/// A GT moving 1 m per step along y from `(x, 0)`, with `valid` future steps.
fn walker(class: DetClass, x: f64, valid: usize) -> MotionGt {
    MotionGt {
        class,
        translation: [x, 0.0, 0.0],
        num_pts: 10,
        future: straight(x, 0.0)[..valid].to_vec(),
    }
}

/// `[x + dx, t + 1]` for t = 0..12.
fn straight(x: f64, dx: f64) -> Vec<[f64; 2]> {
    (0..STEPS).map(|t| [x + dx, (t + 1) as f64]).collect()
}

fn forecast(
    class: DetClass,
    at: [f64; 2],
    score: f64,
    modes: Vec<Vec<[f64; 2]>>,
) -> MotionPrediction {
    MotionPrediction {
        class,
        translation: [at[0], at[1], 0.0],
        score,
        modes,
    }
}

fn sample(token: &str, gt: Vec<MotionGt>, predictions: Vec<MotionPrediction>) -> MotionSample {
    MotionSample {
        token: token.into(),
        ego_translation: [0.0; 3],
        gt,
        predictions,
    }
}

/// Three modes of a GT walking along `x = x0`, each best for one metric only:
/// - "steady": 1.5 m off at every step (ADE 1.5, FDE 1.5, max 1.5: the best max, no miss);
/// - "late": exact but 3 m off at the last step (ADE 0.25: the best ADE; FDE 3, max 3);
/// - "early": 2.5 m off but exact at the last step (ADE 27.5/12; FDE 0: the best FDE; max 2.5).
/// min over modes per metric gives (0.25, 0, no miss, EPA hit); the errors of the best-ADE mode
/// would give (0.25, 3, miss, no EPA hit).
fn split_modes(x0: f64) -> [Vec<[f64; 2]>; 3] {
    let steady = straight(x0, 1.5);
    let mut late = straight(x0, 0.0);
    late[STEPS - 1][0] += 3.0;
    let mut early = straight(x0, 2.5);
    early[STEPS - 1][0] = x0;
    [steady, late, early]
}

fn best_mode_case() -> Vec<MotionSample> {
    let [steady, late, early] = split_modes(10.0);
    let [p_steady, p_late, p_early] = split_modes(-10.0);
    vec![sample(
        "split",
        vec![
            walker(DetClass::Truck, 10.0, STEPS),
            walker(DetClass::Pedestrian, -10.0, STEPS),
        ],
        vec![
            forecast(DetClass::Truck, [10.5, 0.0], 0.9, vec![steady, late, early]),
            // Another mode order, so no position in the mode list is special.
            forecast(
                DetClass::Pedestrian,
                [-10.5, 0.0],
                0.8,
                vec![p_early, p_late, p_steady],
            ),
        ],
    )]
}

/// 120 random samples with uniform scores, then 40 whose scores tie often, drawn in that order
/// from one seeded stream.
fn random_cases() -> [Case; 2] {
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let random = (0..120)
        .map(|i| random_sample(&mut rng, i, &mut |r| r.random_range(0.0..1.0)))
        .collect();
    let tied = (0..40)
        .map(|i| {
            random_sample(&mut rng, i, &mut |r| {
                [0.1, 0.2, 0.4, 0.6, 0.8][r.random_range(0..5)]
            })
        })
        .collect();
    [
        Case {
            name: "random",
            samples: random,
        },
        Case {
            name: "random_tied_scores",
            samples: tied,
        },
    ]
}

/// A single mode exactly on the path of `walker(_, x, STEPS)`.
fn exact(x: f64) -> Vec<Vec<[f64; 2]>> {
    vec![straight(x, 0.0)]
}

/// Matching and error thresholds: tied scores, a centre exactly at the match distance, and
/// errors exactly at the miss and EPA thresholds.
fn matching_threshold_cases() -> Vec<Case> {
    let car = DetClass::Car;
    vec![
        Case {
            // Equal scores near one GT: the devkit takes the later index first, so the far,
            // 2 m-off prediction is the match and the exact one the FP; in EPA's pass the far one
            // misses (FDE not < 2 m) and leaves the GT to the exact one.
            name: "tie_later_index_first",
            samples: vec![sample(
                "a",
                vec![walker(car, 10.0, STEPS)],
                vec![
                    forecast(car, [10.2, 0.0], 0.5, exact(10.0)),
                    forecast(car, [11.5, 0.0], 0.5, vec![straight(10.0, 2.0)]),
                ],
            )],
        },
        Case {
            // Centre exactly 2 m away: no match (strict), so one FP and no TP.
            name: "centre_at_match_distance",
            samples: vec![sample(
                "a",
                vec![walker(car, 10.0, STEPS)],
                vec![forecast(car, [12.0, 0.0], 0.9, exact(10.0))],
            )],
        },
        Case {
            // Every step exactly 2 m off: not a miss (strict >), no EPA hit (strict <).
            name: "errors_at_thresholds",
            samples: vec![sample(
                "a",
                vec![walker(car, 10.0, STEPS)],
                vec![forecast(
                    car,
                    [10.0, 0.0],
                    0.9,
                    vec![straight(10.0, 2.0), straight(10.0, -2.0)],
                )],
            )],
        },
    ]
}

/// Score exactly 0.2 is kept, just below is dropped; a car-class bicycle at 45 m is in (50 m
/// range), a car exactly at 50 m and a pedestrian at 40 m are out, and so is a GT without points.
fn filters_at_thresholds_case() -> Case {
    let car = DetClass::Car;
    let ped = DetClass::Pedestrian;
    Case {
        name: "filters_at_thresholds",
        samples: vec![MotionSample {
            token: "a".into(),
            ego_translation: [100.5, -20.25, 0.0],
            gt: vec![
                MotionGt {
                    translation: [145.5, -20.25, 0.0],
                    ..walker(DetClass::Bicycle, 145.5, STEPS)
                },
                MotionGt {
                    translation: [150.5, -20.25, 0.0],
                    ..walker(car, 150.5, STEPS)
                },
                MotionGt {
                    translation: [100.5, 19.75, 0.0],
                    ..walker(ped, 100.5, STEPS)
                },
                MotionGt {
                    translation: [110.5, -20.25, 0.0],
                    num_pts: 0,
                    ..walker(car, 110.5, STEPS)
                },
                MotionGt {
                    translation: [120.5, -20.25, 0.0],
                    ..walker(car, 120.5, STEPS)
                },
            ],
            predictions: vec![
                forecast(car, [145.5, -20.25], 0.2, exact(145.5)),
                forecast(car, [150.5, -20.25], 0.9, exact(150.5)),
                forecast(ped, [100.5, 19.75], 0.9, exact(100.5)),
                forecast(car, [110.5, -20.25], 0.9, exact(110.5)),
                forecast(car, [120.5, -20.25], 0.2 - 1e-12, exact(120.5)),
            ],
        }],
    }
}

/// Short or missing futures, a class without GT, no predictions, and no match.
fn degenerate_cases() -> Vec<Case> {
    let car = DetClass::Car;
    let ped = DetClass::Pedestrian;
    vec![
        Case {
            // Matched GTs with no future (errors 0, no EPA hit) and with 5 valid steps.
            name: "short_futures",
            samples: vec![sample(
                "a",
                vec![walker(car, 10.0, 0), walker(car, 20.0, 5)],
                vec![
                    forecast(car, [10.0, 0.0], 0.9, exact(10.0)),
                    forecast(
                        car,
                        [20.0, 0.0],
                        0.8,
                        vec![straight(20.0, 0.5), straight(20.0, 3.0)],
                    ),
                ],
            )],
        },
        Case {
            name: "no_pedestrian_gt",
            samples: vec![sample(
                "a",
                vec![walker(car, 10.0, STEPS)],
                vec![
                    forecast(car, [10.0, 0.0], 0.9, exact(10.0)),
                    forecast(ped, [5.0, 0.0], 0.9, exact(5.0)),
                ],
            )],
        },
        Case {
            name: "no_predictions",
            samples: vec![sample(
                "a",
                vec![walker(car, 10.0, STEPS), walker(ped, 5.0, STEPS)],
                vec![],
            )],
        },
        Case {
            name: "no_match",
            samples: vec![sample(
                "a",
                vec![walker(car, 10.0, STEPS)],
                vec![forecast(car, [20.0, 0.0], 0.9, exact(20.0))],
            )],
        },
    ]
}

/// Every case, in the order the oracle reports them: the random ones, then the edge cases.
fn cases() -> Vec<Case> {
    let mut cases = Vec::from(random_cases());
    cases.push(Case {
        name: "best_mode_differs",
        samples: best_mode_case(),
    });
    cases.extend(matching_threshold_cases());
    cases.push(filters_at_thresholds_case());
    cases.extend(degenerate_cases());
    cases
}

fn assert_close(what: &str, got: f64, want: f64) {
    assert!(
        (got - want).abs() <= TOLERANCE * want.abs().max(1.0),
        "{what}: momad {got} vs oracle {want}"
    );
}

fn class_of<'a>(out: &'a Value, case: &str, class: &str) -> &'a Value {
    let c = out["cases"]
        .as_array()
        .expect("cases")
        .iter()
        .find(|c| c["name"] == case)
        .expect("case");
    &c["classes"][class]
}

/// Every case's per-class counts and metrics agree between `evaluate_motion` and the oracle.
fn check_agreement(cases: &[Case], out: &Value) {
    for (case, want) in cases.iter().zip(out["cases"].as_array().expect("cases")) {
        let name = case.name;
        assert_eq!(want["name"], name, "oracle case order");
        let got = evaluate_motion(&case.samples, &MotionConfig::default())
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        for class in MotionClass::ALL {
            let g: &MotionClassMetrics = got.class(class).expect("class");
            let w = &want["classes"][class.name()];
            let ctx = format!("{name}/{}", class.name());
            for (what, n) in [
                ("num_gt", g.num_gt),
                ("num_pred", g.num_pred),
                ("num_tp", g.num_tp),
            ] {
                assert_eq!(n as u64, w[what].as_u64().expect("count"), "{ctx}: {what}");
            }
            for (what, v) in [
                ("min_ade", g.min_ade),
                ("min_fde", g.min_fde),
                ("miss_rate", g.miss_rate),
                ("epa", g.epa),
            ] {
                assert_close(
                    &format!("{ctx}: {what}"),
                    v,
                    w[what].as_f64().expect("metric"),
                );
            }
        }
    }
}

/// What the random case's matches show: how many there are, in how many the best FDE mode and
/// the best max mode differ from the best ADE mode, and how many miss.
struct RandomMatches {
    matches: usize,
    fde_differs: usize,
    max_differs: usize,
    misses: usize,
}

/// The random cases must tell "min over modes per metric" from "errors of the best-ADE mode":
/// many of their matches have another best mode for FDE and for the worst step, and recall is
/// above the 0.1 the TP reduction starts at.
fn check_random_discriminates(out: &Value) -> RandomMatches {
    let random = &out["cases"][0];
    let matches = random["matches"].as_array().expect("matches");
    let differs = |key: &str| {
        matches
            .iter()
            .filter(|m| !m[key].is_null() && m[key] != m["best_ade_mode"])
            .count()
    };
    let (fde_differs, max_differs) = (differs("best_fde_mode"), differs("best_max_mode"));
    let misses = matches.iter().filter(|m| m["miss"] == 1.0).count();
    assert!(
        fde_differs >= matches.len() / 5 && max_differs >= matches.len() / 8,
        "{} matches: best FDE mode ≠ best ADE mode in {fde_differs}, best max mode in {max_differs}",
        matches.len()
    );
    assert!(
        misses > 20 && misses + 20 < matches.len(),
        "{misses} misses of {}",
        matches.len()
    );
    for class in ["car", "pedestrian"] {
        let c = class_of(out, "random", class);
        let recall = c["num_tp"].as_f64().expect("tp") / c["num_gt"].as_f64().expect("gt");
        assert!(recall > 0.3, "{class}: recall {recall}");
    }
    RandomMatches {
        matches: matches.len(),
        fde_differs,
        max_differs,
        misses,
    }
}

/// The edge cases' values, so that the oracle's own reading is pinned too.
fn check_edge_case_values(out: &Value) {
    let metrics = |case: &str, class: &str| -> [f64; 4] {
        let c = class_of(out, case, class);
        ["min_ade", "min_fde", "miss_rate", "epa"].map(|k| c[k].as_f64().expect("metric"))
    };
    for class in ["car", "pedestrian"] {
        assert_eq!(
            metrics("best_mode_differs", class),
            [0.25, 0.0, 0.0, 1.0],
            "{class}"
        );
    }
    assert_eq!(
        metrics("tie_later_index_first", "car"),
        [2.0, 2.0, 0.0, 0.5]
    );
    assert_eq!(
        metrics("centre_at_match_distance", "car"),
        [1.0, 1.0, 1.0, -0.5]
    );
    assert_eq!(metrics("errors_at_thresholds", "car"), [2.0, 2.0, 0.0, 0.0]);
    let filters = class_of(out, "filters_at_thresholds", "car");
    assert_eq!(
        (filters["num_gt"].as_u64(), filters["num_pred"].as_u64()),
        (Some(2), Some(2))
    );
    assert_eq!(
        class_of(out, "filters_at_thresholds", "pedestrian")["num_gt"].as_u64(),
        Some(0)
    );
    // Two matches (scores 0.9, 0.8): errors (0, 0, 0), then (0.5, 0.5, 0) over 5 steps; the EPA
    // hit is the second only.
    assert_eq!(metrics("short_futures", "car")[3], 0.5);
    assert_eq!(
        metrics("no_pedestrian_gt", "pedestrian"),
        [1.0, 1.0, 1.0, 0.0]
    );
    assert_eq!(metrics("no_predictions", "car"), [1.0, 1.0, 1.0, 0.0]);
    assert_eq!(metrics("no_match", "car"), [1.0, 1.0, 1.0, -0.5]);
}

#[test]
fn motion_metrics_match_the_reference_definition() {
    let cases = cases();
    let input = json!({
        "cases": cases.iter().map(|c| json!({"name": c.name, "samples": c.samples})).collect::<Vec<_>>(),
    });
    let out: Value = oracle_json("motion_metrics_oracle.py", "metrics-motion-oracle", &input);

    check_agreement(&cases, &out);
    let RandomMatches {
        matches,
        fde_differs,
        max_differs,
        misses,
    } = check_random_discriminates(&out);
    check_edge_case_values(&out);
    eprintln!(
        "motion oracle agreement on {} cases; random: {matches} matches, best FDE mode ≠ best ADE mode in {fde_differs}, best max mode in {max_differs}, {misses} misses",
        cases.len()
    );
}
