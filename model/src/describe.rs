//! Human-readable model summary (for `momad model info`): the module tree with trainable
//! parameter counts per module, and the total. The stage-2 model is described (perception and
//! the motion–planning head with MomAD's TTM/MPI modules).

use std::fmt::Write;

use burn::module::{Module, ModuleVisitor, Param};
use burn::prelude::*;

use crate::config::ModelConfig;
use crate::momad_model::MomadModelConfig;
use crate::perception::PerceptionConfig;
use crate::planner::PlannerConfig;

/// Deepest module level printed by [`describe`].
pub const DESCRIBE_DEPTH: usize = 4;

struct Node {
    name: String,
    depth: usize,
    params: usize,
    buffers: usize,
}

struct TreeVisitor {
    nodes: Vec<Node>,
    stack: Vec<usize>,
    total: usize,
    buffers: usize,
}

impl ModuleVisitor for TreeVisitor {
    fn enter_module(&mut self, name: &str, container_type: &str) {
        let depth = self.stack.len();
        let name = if container_type.ends_with("Vec") {
            format!("[{name}]")
        } else {
            name.to_string()
        };
        self.nodes.push(Node {
            name,
            depth,
            params: 0,
            buffers: 0,
        });
        self.stack.push(self.nodes.len() - 1);
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.stack.pop();
    }

    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let n = param.lazy_shape().num_elements();
        let trainable = param.is_require_grad();
        for &i in &self.stack {
            if trainable {
                self.nodes[i].params += n;
            } else {
                self.nodes[i].buffers += n;
            }
        }
        if trainable {
            self.total += n;
        } else {
            self.buffers += n;
        }
    }
}

/// Trainable parameters of a module (BatchNorm running statistics excluded). Parameters only
/// count as trainable on an autodiff device.
pub fn count_trainable<M: Module>(module: &M) -> usize {
    let mut v = TreeVisitor {
        nodes: Vec::new(),
        stack: Vec::new(),
        total: 0,
        buffers: 0,
    };
    module.visit(&mut v);
    v.total
}

/// The module tree of the stage-2 model of a model section, with the planner preset that
/// matches it ([`PlannerConfig::for_model`]); see [`describe_model`].
pub fn describe(config: &ModelConfig) -> String {
    describe_model(config, Some(&PlannerConfig::for_model(config)))
}

/// The module tree of the model a config builds (on the CPU backend with autodiff, default
/// anchors; `planner: None` is the stage-1 model), with trainable parameter counts, down to
/// [`DESCRIBE_DEPTH`] levels, and the totals.
pub fn describe_model(config: &ModelConfig, planner: Option<&PlannerConfig>) -> String {
    let device = Device::flex().autodiff();
    let perception = match PerceptionConfig::new(config.clone(), None) {
        Ok(p) => p,
        Err(e) => unreachable!("default anchors always fit their config: {e}"),
    };
    let model = MomadModelConfig {
        perception,
        planner: planner.cloned(),
    }
    .init(&device);
    let mut v = TreeVisitor {
        nodes: Vec::new(),
        stack: Vec::new(),
        total: 0,
        buffers: 0,
    };
    model.visit(&mut v);
    let mut out = String::new();
    let _ = writeln!(out, "{:<58} {:>12}", "module", "parameters");
    for node in v
        .nodes
        .iter()
        .filter(|n| n.depth < DESCRIBE_DEPTH && n.params + n.buffers > 0)
    {
        let label = format!("{}{}", "  ".repeat(node.depth), node.name);
        let _ = writeln!(out, "{label:<58} {:>12}", group_digits(node.params));
    }
    let _ = writeln!(
        out,
        "{:<58} {:>12}",
        "total trainable",
        group_digits(v.total)
    );
    if v.buffers > 0 {
        let _ = writeln!(
            out,
            "{:<58} {:>12}",
            "non-trainable buffers (BatchNorm statistics)",
            group_digits(v.buffers)
        );
    }
    out
}

fn group_digits(n: usize) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;

    #[test]
    fn tree_counts_add_up() {
        let _rng = crate::rng_lock();
        let cfg = ModelConfig::preset(Preset::Tiny);
        let text = describe(&cfg);
        assert!(text.contains("backbone"), "{text}");
        assert!(text.contains("det") && text.contains("map"));
        let device = Device::flex().autodiff();
        let model = MomadModelConfig {
            perception: PerceptionConfig::new(cfg, None).unwrap(),
            planner: Some(PlannerConfig::default()),
        }
        .init(&device);
        let total = count_trainable(&model);
        assert!(total > 100_000, "{total}");
        assert!(
            !text.contains("non-trainable"),
            "GroupNorm has no buffers: {text}"
        );
        assert!(text.contains(&format!("{:>12}", group_digits(total))));
        let backbone = count_trainable(&model.perception.backbone);
        let neck = count_trainable(&model.perception.neck);
        let det = count_trainable(&model.perception.det);
        let map = count_trainable(&model.perception.map);
        let head = model.motion_planning.as_ref().unwrap();
        let planning = count_trainable(head);
        let depth = count_trainable(model.perception.depth.as_ref().unwrap());
        assert_eq!(depth, 3 * (64 + 1), "three 1×1 convs 64 → 1");
        assert_eq!(total, backbone + neck + det + map + depth + planning);
        // MomAD's modules are registered and counted
        let mpi = count_trainable(head.interactor.as_ref().unwrap());
        let refined = count_trainable(head.refined_plan_head.as_ref().unwrap());
        assert!(mpi > 0 && refined > 0);
        for name in [
            "motion_planning",
            "interactor",
            "lstm",
            "query_mlp",
            "refined_plan_head",
        ] {
            assert!(text.contains(name), "{name} missing from: {text}");
        }
        let stage_one = describe_model(&ModelConfig::preset(Preset::Tiny), None);
        assert!(!stage_one.contains("motion_planning"));
        assert_eq!(group_digits(1234567), "1,234,567");
        // BatchNorm statistics are reported as buffers, not parameters
        let mut bn = ModelConfig::preset(Preset::Tiny);
        bn.norm = crate::config::NormKind::BatchNorm;
        let text = describe(&bn);
        assert!(text.contains("non-trainable buffers"), "{text}");
        assert!(
            text.contains(&format!("{:>12}", group_digits(total))),
            "BatchNorm has as many weights as GroupNorm"
        );
    }
}
