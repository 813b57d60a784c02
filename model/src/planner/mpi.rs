//! The Momentum Planning Interactor (paper §3.2, Eq. 4–5): the long-horizon query mixer
//!
//! ```text
//! Q'_{t−1} = LSTM(σ(S_{t−1}) ∘ MLP(Q_{t−1}))      (Eq. 4)
//! Q̃*_t     = Attention(Q*_t, Q'_{t−1}, Q'_{t−1})  (Eq. 5)
//! ```
//!
//! The LSTM runs over time (its sequence axis holds the stored frames, oldest first) with the K
//! plan modes as batch items; Q' is its output at the newest frame. Empty history frames (the
//! start of a group, or `history_frames = 1`) enter as zeros: their score weight is 0, so the
//! LSTM input is exactly zero there. The `add` variant (paper Table 9) is `Q̃* = Q*_t +
//! Q_{t−1}[k*]` without LSTM or attention. The plan head that consumes `Q̃*` lives in
//! [`crate::motion::MotionPlanningHead`].
//!
//! Dimension legend: B batch, S stored frames, K plan candidates, D embedding.

use burn::nn::attention::{MhaInput, MultiHeadAttention, MultiHeadAttentionConfig};
use burn::nn::{Initializer, Linear, Lstm, LstmConfig};
use burn::prelude::*;
use burn::tensor::activation::sigmoid;

use crate::nn::xavier_linear;
use crate::planner::planner_config::MpiFusion;

/// Configuration of a [`MomentumPlanningInteractor`].
#[derive(Config, Debug)]
pub struct MomentumPlanningInteractorConfig {
    /// Embedding width D (= the plan query width D_q).
    pub embed_dims: usize,
    /// Attention heads.
    pub num_heads: usize,
    /// Fusion variant.
    pub fusion: MpiFusion,
    /// Attention dropout (Burn's global RNG when non-zero).
    #[config(default = 0.0)]
    pub dropout: f64,
}

/// The plan-query history of a batch as the interactor reads it.
#[derive(Debug, Clone)]
pub struct PlanHistory {
    /// Stored plan queries `[B, S, K, D]`, oldest first (zeros for missing frames).
    pub queries: Tensor<4>,
    /// Stored plan logits `[B, S, K]` (any value for missing frames).
    pub scores: Tensor<3>,
    /// `[B, S]`: 1 where the frame exists, 0 for missing frames.
    pub present: Tensor<2>,
}

/// The interactor's modules; `None` fields are unused by the configured fusion.
#[derive(Module, Debug)]
pub struct MomentumPlanningInteractor {
    /// `MLP: R^D → R^D`, the linear transform of Eq. 4 (query mixer).
    pub query_mlp: Option<Linear>,
    /// The LSTM of Eq. 4, D → D (query mixer).
    pub lstm: Option<Lstm>,
    /// The cross-attention of Eq. 5, D wide (query mixer).
    pub attention: Option<MultiHeadAttention>,
}

impl MomentumPlanningInteractorConfig {
    /// Builds the interactor.
    pub fn init(&self, device: &Device) -> MomentumPlanningInteractor {
        let d = self.embed_dims;
        let mixer = self.fusion == MpiFusion::QueryMixer;
        MomentumPlanningInteractor {
            query_mlp: mixer.then(|| xavier_linear(d, d, true, device)),
            lstm: mixer.then(|| LstmConfig::new(d, d, true).init(device)),
            attention: mixer.then(|| {
                MultiHeadAttentionConfig::new(d, self.num_heads)
                    .with_dropout(self.dropout)
                    .with_initializer(Initializer::XavierUniform { gain: 1.0 })
                    .init(device)
            }),
        }
    }
}

impl MomentumPlanningInteractor {
    /// The surrogate queries `Q'_{t−1}` of Eq. 4, or `None` for the `add` fusion.
    ///
    /// # Shapes
    /// - history: see [`PlanHistory`]
    /// - output: `[B, K, D]`
    pub fn surrogate_queries(&self, history: &PlanHistory) -> Option<Tensor<3>> {
        let (Some(mlp), Some(lstm)) = (&self.query_mlp, &self.lstm) else {
            return None;
        };
        let [b, s, k, d] = history.queries.dims();
        let weight = sigmoid(history.scores.clone()) * history.present.clone().reshape([b, s, 1]);
        let x = mlp.forward(history.queries.clone()) * weight.reshape([b, s, k, 1]);
        // time is the sequence axis, the K modes of every slot are batch items
        let x = x.swap_dims(1, 2).reshape([b * k, s, d]);
        let (out, _) = lstm.forward(x, None);
        Some(out.slice([0..b * k, s - 1..s, 0..d]).reshape([b, k, d]))
    }

