//! The state of the set conv's grouped chain as one autodiff operation (`model::recompute`,
//! `model::windowed_chain`): its inputs, its layers' parameters and, when it runs in windows,
//! what its forward found.

use std::sync::Arc;

use burn::backend::flex::FlexTensor;

use crate::kernels::training::PairIndex;
use crate::kernels::{BnFrame, RowWeights};

/// One batch norm of the chain, with the product in front of it (none for the first, whose
/// input is the gather − centre).
#[derive(Clone, Debug)]
pub(super) struct LayerParams {
    /// `[c_in, c]`, row-major.
    pub w: Option<Vec<f32>>,
    pub c_in: usize,
    pub c: usize,
    pub gamma: Vec<f32>,
    pub beta: Vec<f32>,
    pub eps: f64,
    /// ReLU after the batch norm.
    pub relu: bool,
}

impl LayerParams {
    /// Values in the packed parameter vector: `w` (if any), then γ, then β.
    pub fn packed_len(&self) -> usize {
        self.w.as_ref().map_or(0, Vec::len) + 2 * self.c
    }
}

/// What the backward needs: the chain's two inputs and its parameters.
#[derive(Clone, Debug)]
pub(super) struct ChainState {
    pub per_point: FlexTensor,
    pub centre: FlexTensor,
    pub pairs: Arc<PairIndex>,
    pub weights: Arc<[f32]>,
    pub total: usize,
    pub layers: Vec<LayerParams>,
    /// ReLU after the max over slots.
    pub max_relu: bool,
    /// Set when the chain runs in windows of pairs: what its forward found.
    pub windowed: Option<WindowedForward>,
}

impl ChainState {
    /// Every pair's multiplicity, of the whole batch.
    pub fn rows(&self) -> RowWeights<'_> {
        RowWeights {
            weights: &self.weights,
            total: self.total,
        }
    }

    /// Where each layer's parameters start in the packed parameter vector.
    pub fn packed_offsets(&self) -> Vec<usize> {
        self.layers
            .iter()
            .scan(0, |at, l| {
                let here = *at;
                *at += l.packed_len();
                Some(here)
            })
            .collect()
    }

    /// Values in the packed parameter vector.
    pub fn packed_len(&self) -> usize {
        self.layers.iter().map(LayerParams::packed_len).sum()
    }
}

/// The chain's gradients: of its two inputs (when wanted) and of the packed parameters.
pub(super) struct ChainGrads {
    pub per_point: Option<Vec<f32>>,
    pub centre: Option<Vec<f32>>,
    pub params: Vec<f32>,
}

/// What the forward leaves for the backward: the batch norms' frames and the max over slots
/// (before its ReLU), both small.
#[derive(Clone, Debug)]
pub(super) struct WindowedForward {
    pub window: usize,
    pub frames: Vec<BnFrame>,
    pub max: Vec<f32>,
}
