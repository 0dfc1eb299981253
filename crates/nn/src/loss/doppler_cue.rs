//! The Doppler cue `d`: the radar's own ego motion in the odometer's place.
//!
//! Each train sample's two frames get an ego-velocity fit from their radial velocities
//! ([`cmflow_geometry::fit_ego_velocity`]), once, on the full clouds (before resampling). From
//! them L_ego gets its target and the motion label its S^v:
//!
//! - **S^v-style label**: S^v's rule (residual above the frame's mean < 0.3 m/s) with the radial
//!   velocity a static point shows to the fitted frame-1 velocity. It needs no rotation: the
//!   sensor's rotation adds no radial velocity.
//! - **L_ego**, with the yaw-rate rotation ([`DopplerRotation::YawRate`], the radar's mounting
//!   known): the target `T·p` of the Doppler transform, exactly as the odometer's.
//! - **L_ego, translation only** ([`DopplerRotation::None`], no mounting): the Doppler sees no
//!   rotation, so only the translation is supervised: `‖t̂ − t_d(R̂)‖`, where `t_d` integrates
//!   the two velocities with the network's own rotation `R̂` (detached, so that this loss
//!   teaches no rotation): `t_d = −R̂ · ½Δt (v₁ + R̂ᵀ v₂)`. Assuming no rotation instead would
//!   bias the target by `θ · ‖t‖` (4 cm in a 1.7° turn at 14 m/s).
//!
//! A sample whose fit fails (too few returns, no consensus) is left out of L_ego and L_seg (its
//! weight is 0) and counted in a warning: a wrong target is worse than none.

use cmflow_eval::{DopplerRotation, doppler_ego_sequence};
use cmflow_geometry::{Transform3, Vec3};
use cmflow_samples::Sample;
use serde::{Deserialize, Serialize};

pub use cmflow_geometry::YawRateModel;

/// How the Doppler cue supervises the ego motion.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DopplerCueConfig {
    /// `yaw-rate`: the full ego motion, its rotation from the lateral velocity and the radar's
    /// mounting; `none`: the translation alone.
    pub rotation: DopplerRotation,
    /// The mounting for `yaw-rate`. Absent: calibrated once on the train split's recorded ego
    /// motion when training starts (two numbers; a tape measure from the rear axle to the radar
    /// gives the first), and written into the run's `config.json`.
    pub yaw: Option<YawRateModel>,
}

impl DopplerCueConfig {
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// The eval crate's settings of the same Doppler ego motion.
    pub fn ego_config(&self) -> cmflow_eval::DopplerEgoConfig {
        cmflow_eval::DopplerEgoConfig {
            fit: cmflow_geometry::DopplerFitConfig::default(),
            rotation: self.rotation,
            yaw: self.yaw,
        }
    }
}

/// One train sample's Doppler cue.
#[derive(Clone, Debug, PartialEq)]
pub struct DopplerCue {
    /// Each frame's fitted sensor velocity, in its own radar frame (m/s).
    pub velocity1: Vec3,
    pub velocity2: Vec3,
    /// The pair's own interval (s).
    pub dt: f64,
    /// `radar2_from_radar1` of the Doppler ego motion (rotation: identity when
    /// [`DopplerRotation::None`]).
    pub transform: Transform3,
    /// True for [`DopplerRotation::None`]: L_ego supervises the translation only.
    pub translation_only: bool,
}

/// The cue of every sample, in store order so that consecutive pairs of a clip carry the
/// velocity along ([`cmflow_eval::doppler_ego_sequence`]); `None` where the fit failed (a
/// warning counts them).
pub fn doppler_cues(samples: &[Sample], config: &DopplerCueConfig) -> Vec<Option<DopplerCue>> {
    let ego = config.ego_config();
    let mut failed = 0;
    let cues: Vec<Option<DopplerCue>> = samples
        .iter()
        .zip(doppler_ego_sequence(samples, &ego))
        .map(|(s, motion)| match motion {
            Ok(motion) => Some(DopplerCue {
                velocity1: motion.frame1.velocity,
                velocity2: motion.frame2.velocity,
                dt: s.info.dt,
                transform: motion.radar2_from_radar1,
                translation_only: config.rotation == DopplerRotation::None,
            }),
            Err(e) => {
                failed += 1;
                tracing::debug!("Doppler cue: {e}");
                None
            }
        })
        .collect();
    if failed > 0 {
        tracing::warn!(
            "Doppler cue: the ego-velocity fit failed on {failed} of {} train samples; they are left out of L_ego and L_seg",
            samples.len()
        );
    }
    cues
}
