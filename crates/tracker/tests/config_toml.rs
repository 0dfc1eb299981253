//! `TrackerConfig` in TOML: the shipped files under `config/` say what they claim, old
//! single-setting keys are rejected rather than silently ignored, and a config survives a
//! round trip (the resolved config is written next to outputs).

use cmflow_tracker::{AssociationMetric, ClassTrackerConfig, Matching, TrackerConfig};

fn parse(text: &str) -> Result<TrackerConfig, toml::de::Error> {
    toml::from_str(text)
}

#[test]
fn shipped_files_are_the_defaults_and_the_single_setting() {
    let per_class = parse(include_str!("../config/per_class.toml")).unwrap();
    assert_eq!(per_class, TrackerConfig::default());
    let single = parse(include_str!("../config/single_setting.toml")).unwrap();
    assert_eq!(single, TrackerConfig::single(ClassTrackerConfig::car()));
    let prepare: toml::Table = toml::from_str(include_str!("../config/prepare_single_setting.toml")).unwrap();
    let nested: TrackerConfig = prepare["tracker"].clone().try_into().unwrap();
    assert_eq!(nested, single);
    assert_eq!(parse("").unwrap(), TrackerConfig::default());
}

#[test]
fn tables_replace_and_fields_default_to_the_car_setting() {
    // A `classes` table replaces the built-in one; a class table's missing fields are the
    // car values.
    let c = parse("[classes.Pedestrian]\nmatching = \"greedy\"\n").unwrap();
    assert_eq!(c.classes.len(), 1);
    let p = &c.classes["Pedestrian"];
    assert_eq!(
        (p.matching, p.metric, p.threshold),
        (Matching::Greedy, AssociationMetric::Giou3d, -0.2)
    );
    assert_eq!(c.aliases, TrackerConfig::default().aliases);
    // Keys of the single-setting `TrackerConfig` (before issue #17) are errors, not ignored.
    let err = parse("metric = \"iou3d\"\nthreshold = 0.01\n").unwrap_err().to_string();
    assert!(err.contains("unknown field `metric`"), "{err}");
    let err = parse("[classes.Car]\nmetric = \"centre\"\n").unwrap_err().to_string();
    assert!(err.contains("distance3d"), "{err}");
}

#[test]
fn round_trip() {
    let mut c = TrackerConfig::default();
    c.classes.insert(
        "truck".into(),
        ClassTrackerConfig {
            metric: AssociationMetric::Iou3d,
            threshold: 0.1,
            ..ClassTrackerConfig::car()
        },
    );
    let text = toml::to_string(&c).unwrap();
    assert_eq!(parse(&text).unwrap(), c, "{text}");
}
