use momad_dataloader::classes::MapClass;
use momad_trainer::metrics::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;
#[test]
fn speed() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let line = |rng: &mut ChaCha8Rng| { let x = rng.random_range(-15.0..15.0); vec![[x, -30.0], [x + rng.random_range(-2.0..2.0), 0.0], [x, 30.0]] };
    let ms: Vec<MapSample> = (0..600).map(|i| MapSample { token: format!("m{i}"), gt: (0..20).map(|j| MapLine { class: MapClass::ALL[j % 3], points: line(&mut rng) }).collect(), predictions: (0..100).map(|j| MapPrediction { class: MapClass::ALL[j % 3], points: line(&mut rng), score: rng.random() }).collect() }).collect();
    let t = Instant::now();
    let mm = evaluate_map(&ms).unwrap();
    eprintln!("map 600x100 preds x20 gt: {:.2} s (mAP {:?}), threads {}", t.elapsed().as_secs_f64(), mm.mean_ap, rayon::current_num_threads());
}
