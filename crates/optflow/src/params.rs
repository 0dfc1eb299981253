//! Parameters of the estimator and its presets.

use crate::error::{FlowError, Result};

/// Settings of the coarse-to-fine estimator (Dense Inverse Search + variational refinement).
///
/// Levels count from 0 (full resolution); level `l` is the image shrunk by `2^l`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FlowParams {
    /// Finest pyramid level processed; the flow there is upsampled to full resolution.
    /// 0 gives the best accuracy, 1 is about four times cheaper (OpenCV's "medium" uses 1).
    pub finest_level: usize,
    /// Coarsest level; `None` picks the deepest level whose shorter side still holds two
    /// patches, so that displacements up to about `patch_size · 2^level` are found.
    pub coarsest_level: Option<usize>,
    /// Side of the square patches matched by inverse search, in pixels of each level.
    pub patch_size: usize,
    /// Distance between neighbouring patch origins; smaller is denser, slower and smoother.
    pub patch_stride: usize,
    /// Gauss–Newton iterations of the inverse-compositional search per patch.
    pub gradient_descent_iterations: usize,
    /// Match zero-mean patches, which makes the search robust to brightness changes.
    pub mean_normalization: bool,
    /// The per-level variational refinement; `outer_iterations = 0` switches it off.
    pub variational: VariationalParams,
}

/// Weights and iteration counts of the variational refinement (brightness and gradient
/// constancy, total-variation-like smoothness, robust Charbonnier penalties).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VariationalParams {
    /// Fixed-point (lagged-nonlinearity) iterations: robust weights are recomputed each time.
    pub outer_iterations: usize,
    /// Red–black SOR sweeps of the linear system per outer iteration.
    pub inner_iterations: usize,
    /// Smoothness weight.
    pub alpha: f32,
    /// Brightness-constancy weight.
    pub delta: f32,
    /// Gradient-constancy weight.
    pub gamma: f32,
    /// SOR relaxation factor in (0, 2).
    pub omega: f32,
    /// Gradient-magnitude regulariser of the data-term normalisation (intensity per pixel,
    /// 0–255 scale): below it a pixel's data term fades, so noise in flat areas does not
    /// pull the flow.
    pub zeta: f32,
}

impl Default for VariationalParams {
    fn default() -> Self {
        Self {
            outer_iterations: 3,
            inner_iterations: 5,
            alpha: 20.0,
            delta: 5.0,
            gamma: 10.0,
            omega: 1.6,
            zeta: 1.0,
        }
    }
}

impl Default for FlowParams {
    /// Balanced preset (the analogue of OpenCV's DIS "medium"): search and refinement down
    /// to half resolution, 8 px patches every 4 px, then bilinear upsampling.
    fn default() -> Self {
        Self {
            finest_level: 1,
            coarsest_level: None,
            patch_size: 8,
            patch_stride: 4,
            gradient_descent_iterations: 16,
            mean_normalization: true,
            variational: VariationalParams::default(),
        }
    }
}

impl FlowParams {
    /// Accurate preset: the default carried on to full resolution (about 3× the time).
    pub fn accurate() -> Self {
        Self {
            finest_level: 0,
            ..Self::default()
        }
    }

    /// Fast preset: stops at quarter resolution, fewer iterations.
    pub fn fast() -> Self {
        Self {
            finest_level: 2,
            coarsest_level: None,
            patch_size: 8,
            patch_stride: 4,
            gradient_descent_iterations: 12,
            mean_normalization: true,
            variational: VariationalParams {
                outer_iterations: 2,
                inner_iterations: 4,
                ..VariationalParams::default()
            },
        }
    }

    /// Checks that the settings make sense.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(FlowError::InvalidInput(m));
        if !(2..=64).contains(&self.patch_size) {
            return bad(format!("patch_size {} not in 2..=64", self.patch_size));
        }
        if self.patch_stride == 0 || self.patch_stride > self.patch_size {
            return bad(format!(
                "patch_stride {} not in 1..=patch_size ({})",
                self.patch_stride, self.patch_size
            ));
        }
        if let Some(c) = self.coarsest_level
            && c < self.finest_level
        {
            return bad(format!(
                "coarsest_level {c} is finer than finest_level {}",
                self.finest_level
            ));
        }
        let v = &self.variational;
        let finite_nonneg = [v.alpha, v.delta, v.gamma, v.zeta]
            .iter()
            .all(|x| x.is_finite() && *x >= 0.0);
        if !finite_nonneg || v.alpha <= 0.0 {
            return bad("variational weights must be finite, ≥ 0, alpha > 0".into());
        }
        if !(v.omega > 0.0 && v.omega < 2.0) {
            return bad(format!("SOR omega {} not in (0, 2)", v.omega));
        }
        Ok(())
    }
}
