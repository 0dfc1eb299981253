//! OpenSceneFlow's HDF5 layout (the data-processing scripts of the KTH-RPL/OpenSceneFlow
//! toolkit): per scene one `.h5` file, per frame one group holding
//!
//! | key | dtype, shape | here |
//! | --- | --- | --- |
//! | `lidar` | f32 [N, 3] | the frame's **radar** points (x y z, its own radar frame) |
//! | `pose` | f32 [4, 4] | world ← radar of this frame, chained from the recorded ego motion (identity at the scene's first frame) |
//! | `ground_mask` | bool [N] | all false (radar returns are not split into ground) |
//! | `ego_motion` | f32 [4, 4] | this frame's radar → the next frame's (`radar2_from_radar1`) |
//! | `flow` | f32 [N, 3] | ground truth: point + flow = its position in the next frame's radar coordinates |
//! | `flow_is_valid` | bool [N] | true where `flow` holds ground truth |
//! | `flow_category_indices` | u8 [N] | `gt_class` (cmflow's classes, named in the file's `flow_categories` attribute) |
//! | `rcs`, `v_r` | f32 [N] | the radar's own features: RCS (dBsm) and radial velocity (m/s) |
//!
//! The last frame of a scene has no flow keys, as in OpenSceneFlow. Booleans are HDF5
//! enumerations `{FALSE = 0, TRUE = 1}` over int8, which is how h5py stores `np.bool_`.

use std::path::{Path, PathBuf};

use cmflow_geometry::Transform3;
use cmflow_samples::{Sample, SampleStore};
use cmflow_supervision::FlowClass;
use cmflow_vod::{Split, write_atomic};
use hdf5_pure::{AttrValue, Datatype, EnumTypeBuilder, FileBuilder, GroupBuilder, make_i8_type};

use crate::ExportError;

/// What an export wrote.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ExportReport {
    /// The scene files, in order.
    pub files: Vec<PathBuf>,
    /// Frame groups written (a scene of k pairs has k + 1).
    pub frames: usize,
    /// Frame pairs (groups with flow keys).
    pub pairs: usize,
}

/// Writes every sample of `splits` in `store` to `out/<split>/<scene>.h5`. A scene is a run of
/// consecutive pairs of one clip (a pair skipped by `prepare` starts a new scene, as the pose
/// chain breaks there): `<clip>.h5`, then `<clip>_2.h5`, …
pub fn export_opensceneflow(store: &Path, out: &Path, splits: &[Split]) -> Result<ExportReport, ExportError> {
    let mut report = ExportReport::default();
    let reader = SampleStore::new(store);
    for &split in splits {
        let samples = reader.load_split(split, None)?;
        if samples.is_empty() {
            return Err(ExportError::EmptySplit {
                path: store.to_owned(),
                split,
            });
        }
        let dir = out.join(split.to_string());
        let mut names_used: Vec<String> = Vec::new();
        for scene in scenes(&samples) {
            let name = scene_name(&scene[0].info.clip, &mut names_used);
            let path = dir.join(format!("{name}.h5"));
            let bytes = scene_file(scene, store).map_err(|e| match e {
                SceneError::Hdf5(message) => ExportError::Hdf5 {
                    path: path.clone(),
                    message,
                },
                SceneError::Export(e) => e,
            })?;
            write_atomic(&path, &bytes)?;
            tracing::info!("{}: {} frames", path.display(), scene.len() + 1);
            report.frames += scene.len() + 1;
            report.pairs += scene.len();
            report.files.push(path);
        }
    }
    Ok(report)
}

/// Runs of samples whose frames chain (`frame2` of one is `frame1` of the next, same clip).
fn scenes(samples: &[Sample]) -> Vec<&[Sample]> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..=samples.len() {
        let breaks = i == samples.len()
            || samples[i].info.clip != samples[i - 1].info.clip
            || samples[i].info.frame1 != samples[i - 1].info.frame2;
        if breaks {
            out.push(&samples[start..i]);
            start = i;
        }
    }
    out
}

/// `clip` (with `/` replaced), then `clip_2`, `clip_3`, … for its later scenes.
fn scene_name(clip: &str, used: &mut Vec<String>) -> String {
    let base = clip.replace('/', "_");
    let count = used.iter().filter(|u| **u == base).count();
    used.push(base.clone());
    if count == 0 {
        base
    } else {
        format!("{base}_{}", count + 1)
    }
}

