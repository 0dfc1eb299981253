//! Seeded parameter initialisation with PyTorch's defaults (SPEC §2.1): 1×1 convolutions and
//! linear layers draw weights and biases from U(±1/√fan_in) (kaiming-uniform with a = √5), batch
//! norm starts at γ = 1, β = 0. Drawing from our own ChaCha8 stream in construction order makes
//! the same seed give the same model on every backend and thread count.

use burn::module::Param;
use burn::nn::{BatchNorm, BatchNormConfig, Linear};
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A seeded source of initial parameters.
pub struct Init {
    rng: ChaCha8Rng,
    device: Device,
}

impl Init {
    pub fn new(seed: u64, device: &Device) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            device: device.clone(),
        }
    }

    fn uniform(&mut self, n: usize, bound: f32) -> Vec<f32> {
        (0..n).map(|_| self.rng.random_range(-bound..=bound)).collect()
    }

    /// A linear layer `[d_in] → [d_out]` (weight stored `[d_in, d_out]`).
    pub fn linear(&mut self, d_in: usize, d_out: usize, bias: bool) -> Linear {
        let bound = 1.0 / (d_in as f32).sqrt();
        let w = self.uniform(d_in * d_out, bound);
        let weight = Tensor::<2>::from_data(TensorData::new(w, [d_in, d_out]), &self.device); // [d_in, d_out]
        let bias = bias.then(|| {
            let b = self.uniform(d_out, bound);
            Param::from_tensor(Tensor::<1>::from_data(TensorData::new(b, [d_out]), &self.device))
        });
        Linear {
            weight: Param::from_tensor(weight),
            bias,
        }
    }

    /// Batch norm with momentum 0.1 and ε = 1e-5.
    pub fn batch_norm(&mut self, channels: usize) -> BatchNorm {
        BatchNormConfig::new(channels)
            .with_momentum(0.1)
            .with_epsilon(1e-5)
            .init(&self.device)
    }
}
