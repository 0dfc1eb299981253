//! The coarse-to-fine driver: per pyramid level, Dense Inverse Search (patch search and
//! densification) initialised from the coarser level, then variational refinement.

use std::path::Path;
use std::time::Instant;

use cmflow_vod::FlowField;

use crate::dis::{densify, patch_inverse_search};
use crate::error::{FlowError, Result};
use crate::image::{GrayF32, Pyramid, load_gray, sobel_gradients};
use crate::params::FlowParams;
use crate::planes::FlowPlanes;
use crate::variational::refine;

/// Deepest level whose shorter side still holds two patches.
fn auto_coarsest_level(width: usize, height: usize, patch: usize) -> usize {
    let mut level = 0;
    while (width.min(height) >> (level + 1)) >= 2 * patch {
        level += 1;
    }
    level
}

/// Dense optical flow from `from` to `to`: `to(x + w(x)) ≈ from(x)`, in pixels of the
/// input, as a [`FlowField`] of the input's size (`data[(y·width + x)·2 + {0: du, 1: dv}]`).
///
/// Fails when the images differ in size, are smaller than one patch, or `params` is
/// invalid; never panics on image content.
pub fn estimate_flow(from: &GrayF32, to: &GrayF32, params: &FlowParams) -> Result<FlowField> {
    params.validate()?;
    let (w, h) = (from.width(), from.height());
    if (to.width(), to.height()) != (w, h) {
        return Err(FlowError::SizeMismatch {
            what: "second image",
            got_w: to.width(),
            got_h: to.height(),
            want_w: w,
            want_h: h,
        });
    }
    if w < params.patch_size || h < params.patch_size {
        return Err(FlowError::InvalidInput(format!(
            "image {w}×{h} is smaller than one {0}×{0} patch",
            params.patch_size
        )));
    }
    let deepest = auto_coarsest_level(w, h, params.patch_size);
    let coarsest = params.coarsest_level.unwrap_or(deepest).min(deepest);
    let finest = params.finest_level.min(coarsest);
    let started = Instant::now();
    let (pyr0, pyr1) = rayon::join(
        || Pyramid::build(from, coarsest + 1),
        || Pyramid::build(to, coarsest + 1),
    );

    let top = pyr0.level(coarsest);
    let mut flow = FlowPlanes::zeros(top.width(), top.height());
    for level in (finest..=coarsest).rev() {
        let level_start = Instant::now();
        let (i0, i1) = (pyr0.level(level), pyr1.level(level));
        if level != coarsest {
            flow = flow.upsample_2x(i0.width(), i0.height());
        }
        let (gx, gy) = sobel_gradients(i0);
        let patches = patch_inverse_search(i0, &gx, &gy, i1, &flow, params);
        flow = densify(i0, i1, &patches, params.patch_size);
        refine(i0, i1, &mut flow, &params.variational);
        tracing::debug!(
            level,
            w = i0.width(),
            h = i0.height(),
            patches = patches.flow.len(),
            ms = level_start.elapsed().as_secs_f64() * 1e3,
            "optical-flow level done"
        );
    }
    // Below the finest processed level the flow is only interpolated.
    for level in (0..finest).rev() {
        let target = pyr0.level(level);
        flow = flow.upsample_2x(target.width(), target.height());
    }
    tracing::debug!(
        w,
        h,
        levels = coarsest - finest + 1,
        ms = started.elapsed().as_secs_f64() * 1e3,
        "optical flow estimated"
    );
    Ok(flow.to_flow_field())
}

/// Loads two image files (converted to grayscale) and estimates the flow between them.
pub fn estimate_flow_from_files(from: &Path, to: &Path, params: &FlowParams) -> Result<FlowField> {
    let (a, b) = rayon::join(|| load_gray(from), || load_gray(to));
    let (a, b) = (a?, b?);
    estimate_flow(&a, &b, params).map_err(|e| match e {
        FlowError::SizeMismatch { .. } => FlowError::format(
            to,
            format!(
                "image is {}×{}, but {} is {}×{}",
                b.width(),
                b.height(),
                from.display(),
                a.width(),
                a.height()
            ),
        ),
        other => other,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coarsest_level_keeps_two_patches() {
        assert_eq!(auto_coarsest_level(1936, 1216, 8), 6);
        assert_eq!(auto_coarsest_level(320, 240, 8), 3);
        assert_eq!(auto_coarsest_level(20, 20, 8), 0);
    }

    #[test]
    fn mismatched_or_tiny_images_are_errors() {
        let a = GrayF32::from_fn(32, 32, |x, y| (x * y) as f32).unwrap();
        let b = GrayF32::from_fn(32, 31, |x, y| (x * y) as f32).unwrap();
        let p = FlowParams::default();
        assert!(matches!(estimate_flow(&a, &b, &p), Err(FlowError::SizeMismatch { .. })));
        let tiny = GrayF32::from_fn(4, 4, |_, _| 0.0).unwrap();
        assert!(estimate_flow(&tiny, &tiny, &p).is_err());
        let flat = GrayF32::from_fn(16, 16, |_, _| 7.0).unwrap();
        let flow = estimate_flow(&flat, &flat, &p).unwrap();
        assert!(flow.data.iter().all(|v| v.is_finite()));
    }
}
