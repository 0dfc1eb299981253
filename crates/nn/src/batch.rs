//! Host-side batch assembly: samples → device tensors and neighbour lists (outside autodiff).

use burn::prelude::*;

use crate::error::NnError;
use crate::model::{NeighborTensors, PairInput};
use crate::neighbors::NeighborSpec;

/// Columns of a `x y z RCS v_r` point that form the input features: `[v_r, RCS, RCS]`
/// (SPEC §1.9: RCS appears twice).
pub const FEATURE_COLUMNS: [usize; 3] = [4, 3, 3];

/// `p / ‖p‖`, or 0 at the origin.
pub fn unit(p: [f32; 3]) -> [f32; 3] {
    let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    if n > 0.0 {
        [p[0] / n, p[1] / n, p[2] / n]
    } else {
        [0.0; 3]
    }
}

pub use cmflow_samples::cloud_xyz as xyz;

/// `[B, R, 3]` tensor from B clouds of equal length R.
pub fn tensor3(rows: &[Vec<[f32; 3]>], device: &Device) -> Tensor<3> {
    let b = rows.len();
    let r = rows.first().map_or(0, Vec::len);
    let data: Vec<f32> = rows.iter().flat_map(|c| c.iter().flatten().copied()).collect();
    Tensor::from_data(TensorData::new(data, [b, r, 3]), device)
}

/// `[B, R]` tensor from B rows of equal length R.
pub fn tensor2(rows: &[Vec<f32>], device: &Device) -> Tensor<2> {
    let b = rows.len();
    let r = rows.first().map_or(0, Vec::len);
    let data: Vec<f32> = rows.iter().flatten().copied().collect();
    Tensor::from_data(TensorData::new(data, [b, r]), device)
}

/// Builds the network input of a batch. All `pc1` clouds must have the same length N ≥ 1, all
/// `pc2` clouds the same length M ≥ 1; `dts` holds each pair's frame interval.
pub fn pair_input(
    pc1: &[&[[f32; 5]]],
    pc2: &[&[[f32; 5]]],
    dts: &[f32],
    spec: &NeighborSpec,
    device: &Device,
) -> Result<PairInput, NnError> {
    let b = pc1.len();
    if b == 0 || pc2.len() != b || dts.len() != b {
        return Err(NnError::Batch(format!(
            "batch of {b} pc1, {} pc2, {} intervals",
            pc2.len(),
            dts.len()
        )));
    }
    let n = pc1[0].len();
    let m = pc2[0].len();
    if n == 0 || m == 0 || pc1.iter().any(|c| c.len() != n) || pc2.iter().any(|c| c.len() != m) {
        return Err(NnError::Batch(
            "clouds of a batch must be non-empty and of equal size (resample them)".into(),
        ));
    }
    let xyz1: Vec<Vec<[f32; 3]>> = pc1.iter().map(|c| xyz(c)).collect();
    let xyz2: Vec<Vec<[f32; 3]>> = pc2.iter().map(|c| xyz(c)).collect();
    let feats = |clouds: &[&[[f32; 5]]]| -> Vec<Vec<[f32; 3]>> {
        clouds
            .iter()
            .map(|c| c.iter().map(|p| FEATURE_COLUMNS.map(|k| p[k])).collect())
            .collect()
    };
    let nb = spec.compute(&xyz1, &xyz2);
    let v_r: Vec<Vec<f32>> = pc1.iter().map(|c| c.iter().map(|p| p[4]).collect()).collect();
    let unit1: Vec<Vec<[f32; 3]>> = xyz1.iter().map(|c| c.iter().map(|&p| unit(p)).collect()).collect();
    Ok(PairInput {
        pos1: tensor3(&xyz1, device),                                         // [B, N, 3]
        pos2: tensor3(&xyz2, device),                                         // [B, M, 3]
        feat1: tensor3(&feats(pc1), device),                                  // [B, N, 3]
        feat2: tensor3(&feats(pc2), device),                                  // [B, M, 3]
        v_r: tensor2(&v_r, device),                                           // [B, N]
        unit1: tensor3(&unit1, device),                                       // [B, N, 3]
        dt: Tensor::from_data(TensorData::new(dts.to_vec(), [b, 1]), device), // [B, 1]
        neighbors: NeighborTensors::from_lists(&nb, &spec.ks, spec.k_cost, device),
    })
}
