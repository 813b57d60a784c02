//! Cross-check of the planning collision geometry against shapely: box-pair intersections
//! (touching included) and per-step trajectory collisions with the reference's yaw and ego box,
//! re-stated with numpy in `tests/oracles/shapely_collision.py`.

mod metrics_support;

use metrics_support::{ScratchDir, run_oracle};
use momad_metrics::BevBox;
use momad_metrics::collision::trajectory_collisions;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};

/// A trajectory and the GT boxes of each of its steps.
type TrajectoryCase = (Vec<[f64; 2]>, Vec<Vec<BevBox>>);

fn random_box(rng: &mut ChaCha8Rng, cx: f64, cy: f64, spread: f64) -> BevBox {
    BevBox {
        center: [
            cx + rng.random_range(-spread..spread),
            cy + rng.random_range(-spread..spread),
        ],
        length: rng.random_range(0.3..6.0),
        width: rng.random_range(0.3..3.0),
        yaw: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
    }
}

fn as_json(b: &BevBox) -> Value {
    json!([b.center[0], b.center[1], b.length, b.width, b.yaw])
}

#[test]
fn collision_geometry_matches_shapely() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut pairs: Vec<(BevBox, BevBox)> = (0..400)
        .map(|_| {
            (
                random_box(&mut rng, 0.0, 0.0, 0.5),
                random_box(&mut rng, 0.0, 0.0, 4.0),
            )
        })
        .collect();
    // Axis-aligned boxes sharing an edge or a corner exactly, and just apart.
    let unit = |x: f64, y: f64| BevBox {
        center: [x, y],
        length: 2.0,
        width: 1.0,
        yaw: 0.0,
    };
    pairs.push((unit(0.0, 0.0), unit(2.0, 0.0)));
    pairs.push((unit(0.0, 0.0), unit(2.0, 1.0)));
    pairs.push((unit(0.0, 0.0), unit(2.0, 1.0 + 1.0 / 1024.0)));
    pairs.push((unit(0.0, 0.0), unit(2.0 + 1.0 / 1024.0, 0.0)));

    let trajectories: Vec<TrajectoryCase> = (0..150)
        .map(|i| {
            // Slow trajectories (yaw fixed at π/2) now and then, curved ones otherwise.
            let speed = if i % 10 == 0 {
                0.05
            } else {
                rng.random_range(0.5..4.0)
            };
            let turn = rng.random_range(-0.3..0.3);
            let mut heading = std::f64::consts::FRAC_PI_2 + rng.random_range(-0.2..0.2);
            let mut p = [0.0f64, 0.0];
            let traj: Vec<[f64; 2]> = (0..6)
                .map(|_| {
                    heading += turn;
                    p = [p[0] + speed * heading.cos(), p[1] + speed * heading.sin()];
                    p
                })
                .collect();
            let boxes = traj
                .iter()
                .map(|q| {
                    (0..rng.random_range(0..4))
                        .map(|_| random_box(&mut rng, q[0], q[1], 4.0))
                        .collect()
                })
                .collect();
            (traj, boxes)
        })
        .collect();

    let input = json!({
        "pairs": pairs.iter().map(|(a, b)| json!([as_json(a), as_json(b)])).collect::<Vec<_>>(),
        "trajectories": trajectories.iter().map(|(t, b)| json!({
            "traj": t,
            "boxes": b.iter().map(|step| step.iter().map(as_json).collect::<Vec<_>>()).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    });
    let scratch = ScratchDir::new("metrics-collision-shapely");
    let in_path = scratch.path().join("in.json");
    let out_path = scratch.path().join("out.json");
    std::fs::write(&in_path, input.to_string())
        .unwrap_or_else(|e| panic!("cannot write {}: {e}", in_path.display()));
    run_oracle(
        "shapely_collision.py",
        &[in_path.as_os_str(), out_path.as_os_str()],
    );
    let text = std::fs::read_to_string(&out_path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", out_path.display()));
    let out: Value =
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("bad oracle output: {e}"));

    let expected_pairs: Vec<bool> =
        serde_json::from_value(out["pairs"].clone()).expect("bool list");
    let mut hits = 0;
    for (i, ((a, b), want)) in pairs.iter().zip(&expected_pairs).enumerate() {
        assert_eq!(a.intersects(b), *want, "pair {i}: {a:?} / {b:?}");
        hits += usize::from(*want);
    }
    // Both outcomes occur often enough for the comparison to mean something.
    assert!(
        hits > 50 && hits < pairs.len() - 50,
        "{hits} of {} pairs intersect",
        pairs.len()
    );
    let n = pairs.len();
    assert!(
        expected_pairs[n - 4]
            && expected_pairs[n - 3]
            && !expected_pairs[n - 2]
            && !expected_pairs[n - 1]
    );

    let expected_traj: Vec<Vec<bool>> =
        serde_json::from_value(out["trajectories"].clone()).expect("bool lists");
    let mut collisions = 0;
    for (i, ((traj, boxes), want)) in trajectories.iter().zip(&expected_traj).enumerate() {
        assert_eq!(&trajectory_collisions(traj, boxes), want, "trajectory {i}");
        collisions += want.iter().filter(|c| **c).count();
    }
    assert!(collisions > 20, "only {collisions} colliding steps");
    eprintln!(
        "shapely agreement: {n} box pairs ({hits} intersecting), {} trajectories ({collisions} colliding steps)",
        trajectories.len()
    );
}
