//! The estimator's internal flow representation: one plane per component, which makes
//! warping and the variational solver simple; converted to [`FlowField`] at the end.

use cmflow_vod::FlowField;
use rayon::prelude::*;

use crate::image::GrayF32;

/// Flow as two planes: `u` horizontal, `v` vertical, in pixels of the level they live on.
#[derive(Clone, Debug)]
pub(crate) struct FlowPlanes {
    pub u: GrayF32,
    pub v: GrayF32,
}

impl FlowPlanes {
    pub fn zeros(width: usize, height: usize) -> Self {
        Self {
            u: GrayF32::zeros(width, height),
            v: GrayF32::zeros(width, height),
        }
    }

    pub fn width(&self) -> usize {
        self.u.width()
    }

    pub fn height(&self) -> usize {
        self.u.height()
    }

    /// Flow on the next finer level of size `width × height`: sampled bilinearly and
    /// doubled. A fine pixel `x` lies at coarse coordinate `(x − 0.5) / 2`, the inverse of
    /// the box downsampling's `2x + 0.5`.
    pub fn upsample_2x(&self, width: usize, height: usize) -> Self {
        let mut out = Self::zeros(width, height);
        let (u_src, v_src) = (&self.u, &self.v);
        out.u
            .data_mut()
            .par_chunks_mut(width)
            .zip(out.v.data_mut().par_chunks_mut(width))
            .enumerate()
            .for_each(|(y, (row_u, row_v))| {
                let cy = (y as f32 - 0.5) * 0.5;
                for x in 0..width {
                    let cx = (x as f32 - 0.5) * 0.5;
                    row_u[x] = 2.0 * u_src.sample_clamped(cx, cy);
                    row_v[x] = 2.0 * v_src.sample_clamped(cx, cy);
                }
            });
        out
    }

    /// Interleaves the planes into the workspace's flow type.
    pub fn to_flow_field(&self) -> FlowField {
        let mut data = vec![0.0f32; self.u.data().len() * 2];
        data.par_chunks_mut(2)
            .zip(self.u.data().par_iter().zip(self.v.data().par_iter()))
            .for_each(|(out, (u, v))| {
                out[0] = *u;
                out[1] = *v;
            });
        FlowField {
            width: self.width() as u32,
            height: self.height() as u32,
            data,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn upsampling_a_constant_flow_doubles_it() {
        let mut coarse = FlowPlanes::zeros(5, 4);
        coarse.u.data_mut().fill(1.5);
        coarse.v.data_mut().fill(-0.25);
        let fine = coarse.upsample_2x(11, 8);
        assert!(fine.u.data().iter().all(|&x| (x - 3.0).abs() < 1e-6));
        assert!(fine.v.data().iter().all(|&x| (x + 0.5).abs() < 1e-6));
        let field = fine.to_flow_field();
        assert_eq!((field.width, field.height), (11, 8));
        assert_eq!(field.at(10, 7), (3.0, -0.5));
    }
}
