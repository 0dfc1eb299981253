//! Frame pairs in recording order through a trained network, CMFlow(T)'s state carried by
//! [`HiddenCarry`] (the rule training's validation uses too).

use burn::prelude::*;
use cmflow_supervision::Compat;

use super::{Prediction, infer};
use crate::error::NnError;
use crate::model::{HiddenCarry, ModelConfig, Network, PairPlace};

/// Runs a trained network over frame pairs in recording order at batch 1 (full clouds), with
/// CMFlow(T)'s hidden state carried from pair to pair and restarted by a [`HiddenSchedule`](crate::model::HiddenSchedule).
/// For CMFlow and RaFlow every pair is independent.
pub struct SequenceRunner<'a> {
    net: &'a Network,
    cfg: &'a ModelConfig,
    device: Device,
    carry: HiddenCarry,
}

impl<'a> SequenceRunner<'a> {
    /// `clip_len` and `compat` come from the run's training config
    /// ([`crate::train::TrainConfig`]), so the state spans what training saw.
    pub fn new(net: &'a Network, cfg: &'a ModelConfig, clip_len: usize, compat: Compat, device: &Device) -> Self {
        Self {
            net,
            cfg,
            device: device.clone(),
            carry: HiddenCarry::new(cfg.kind, clip_len, compat),
        }
    }

    /// The prediction for the next pair of the sequence.
    pub fn next_pair(
        &mut self,
        place: &PairPlace,
        pc1: &[[f32; 5]],
        pc2: &[[f32; 5]],
        dt: f32,
    ) -> Result<Prediction, NnError> {
        let hidden = self.carry.take_for(place);
        let p = infer(self.net, self.cfg, pc1, pc2, dt, hidden, &self.device)?;
        self.carry.keep(p.hidden.clone());
        Ok(p)
    }
}