enum SceneError {
    Hdf5(String),
    Export(ExportError),
}

impl From<hdf5_pure::FormatError> for SceneError {
    fn from(e: hdf5_pure::FormatError) -> Self {
        Self::Hdf5(e.to_string())
    }
}

impl From<hdf5_pure::Error> for SceneError {
    fn from(e: hdf5_pure::Error) -> Self {
        Self::Hdf5(e.to_string())
    }
}

/// h5py's boolean: an enumeration `{FALSE = 0, TRUE = 1}` over a signed 8-bit integer.
fn bool_type() -> Result<Datatype, SceneError> {
    Ok(EnumTypeBuilder::with_base(make_i8_type())
        .value("FALSE", 0)
        .value("TRUE", 1)
        .build()?)
}

/// The bytes of one scene file.
fn scene_file(scene: &[Sample], store: &Path) -> Result<Vec<u8>, SceneError> {
    let boolean = bool_type()?;
    let mut file = FileBuilder::new();
    let classes: Vec<String> = FlowClass::ALL
        .iter()
        .map(|c| format!("{} {}", *c as u8, c.name()))
        .collect();
    file.set_attr("flow_categories", AttrValue::String(classes.join(", ")));
    file.set_attr("sensor", AttrValue::String("radar (lidar holds its points)".into()));
    file.set_attr("source_store", AttrValue::String(store.display().to_string()));
    let mut world_from_radar = Transform3::identity();
    for sample in scene {
        let ego = Transform3::from_row_major_f32(&sample.radar2_from_radar1).map_err(|e| {
            SceneError::Export(ExportError::Transform {
                sample: sample.info.id.clone(),
                message: e.to_string(),
            })
        })?;
        let mut group = file.create_group(&sample.info.frame1.to_string());
        write_cloud(&mut group, &sample.pc1, &world_from_radar, &boolean);
        group.set_attr("dt", AttrValue::F64(sample.info.dt));
        group
            .create_dataset("ego_motion")
            .with_f32_data(&sample.radar2_from_radar1)
            .with_shape(&[4, 4]);
        if let Some(flow) = &sample.gt_flow {
            group
                .create_dataset("flow")
                .with_f32_data(&flatten(flow))
                .with_shape(&[flow.len() as u64, 3]);
            group
                .create_dataset("flow_is_valid")
                .with_enum_u8_data(boolean.clone(), &vec![1; flow.len()]);
            if let Some(classes) = &sample.gt_class {
                group.create_dataset("flow_category_indices").with_u8_data(classes);
            }
        }
        file.add_group(group.finish());
        world_from_radar = world_from_radar * ego.inverse();
    }
    // The scene's last frame: frame 2 of its last pair, points only.
    if let Some(last) = scene.last() {
        let mut group = file.create_group(&last.info.frame2.to_string());
        write_cloud(&mut group, &last.pc2, &world_from_radar, &boolean);
        file.add_group(group.finish());
    }
    Ok(file.finish()?)
}

/// The keys every frame has: `lidar`, `rcs`, `v_r`, `pose`, `ground_mask`.
fn write_cloud(group: &mut GroupBuilder, cloud: &[[f32; 5]], pose: &Transform3, boolean: &Datatype) {
    let n = cloud.len() as u64;
    let xyz: Vec<f32> = cloud.iter().flat_map(|p| [p[0], p[1], p[2]]).collect();
    group.create_dataset("lidar").with_f32_data(&xyz).with_shape(&[n, 3]);
    group
        .create_dataset("rcs")
        .with_f32_data(&cloud.iter().map(|p| p[3]).collect::<Vec<_>>());
    group
        .create_dataset("v_r")
        .with_f32_data(&cloud.iter().map(|p| p[4]).collect::<Vec<_>>());
    let pose_f32: Vec<f32> = pose.to_row_major().iter().map(|v| *v as f32).collect();
    group
        .create_dataset("pose")
        .with_f32_data(&pose_f32)
        .with_shape(&[4, 4]);
    group
        .create_dataset("ground_mask")
        .with_enum_u8_data(boolean.clone(), &vec![0; cloud.len()]);
}

fn flatten(rows: &[[f32; 3]]) -> Vec<f32> {
    rows.iter().flatten().copied().collect()
}
