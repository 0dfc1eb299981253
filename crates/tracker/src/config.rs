//! Tracker settings per object class, with AB3DMOT's published KITTI settings as defaults.
//!
//! One setting does not fit every class: a car's boxes overlap from frame to frame and cars
//! rarely crowd, while pedestrians crowd and are often hidden for a few frames, and a cyclist
//! is small and fast, so its boxes may not overlap at all between frames. AB3DMOT therefore
//! tunes each class separately; these defaults are its KITTI configuration.

use std::collections::BTreeMap;

use cmflow_vod::ObjectClass;
use serde::{Deserialize, Serialize};

use crate::affinity::AssociationMetric;
use crate::association::Matching;
use crate::error::{Result, TrackerError};
use crate::kalman::KalmanConfig;

/// How the tracks of one class are associated, born and ended. The default is AB3DMOT's car
/// setting; fields left out of a TOML table take the car values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClassTrackerConfig {
    pub matching: Matching,
    pub metric: AssociationMetric,
    /// IoU/GIoU: a detection may update a track when the metric is at least this.
    /// `distance3d`: when the centre distance is below this many metres.
    pub threshold: f64,
    /// A track is reported once it has been matched this many times (its birth detection
    /// counts as one). During the first `min_hits` frames of a sequence every updated track
    /// is reported, as in AB3DMOT, so a sequence's start is not lost.
    pub min_hits: u32,
    /// A track dies after this many consecutive frames without a detection (at least 1).
    pub max_age: u32,
}

impl ClassTrackerConfig {
    /// AB3DMOT's car setting: Hungarian, GIoU 3D ≥ −0.2, `min_hits` 3, `max_age` 2.
    pub fn car() -> Self {
        Self {
            matching: Matching::Hungarian,
            metric: AssociationMetric::Giou3d,
            threshold: -0.2,
            min_hits: 3,
            max_age: 2,
        }
    }

    /// AB3DMOT's pedestrian setting: greedy, GIoU 3D ≥ −0.4, `min_hits` 1, `max_age` 4.
    /// Greedy matching keeps neighbours in a crowd from trading identities, the lower
    /// threshold and longer life carry a track across a few frames of occlusion.
    pub fn pedestrian() -> Self {
        Self {
            matching: Matching::Greedy,
            metric: AssociationMetric::Giou3d,
            threshold: -0.4,
            min_hits: 1,
            max_age: 4,
        }
    }

    /// AB3DMOT's cyclist setting: Hungarian, 3D centre distance < 2 m, `min_hits` 3,
    /// `max_age` 4. The distance keeps a fast, thin object whose consecutive boxes do not
    /// overlap.
    pub fn cyclist() -> Self {
        Self {
            matching: Matching::Hungarian,
            metric: AssociationMetric::Distance3d,
            threshold: 2.0,
            min_hits: 3,
            max_age: 4,
        }
    }

    fn validate(&self, name: &str) -> Result<()> {
        let t = self.threshold;
        let problem = match self.metric {
            _ if !t.is_finite() => Some(format!("threshold must be a finite number, got {t}")),
            AssociationMetric::Iou3d if !(0.0..=1.0).contains(&t) => {
                Some(format!("an IoU threshold must lie in [0, 1], got {t}"))
            }
            AssociationMetric::Giou3d if !(-1.0..=1.0).contains(&t) => {
                Some(format!("a GIoU threshold must lie in [-1, 1], got {t}"))
            }
            AssociationMetric::Distance3d if t <= 0.0 => {
                Some(format!("a distance threshold must be above 0 m, got {t}"))
            }
            _ => None,
        };
        match problem {
            Some(message) => Err(TrackerError::Config(format!("{name}: {message}"))),
            None => Ok(()),
        }
    }
}

impl Default for ClassTrackerConfig {
    fn default() -> Self {
        Self::car()
    }
}

/// Tracker parameters: a setting per class (`classes`, keyed by the class name as VoD spells
/// it), one for every class not listed (`default`), and class names that take another
/// class's setting (`aliases`). Defaults follow AB3DMOT on KITTI (Car, Pedestrian, Cyclist;
/// `default` is the car setting), with VoD's `rider` and `bicycle` on the cyclist setting.
///
/// In a TOML file, a `classes` or `aliases` table *replaces* the built-in one (list every
/// class you want off the default); `classes = {}` and `aliases = {}` give every class the
/// `default` setting, the single-setting behaviour before per-class tracking.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// The setting of every class that `classes` does not list.
    pub default: ClassTrackerConfig,
    /// Settings by class name (`Car`, `Pedestrian`, `Cyclist`, or any other VoD name).
    pub classes: BTreeMap<String, ClassTrackerConfig>,
    /// `class name → class name whose setting it takes`, one level deep. The class keeps its
    /// own tracks: an alias shares a setting, not a tracker.
    pub aliases: BTreeMap<String, String>,
    /// One tracker per class (AB3DMOT): a detection only ever updates a track of its own
    /// class. With `false`, one tracker with the `default` setting takes every class
    /// (`classes` and `aliases` are then unused).
    pub class_aware: bool,
    /// The first track id handed out (AB3DMOT counts from 1). Ids are unique over all
    /// classes of a sequence.
    pub first_id: u64,
    /// The motion model, shared by all classes (AB3DMOT uses one for all).
    pub kalman: KalmanConfig,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        let classes = [
            ("Car", ClassTrackerConfig::car()),
            ("Pedestrian", ClassTrackerConfig::pedestrian()),
            ("Cyclist", ClassTrackerConfig::cyclist()),
        ];
        let aliases = [("rider", "Cyclist"), ("bicycle", "Cyclist")];
        Self {
            default: ClassTrackerConfig::car(),
            classes: classes.into_iter().map(|(k, v)| (k.to_owned(), v)).collect(),
            aliases: aliases.into_iter().map(|(k, v)| (k.to_owned(), v.to_owned())).collect(),
            class_aware: true,
            first_id: 1,
            kalman: KalmanConfig::default(),
        }
    }
}

