use momad_dataloader::classes::{DetClass, MapClass};
use momad_trainer::metrics::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;
#[test]
fn speed() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    // Detection: 6019 samples, 40 GT, 300 preds.
    let samples: Vec<DetectionSample> = (0..6019)
        .map(|i| {
            let gt: Vec<DetectionGtBox> = (0..40)
                .map(|_| DetectionGtBox {
                    class: DetClass::ALL[rng.random_range(0..10)],
                    translation: [
                        rng.random_range(-50.0..50.0),
                        rng.random_range(-50.0..50.0),
                        1.0,
                    ],
                    size_wlh: [2.0, 4.0, 1.5],
                    rotation_wxyz: [1.0, 0.0, 0.0, 0.0],
                    velocity_xy: Some([0.0, 0.0]),
                    attribute: None,
                    num_pts: 5,
                })
                .collect();
            let predictions = (0..300)
                .map(|j| {
                    let g = &gt[j % 40];
                    DetectionPrediction {
                        class: g.class,
                        translation: [
                            g.translation[0] + rng.random_range(-3.0..3.0),
                            g.translation[1] + rng.random_range(-3.0..3.0),
                            1.0,
                        ],
                        size_wlh: [2.0, 4.0, 1.5],
                        rotation_wxyz: [1.0, 0.0, 0.0, 0.0],
                        velocity_xy: [0.0, 0.0],
                        score: rng.random(),
                        attribute: String::new(),
                    }
                })
                .collect();
            DetectionSample {
                token: format!("t{i}"),
                ego_translation: [0.0; 3],
                gt,
                bicycle_racks: vec![],
                predictions,
            }
        })
        .collect();
    let t = Instant::now();
    let m = evaluate_detection(&samples, &DetectionConfig::default()).unwrap();
    eprintln!(
        "detection 6019x300 preds: {:.2} s (mAP {:.3})",
        t.elapsed().as_secs_f64(),
        m.mean_ap
    );
    // Map: 600 samples, 100 preds, 20 GT.
    let line = |rng: &mut ChaCha8Rng| {
        let x = rng.random_range(-15.0..15.0);
        vec![
            [x, -30.0],
            [x + rng.random_range(-2.0..2.0), 0.0],
            [x, 30.0],
        ]
    };
    let ms: Vec<MapSample> = (0..600)
        .map(|i| MapSample {
            token: format!("m{i}"),
            gt: (0..20)
                .map(|j| MapLine {
                    class: MapClass::ALL[j % 3],
                    points: line(&mut rng),
                })
                .collect(),
            predictions: (0..100)
                .map(|j| MapPrediction {
                    class: MapClass::ALL[j % 3],
                    points: line(&mut rng),
                    score: rng.random(),
                })
                .collect(),
        })
        .collect();
    let t = Instant::now();
    let mm = evaluate_map(&ms).unwrap();
    eprintln!(
        "map 600x100 preds x20 gt: {:.2} s (mAP {:.3}), threads {}",
        t.elapsed().as_secs_f64(),
        mm.mean_ap,
        rayon::current_num_threads()
    );
}
