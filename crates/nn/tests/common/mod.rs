//! Shared by the integration tests: the tiny simulated store (`cmflow_testkit`), and a trained
//! run's weights read back for bit-for-bit comparisons.

use std::path::Path;

use burn::module::{Module, ModuleVisitor, Param};
use burn::prelude::*;
use cmflow_nn::model::Network;
use cmflow_nn::train::{TrainConfig, checkpoint};

pub use cmflow_testkit::tiny_store as make_store;

/// Every float tensor of a module (parameters and batch-norm statistics), in visiting order.
struct Collect(Vec<Vec<f32>>);

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0.push(param.val().into_data().try_to_vec::<f32>().unwrap());
    }
}

/// The float tensors of the checkpoint `file` of a run trained with `cfg`.
#[allow(dead_code)] // not every test binary that shares this module compares weights
pub fn weights(cfg: &TrainConfig, file: &Path) -> Vec<Vec<f32>> {
    let mut net: Network = cfg.model_config().init(cfg.seed + 1, &Device::flex());
    checkpoint::load(&mut net, file).unwrap();
    let mut c = Collect(Vec::new());
    net.visit(&mut c);
    c.0
}
