//! Reading a flow field at the projected pixel of a radar point (SPEC §1.7, §3.5, §9.1).
//!
//! Pixel coordinates follow the pinhole projection `u = fx·X/Z + cx`: integer values are
//! pixel centres, the image covers `[−0.5, width − 0.5) × [−0.5, height − 0.5)`.

use cmflow_vod::FlowField;

/// How the flow is read at a radar point's pixel `(u, v)`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FlowSampling {
    /// `compat = "fixed"`: bilinear interpolation at the exact projection, returning
    /// `(du, dv)`. See [`sample_bilinear`].
    #[default]
    Bilinear,
    /// `compat = "official"`: what the released CMFlow code stores as `opt_flow`. The
    /// projection is rounded, the flow is read at the integer pixel `[v − 1, u − 1]` (one
    /// pixel up and left of the point: the rounded projection is treated as 1-based), and
    /// the components come back swapped as `(dv, du)`, because RAFT ran on a transposed
    /// image. The loss then adds this pair to `(u, v)` as if it were `(du, dv)`. See
    /// [`sample_official`].
    Official,
}

impl FlowSampling {
    /// The flow at `(u, v)`; `None` outside the image or where the flow is not finite.
    pub fn sample(self, flow: &FlowField, u: f64, v: f64) -> Option<(f32, f32)> {
        match self {
            Self::Bilinear => sample_bilinear(flow, u, v),
            Self::Official => sample_official(flow, u, v),
        }
    }
}

/// Bilinear flow `(du, dv)` at sub-pixel `(u, v)`. Points in the outer half pixel of the
/// image take the border pixels' values. `None` outside the image, for a malformed field,
/// or when any of the pixels interpolated has non-finite flow.
pub fn sample_bilinear(flow: &FlowField, u: f64, v: f64) -> Option<(f32, f32)> {
    let (w, h) = (flow.width as usize, flow.height as usize);
    if w == 0 || h == 0 || flow.data.len() != w * h * 2 {
        return None;
    }
    if !(u >= -0.5 && u < w as f64 - 0.5 && v >= -0.5 && v < h as f64 - 0.5) {
        return None;
    }
    let x = u.clamp(0.0, (w - 1) as f64);
    let y = v.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let at = |xx: usize, yy: usize| {
        let i = (yy * w + xx) * 2;
        (flow.data[i] as f64, flow.data[i + 1] as f64)
    };
    let corners = [
        (at(x0, y0), (1.0 - fx) * (1.0 - fy)),
        (at(x1, y0), fx * (1.0 - fy)),
        (at(x0, y1), (1.0 - fx) * fy),
        (at(x1, y1), fx * fy),
    ];
    let (mut du, mut dv) = (0.0f64, 0.0f64);
    for ((cu, cv), weight) in corners {
        if !(cu.is_finite() && cv.is_finite()) {
            return None;
        }
        du += weight * cu;
        dv += weight * cv;
    }
    Some((du as f32, dv as f32))
}

/// The official code's lookup: `flow[round(v) − 1, round(u) − 1]` with the channels
/// swapped, i.e. `(dv, du)`. Rounding is half-to-even, like `numpy.round`. `None` when
/// that pixel is outside the image (numpy would wrap index −1 to the far border; the
/// official field-of-view filter never lets such points through) or its flow is not
/// finite.
pub fn sample_official(flow: &FlowField, u: f64, v: f64) -> Option<(f32, f32)> {
    let (w, h) = (flow.width as usize, flow.height as usize);
    if !(u.is_finite() && v.is_finite()) || flow.data.len() != w * h * 2 {
        return None;
    }
    let x = u.round_ties_even() - 1.0;
    let y = v.round_ties_even() - 1.0;
    if !(x >= 0.0 && x < w as f64 && y >= 0.0 && y < h as f64) {
        return None;
    }
    let i = (y as usize * w + x as usize) * 2;
    let (du, dv) = (flow.data[i], flow.data[i + 1]);
    (du.is_finite() && dv.is_finite()).then_some((dv, du))
}
