//! KITTI/VoD object labels with track ids (SPEC §7.6–7.7).
//!
//! Two column layouts are read:
//! - 16 columns, VoD's tracking release: `class track_id occluded alpha bbox×4 h w l x y z rot score`;
//! - 17 columns, AB3DMOT output (`label_track_pre`): `class track_id truncated occluded alpha
//!   bbox×4 h w l x y z rot score`.
//!
//! Locations are the box bottom centre in (rectified) camera coordinates.

use std::collections::BTreeSet;
use std::path::Path;

use cmflow_geometry::{CameraBox, Vec3};

use crate::fsutil::{read_text, write_atomic};
use crate::{Result, VodError};

/// VoD's annotated classes, plus whatever else a label file names.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ObjectClass {
    Car,
    Pedestrian,
    Cyclist,
    Rider,
    Bicycle,
    BicycleRack,
    HumanDepiction,
    MopedScooter,
    Motor,
    Truck,
    RideOther,
    RideUncertain,
    VehicleOther,
    DontCare,
    /// A class name cmflow does not know; kept (as foreground) and warned about.
    Other(String),
}

const NAMES: [(&str, ObjectClass); 14] = [
    ("Car", ObjectClass::Car),
    ("Pedestrian", ObjectClass::Pedestrian),
    ("Cyclist", ObjectClass::Cyclist),
    ("rider", ObjectClass::Rider),
    ("bicycle", ObjectClass::Bicycle),
    ("bicycle_rack", ObjectClass::BicycleRack),
    ("human_depiction", ObjectClass::HumanDepiction),
    ("moped_scooter", ObjectClass::MopedScooter),
    ("motor", ObjectClass::Motor),
    ("truck", ObjectClass::Truck),
    ("ride_other", ObjectClass::RideOther),
    ("ride_uncertain", ObjectClass::RideUncertain),
    ("vehicle_other", ObjectClass::VehicleOther),
    ("DontCare", ObjectClass::DontCare),
];

impl ObjectClass {
    /// Parses a class name as VoD spells it.
    pub fn from_name(name: &str) -> Self {
        NAMES
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, c)| c.clone())
            .unwrap_or_else(|| Self::Other(name.to_owned()))
    }

    /// The name as VoD spells it.
    pub fn name(&self) -> &str {
        match self {
            Self::Other(name) => name,
            known => NAMES
                .iter()
                .find(|(_, c)| c == known)
                .map(|(n, _)| *n)
                .unwrap_or("unknown"),
        }
    }
}

/// Which of the two column layouts a line uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LabelColumns {
    /// 16 columns (VoD tracking-id release).
    TrackingGt,
    /// 17 columns (AB3DMOT tracks).
    Ab3dmot,
    /// 15 columns: KITTI's object labels (TJ4DRadSet's `label_2`): no track id (read as −1)
    /// and no score (read as 1).
    KittiObject,
}

/// One labelled object.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectLabel {
    pub class: ObjectClass,
    pub track_id: i64,
    /// Only in the 17-column layout (−1 there); 0 for the 16-column layout.
    pub truncated: f64,
    pub occluded: f64,
    pub alpha: f64,
    /// 2D box `left top right bottom`, pixels.
    pub bbox: [f64; 4],
    pub h: f64,
    pub w: f64,
    pub l: f64,
    /// Bottom centre in camera coordinates.
    pub location: [f64; 3],
    pub rotation_y: f64,
    pub score: f64,
}

impl ObjectLabel {
    /// The 3D box part, for [`cmflow_geometry::OrientedBox::from_camera_label`].
    pub fn camera_box(&self) -> CameraBox {
        CameraBox {
            h: self.h,
            w: self.w,
            l: self.l,
            location: Vec3::from(self.location),
            rotation_y: self.rotation_y,
        }
    }

    /// Formats the label as one line of the given layout.
    pub fn to_line(&self, columns: LabelColumns) -> String {
        let mut fields: Vec<String> = vec![self.class.name().to_owned()];
        match columns {
            LabelColumns::TrackingGt => fields.push(self.track_id.to_string()),
            LabelColumns::Ab3dmot => fields.extend([self.track_id.to_string(), format!("{:?}", self.truncated)]),
            LabelColumns::KittiObject => fields.push(format!("{:?}", self.truncated)),
        }
        let numbers = [self.occluded, self.alpha]
            .into_iter()
            .chain(self.bbox)
            .chain([self.h, self.w, self.l])
            .chain(self.location)
            .chain([self.rotation_y]);
        fields.extend(numbers.map(|v| format!("{v:?}")));
        if columns != LabelColumns::KittiObject {
            fields.push(format!("{:?}", self.score));
        }
        fields.join(" ")
    }
}

