//! Eager parameter initialisation. Burn initialises parameters lazily, on first access, from the
//! device's global RNG; touching every parameter right after construction, in module order, makes
//! `device.seed(s)` + `init` give bit-identical weights regardless of what the caller does with
//! the RNG afterwards.

use burn::module::{Module, ModuleVisitor, Param};
use burn::prelude::*;

struct Touch;

impl ModuleVisitor for Touch {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let _ = param.val();
    }
}

/// Initialises every lazily initialised parameter of `module`, in visit order.
pub fn initialize_eagerly<M: Module>(module: &M) {
    module.visit(&mut Touch);
}
