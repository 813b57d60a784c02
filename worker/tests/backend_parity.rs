//! Backend parity of LibTorch on the CPU against flex (`momad_model::parity`): forward outputs,
//! every loss term and every gradient of the tiny stage-1 and stage-2 models, and three AdamW
//! steps, within the tolerances justified there.
//!
//! `scripts/install-libtorch.sh && source target/libtorch/env.sh &&
//! cargo test --release -p momad-worker --features tch --test backend_parity`
#![cfg(feature = "tch")]

use burn::prelude::*;
use momad_model::parity::{stage_parity, training_parity};

#[allow(deprecated)]
fn libtorch() -> Device {
    Device::libtorch()
}

/// The comparisons seed flex's process-wide RNG (weights, synthetic inputs): run them one at a
/// time, so each sees the same draws whatever the test harness's thread count.
fn rng_lock() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

#[test]
fn stage_one_forward_losses_and_gradients_match_flex() {
    let _rng = rng_lock();
    let r = stage_parity(&libtorch(), false);
    eprintln!("{}", r.summary());
    assert!(r.violations().is_empty(), "{:#?}", r.violations());
}

#[test]
fn stage_two_forward_losses_and_gradients_match_flex() {
    let _rng = rng_lock();
    let r = stage_parity(&libtorch(), true);
    eprintln!("{}", r.summary());
    assert!(r.violations().is_empty(), "{:#?}", r.violations());
}

#[test]
fn three_training_steps_stay_with_flex() {
    let _rng = rng_lock();
    let r = training_parity(&libtorch(), 3);
    eprintln!("{}", r.summary());
    assert!(r.violations().is_empty(), "{:#?}", r.violations());
}