    /// The enriched query `Q̃*_t`.
    ///
    /// # Shapes
    /// - selected: `Q*_t`, `[B, D]`
    /// - history: see [`PlanHistory`]
    /// - previous_selected: `Q_{t−1}[k*]` of the newest stored frame (zeros without one), `[B, D]`
    /// - output: `[B, D]`
    pub fn forward(
        &self,
        selected: Tensor<2>,
        history: &PlanHistory,
        previous_selected: Tensor<2>,
    ) -> Tensor<2> {
        match (&self.attention, self.surrogate_queries(history)) {
            (Some(attn), Some(surrogate)) => {
                let [b, d] = selected.dims();
                let q = selected.reshape([b, 1, d]);
                attn.forward(MhaInput::new(q, surrogate.clone(), surrogate))
                    .context
                    .reshape([b, d])
            }
            _ => selected + previous_selected,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::host::{from_f32, to_f32};
    use burn::tensor::Distribution;

    fn history(device: &Device, present: [f32; 2]) -> PlanHistory {
        let (b, s, k, d) = (1, 2, 18, 16);
        PlanHistory {
            queries: Tensor::random([b, s, k, d], Distribution::Normal(0.0, 1.0), device),
            scores: Tensor::random([b, s, k], Distribution::Normal(0.0, 1.0), device),
            present: from_f32(present.to_vec(), [b, s], device),
        }
    }

    #[test]
    fn missing_frames_enter_the_lstm_as_zeros_and_time_order_matters() {
        let _rng = crate::rng_lock();
        let device = Device::flex();
        device.seed(1);
        let mpi = MomentumPlanningInteractorConfig::new(16, 4, MpiFusion::QueryMixer).init(&device);
        let h = history(&device, [1.0, 1.0]);
        let sel = Tensor::<2>::random([1, 16], Distribution::Normal(0.0, 1.0), &device);
        let zero = Tensor::<2>::zeros([1, 16], &device);
        let both = to_f32(mpi.forward(sel.clone(), &h, zero.clone()));
        // the oldest frame missing: its stored values do not matter (the LSTM input is zero)
        let mut h_new = h.clone();
        h_new.present = from_f32(vec![0.0, 1.0], [1, 2], &device);
        let newest_only = to_f32(mpi.forward(sel.clone(), &h_new, zero.clone()));
        let k = 18;
        let other_oldest = history(&device, [0.0, 1.0]);
        let mut h_other = h_new.clone();
        h_other.queries = Tensor::cat(
            vec![
                other_oldest.queries.slice([0..1, 0..1, 0..k, 0..16]),
                h.queries.clone().slice([0..1, 1..2, 0..k, 0..16]),
            ],
            1,
        );
        let newest_only_again = to_f32(mpi.forward(sel.clone(), &h_other, zero.clone()));
        for (a, b) in newest_only.iter().zip(&newest_only_again) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
        assert!(
            both.iter()
                .zip(&newest_only)
                .any(|(a, b)| (a - b).abs() > 1e-4)
        );
        // swapping the frames changes the result (the LSTM is over time)
        let swapped = PlanHistory {
            queries: Tensor::cat(
                vec![
                    h.queries.clone().slice([0..1, 1..2, 0..k, 0..16]),
                    h.queries.clone().slice([0..1, 0..1, 0..k, 0..16]),
                ],
                1,
            ),
            scores: Tensor::cat(
                vec![
                    h.scores.clone().slice([0..1, 1..2, 0..k]),
                    h.scores.clone().slice([0..1, 0..1, 0..k]),
                ],
                1,
            ),
            present: h.present.clone(),
        };
        let sw = to_f32(mpi.forward(sel.clone(), &swapped, zero.clone()));
        assert!(both.iter().zip(&sw).any(|(a, b)| (a - b).abs() > 1e-4));
        // no history at all: the output does not depend on the stored values
        let none_a = to_f32(mpi.forward(
            sel.clone(),
            &PlanHistory {
                present: from_f32(vec![0.0, 0.0], [1, 2], &device),
                ..h.clone()
            },
            zero.clone(),
        ));
        let none_b = to_f32(mpi.forward(
            sel.clone(),
            &PlanHistory {
                present: from_f32(vec![0.0, 0.0], [1, 2], &device),
                ..history(&device, [0.0, 0.0])
            },
            zero.clone(),
        ));
        assert_eq!(none_a, none_b);
    }

    #[test]
    fn add_fusion_adds_the_previous_selected_query() {
        let _rng = crate::rng_lock();
        let device = Device::flex();
        let mpi = MomentumPlanningInteractorConfig::new(16, 4, MpiFusion::Add).init(&device);
        assert!(mpi.query_mlp.is_none() && mpi.lstm.is_none() && mpi.attention.is_none());
        let sel = from_f32((0..16).map(|i| i as f32).collect(), [1, 16], &device);
        let prev = from_f32(vec![0.5; 16], [1, 16], &device);
        let out = to_f32(mpi.forward(sel, &history(&device, [1.0, 1.0]), prev));
        assert_eq!(out, (0..16).map(|i| i as f32 + 0.5).collect::<Vec<_>>());
    }
}