/// Parses one label line; the error message says what is wrong (the caller adds file and line).
pub fn parse_label_line(line: &str) -> std::result::Result<(ObjectLabel, LabelColumns), String> {
    let tokens: Vec<&str> = line.split_whitespace().collect();
    let (columns, offset) = match tokens.len() {
        15 => (LabelColumns::KittiObject, 0),
        16 => (LabelColumns::TrackingGt, 0),
        17 => (LabelColumns::Ab3dmot, 1),
        n => {
            return Err(format!(
                "label line has {n} columns, expected 16 (VoD tracking), 17 (AB3DMOT) or 15 (KITTI objects)"
            ));
        }
    };
    let number = |i: usize| -> std::result::Result<f64, String> {
        let v: f64 = tokens[i]
            .parse()
            .map_err(|_| format!("column {} is not a number: {:?}", i + 1, tokens[i]))?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(format!("column {} is not finite: {:?}", i + 1, tokens[i]))
        }
    };
    let kitti = columns == LabelColumns::KittiObject;
    let track = if kitti { -1.0 } else { number(1)? };
    if track.fract() != 0.0 {
        return Err(format!("track id (column 2) is not an integer: {:?}", tokens[1]));
    }
    let n = |k: usize| number(k + offset);
    let label = ObjectLabel {
        class: ObjectClass::from_name(tokens[0]),
        track_id: track as i64,
        truncated: match columns {
            LabelColumns::Ab3dmot => number(2)?,
            LabelColumns::KittiObject => number(1)?,
            LabelColumns::TrackingGt => 0.0,
        },
        occluded: n(2)?,
        alpha: n(3)?,
        bbox: [n(4)?, n(5)?, n(6)?, n(7)?],
        h: n(8)?,
        w: n(9)?,
        l: n(10)?,
        location: [n(11)?, n(12)?, n(13)?],
        rotation_y: n(14)?,
        score: if kitti { 1.0 } else { n(15)? },
    };
    if label.h < 0.0 || label.w < 0.0 || label.l < 0.0 {
        return Err(format!("negative box size h={} w={} l={}", label.h, label.w, label.l));
    }
    Ok((label, columns))
}

/// Reads a label file (either layout, blank lines skipped). Unknown class names are kept and
/// warned about once per file.
pub fn read_labels(path: &Path) -> Result<Vec<ObjectLabel>> {
    let text = read_text(path)?;
    let mut labels = Vec::new();
    let mut unknown = BTreeSet::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let (label, _) = parse_label_line(line).map_err(|m| VodError::line(path, i + 1, m))?;
        if let ObjectClass::Other(name) = &label.class
            && unknown.insert(name.clone())
        {
            tracing::warn!(
                "{}:{}: unknown class {name:?}, kept as foreground",
                path.display(),
                i + 1
            );
        }
        labels.push(label);
    }
    Ok(labels)
}

/// Writes a label file in the given layout.
pub fn write_labels(path: &Path, labels: &[ObjectLabel], columns: LabelColumns) -> Result<()> {
    let mut text = String::new();
    for label in labels {
        text.push_str(&label.to_line(columns));
        text.push('\n');
    }
    write_atomic(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    const GT: &str = "bicycle 1757 1 -0.515 1692.86 873.01 1935.0 1064.73 0.996 0.458 1.737 5.230 2.477 8.676 0.0274 1";
    const AB3DMOT: &str =
        "Cyclist 5339 -1.00 -1 -0.18 1238.34 904.49 825.52 1346.93 1.69 0.55 1.55 -11.90 1.68 2.16 -1.04 0.27";

    #[test]
    fn parses_kitti_object_lines_and_writes_them_back() {
        let line = "Car 0.00 1 0.0 512.3 400.1 600.8 470.2 1.52 1.80 4.30 -3.10 1.60 22.40 0.05";
        let (label, cols) = parse_label_line(line).unwrap();
        assert_eq!(cols, LabelColumns::KittiObject);
        assert_eq!(
            (label.class.clone(), label.track_id, label.score),
            (ObjectClass::Car, -1, 1.0)
        );
        assert_eq!((label.truncated, label.occluded, label.rotation_y), (0.0, 1.0, 0.05));
        assert_eq!(label.location, [-3.10, 1.60, 22.40]);
        assert_eq!(
            parse_label_line(&label.to_line(LabelColumns::KittiObject)).unwrap(),
            (label, cols)
        );
        let short = parse_label_line("Car 0 1 0 1 2 3 4 1 1 1 0 0 0").unwrap_err();
        assert!(short.contains("14 columns"), "{short}");
    }

    #[test]
    fn parses_both_layouts() {
        let (gt, cols) = parse_label_line(GT).unwrap();
        assert_eq!(cols, LabelColumns::TrackingGt);
        assert_eq!(gt.class, ObjectClass::Bicycle);
        assert_eq!(gt.track_id, 1757);
        assert_eq!((gt.h, gt.w, gt.l), (0.996, 0.458, 1.737));
        assert_eq!(gt.location, [5.230, 2.477, 8.676]);
        assert_eq!(gt.score, 1.0);
        let (tr, cols) = parse_label_line(AB3DMOT).unwrap();
        assert_eq!(cols, LabelColumns::Ab3dmot);
        assert_eq!(tr.track_id, 5339);
        assert_eq!(tr.truncated, -1.0);
        assert_eq!(tr.rotation_y, -1.04);
        assert_eq!(tr.score, 0.27);
        for (label, cols) in [(gt, LabelColumns::TrackingGt), (tr, cols)] {
            assert_eq!(parse_label_line(&label.to_line(cols)).unwrap(), (label, cols));
        }
    }

    #[test]
    fn wrong_column_count_names_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("00042.txt");
        std::fs::write(&path, format!("{GT}\nCar 1 2 3\n")).unwrap();
        let err = read_labels(&path).unwrap_err().to_string();
        assert!(err.contains("00042.txt:2") && err.contains("4 columns"), "{err}");
        std::fs::write(&path, GT.replace("1757", "17.5")).unwrap();
        assert!(read_labels(&path).unwrap_err().to_string().contains("track id"));
        std::fs::write(&path, GT.replace("0.996", "nan")).unwrap();
        assert!(read_labels(&path).unwrap_err().to_string().contains("not finite"));
    }

    #[test]
    fn unknown_class_is_kept() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("u.txt");
        std::fs::write(&path, GT.replace("bicycle", "hoverboard")).unwrap();
        let labels = read_labels(&path).unwrap();
        assert_eq!(labels[0].class, ObjectClass::Other("hoverboard".into()));
        assert_eq!(labels[0].class.name(), "hoverboard");
    }
}
