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

#[test]
fn stage_one_forward_losses_and_gradients_match_flex() {
    let r = stage_parity(&libtorch(), false);
    eprintln!("{}", r.summary());
    assert!(r.violations().is_empty(), "{:#?}", r.violations());
}

#[test]
fn stage_two_forward_losses_and_gradients_match_flex() {
    let r = stage_parity(&libtorch(), true);
    eprintln!("{}", r.summary());
    assert!(r.violations().is_empty(), "{:#?}", r.violations());
}

#[test]
fn three_training_steps_stay_with_flex() {
    let r = training_parity(&libtorch(), 3);
    eprintln!("{}", r.summary());
    assert!(r.violations().is_empty(), "{:#?}", r.violations());
}