impl TrackerConfig {
    /// Every class tracked with one setting, each class still in its own tracker: the
    /// behaviour before per-class settings, with `single(ClassTrackerConfig::car())`, for
    /// comparing before and after.
    pub fn single(setting: ClassTrackerConfig) -> Self {
        Self {
            default: setting,
            ..Self::default()
        }
        .with_single_setting()
    }

    /// The same config with every class on its `default` setting (`classes` and `aliases`
    /// emptied; the motion model and ids kept).
    pub fn with_single_setting(self) -> Self {
        Self {
            classes: BTreeMap::new(),
            aliases: BTreeMap::new(),
            ..self
        }
    }

    /// The name of the `classes` entry a class takes (after `aliases`), or `"default"`.
    pub fn setting_name(&self, class: &ObjectClass) -> &str {
        let name = class.name();
        let key = self.aliases.get(name).map_or(name, String::as_str);
        match self.classes.get_key_value(key) {
            Some((key, _)) if self.class_aware => key,
            _ => "default",
        }
    }

    /// The setting that tracks of `class` use.
    pub fn for_class(&self, class: &ObjectClass) -> &ClassTrackerConfig {
        match self.setting_name(class) {
            "default" => &self.default,
            key => self.classes.get(key).unwrap_or(&self.default),
        }
    }

    /// Checks every threshold for sense (finite; IoU in [0, 1], GIoU in [−1, 1], distance
    /// above 0), naming the offending table.
    pub fn validate(&self) -> Result<()> {
        self.default.validate("default")?;
        for (name, setting) in &self.classes {
            setting.validate(&format!("classes.{name}"))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_ab3dmot_kitti_and_vod_names_map_to_them() {
        let c = TrackerConfig::default();
        let of = |name: &str| c.for_class(&ObjectClass::from_name(name)).clone();
        assert_eq!(of("Car"), ClassTrackerConfig::car());
        assert_eq!(of("Pedestrian"), ClassTrackerConfig::pedestrian());
        for cyclist in ["Cyclist", "rider", "bicycle"] {
            assert_eq!(of(cyclist), ClassTrackerConfig::cyclist(), "{cyclist}");
        }
        for other in ["truck", "moped_scooter", "bicycle_rack", "something_new"] {
            assert_eq!(c.setting_name(&ObjectClass::from_name(other)), "default");
            assert_eq!(of(other), ClassTrackerConfig::car(), "{other}");
        }
        assert_eq!(c.setting_name(&ObjectClass::Rider), "Cyclist");
        let p = ClassTrackerConfig::pedestrian();
        assert_eq!(
            (p.matching, p.threshold, p.min_hits, p.max_age),
            (Matching::Greedy, -0.4, 1, 4)
        );
        let y = ClassTrackerConfig::cyclist();
        assert_eq!(
            (y.metric, y.threshold, y.min_hits, y.max_age),
            (AssociationMetric::Distance3d, 2.0, 3, 4)
        );
        c.validate().unwrap();
    }

    #[test]
    fn single_setting_and_class_blind_use_default_everywhere() {
        let custom = TrackerConfig {
            first_id: 7,
            ..TrackerConfig::default()
        }
        .with_single_setting();
        assert_eq!((custom.first_id, custom.classes.len(), custom.aliases.len()), (7, 0, 0));
        let single = TrackerConfig::single(ClassTrackerConfig::car());
        let blind = TrackerConfig {
            class_aware: false,
            ..TrackerConfig::default()
        };
        for config in [single, blind] {
            for class in [ObjectClass::Pedestrian, ObjectClass::Cyclist, ObjectClass::Bicycle] {
                assert_eq!(config.setting_name(&class), "default");
                assert_eq!(config.for_class(&class), &ClassTrackerConfig::car());
            }
        }
    }

    #[test]
    fn validation_names_the_table() {
        let mut c = TrackerConfig::default();
        c.classes.get_mut("Cyclist").unwrap().threshold = -2.0;
        let err = c.validate().unwrap_err().to_string();
        assert!(err.contains("classes.Cyclist") && err.contains("above 0 m"), "{err}");
        let mut c = TrackerConfig::default();
        c.default.threshold = f64::NAN;
        assert!(c.validate().unwrap_err().to_string().contains("default: threshold"));
        c.default = ClassTrackerConfig {
            metric: AssociationMetric::Iou3d,
            threshold: -0.2,
            ..ClassTrackerConfig::car()
        };
        assert!(c.validate().unwrap_err().to_string().contains("[0, 1]"));
    }
}
