//! Validation during training (SPEC §4, §11 item 4).

use burn::prelude::*;
use cmflow_samples::Sample;

use super::TrainConfig;
use super::data::interval;
use crate::batch::{pair_input, xyz};
use crate::error::NnError;
use crate::metrics::{MetricsMean, ValidationMetrics, frame_metrics};
use crate::model::{ForwardOptions, HiddenCarry, ModelConfig, ModelKind, Network, PairInput};

/// Validation metrics of `net` (eval mode) on resampled val samples. CMFlow(T) runs the frames
/// in order at batch 1 with the hidden state carried by [`HiddenCarry`] (as eval, infer and viz
/// carry it).
pub fn validate(
    net: &Network,
    mcfg: &ModelConfig,
    cfg: &TrainConfig,
    val: &[Sample],
    device: &Device,
) -> Result<ValidationMetrics, NnError> {
    let model = net.valid();
    let mut mean = MetricsMean::default();
    let bs = if mcfg.kind == ModelKind::CmflowT {
        1
    } else {
        cfg.val_batch_size
    };
    let mut carry = HiddenCarry::new(mcfg.kind, cfg.clip_len, cfg.compat);
    let spec = mcfg.neighbor_spec();
    // The next chunk's inputs (neighbour lists, tensors) are built on a second thread while
    // the network runs on this one: they depend on the data alone.
    std::thread::scope(|scope| {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Result<PairInput, NnError>>(1);
        scope.spawn(move || {
            for chunk in val.chunks(bs) {
                let r1: Vec<&[[f32; 5]]> = chunk.iter().map(|s| s.pc1.as_slice()).collect();
                let r2: Vec<&[[f32; 5]]> = chunk.iter().map(|s| s.pc2.as_slice()).collect();
                let dts: Vec<f32> = chunk.iter().map(|s| interval(s, cfg.compat)).collect();
                let x = pair_input(&r1, &r2, &dts, &spec, device);
                let failed = x.is_err();
                if tx.send(x).is_err() || failed {
                    return;
                }
            }
        });
        for (chunk, x) in val.chunks(bs).zip(rx) {
            let x = x?;
            let out = model.forward(
                mcfg,
                &x,
                &ForwardOptions {
                    hidden: carry.take_for(&chunk[0].info.place()),
                    ..Default::default()
                },
            );
            carry.keep(out.hidden.clone());
            let n = chunk[0].pc1.len();
            let flow = out
                .flow
                .into_data()
                .try_to_vec::<f32>()
                .map_err(|e| NnError::Batch(format!("{e:?}")))?;
            for (b, s) in chunk.iter().enumerate() {
                let pred: Vec<[f32; 3]> = (0..n)
                    .map(|i| {
                        [
                            flow[(b * n + i) * 3],
                            flow[(b * n + i) * 3 + 1],
                            flow[(b * n + i) * 3 + 2],
                        ]
                    })
                    .collect();
                if let Some(gt) = &s.gt_flow {
                    mean.add(frame_metrics(&xyz(&s.pc1), &pred, gt));
                }
            }
        }
        Ok::<(), NnError>(())
    })?;
    Ok(mean.mean())
}
