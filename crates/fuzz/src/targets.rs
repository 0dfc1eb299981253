//! The readers under test, each with its seed files and the call that reads one input.
//!
//! Seeds are real files from the shared VoD example (radar and LiDAR scans, calibs, poses,
//! labels, camera images, AB3DMOT `label_track_pre` tracks) where present, and files written by
//! the crates' own writers: a fixture VoD layout run through `prepare` (sample `.safetensors`,
//! `manifest.json`, split file), `.flo` and KITTI PNG flow, a trained-one-step checkpoint and its
//! optimiser state, predictions, and every TOML / JSON config serialised from its defaults.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::optim::{AdamConfig, GradientsParams};
use cmflow_geometry::{CameraBox, Vec3};
use cmflow_nn::train::checkpoint;
use cmflow_nn::train::{EpochLog, TrainConfig};
use cmflow_nn::{Device, ForwardOptions, ModelConfig, ModelKind, Network, SizePreset};
use cmflow_optflow::FlowParams;
use cmflow_samples::{PrepareConfig, PrepareOptions, Sample, SampleStore};
use cmflow_sim::{Preset, SimConfig};
use cmflow_tracker::{ReadOptions, TrackedBox, TrackerConfig, VOD_IMAGE_SIZE};
use cmflow_vod::{ClipSet, FlowField, ObjectClass, Split, VodLayout};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::mutate::Format;

/// What one call of a reader returned: `Ok` or its error message.
pub type ReadResult = Result<(), String>;

/// A reader call: the input's path (already written) and its bytes.
pub type ReadFn = Box<dyn FnMut(&Path, &[u8]) -> ReadResult>;

/// A trained-one-step network and its saved files.
struct NetSeeds {
    /// A freshly initialised network of the same configuration, to load into.
    fresh: Network,
    checkpoint: Vec<u8>,
    optimizer: Vec<u8>,
}

/// One reader under test.
pub struct Target {
    /// Short name (`--reader NAME`).
    pub name: &'static str,
    /// The function(s) called.
    pub calls: &'static str,
    /// File name (relative to the scratch folder) the input is written to.
    pub file: &'static str,
    pub format: Format,
    /// Seed files and their weights (a heavier seed is picked more often).
    pub seeds: Vec<(Vec<u8>, u32)>,
    /// Errors must name the file (path readers; byte decoders leave that to their caller).
    pub names_file: bool,
    /// A single allocation above `max(ALLOC_FLOOR, alloc_ratio × input length)` is flagged.
    pub alloc_ratio: usize,
    /// Reads the input, which is already written to `path`.
    pub read: ReadFn,
}

/// Allocations up to this size are never flagged (fixed-size buffers, decoder tables).
pub const ALLOC_FLOOR: usize = 64 << 20;

/// The reader names, in table order.
pub const NAMES: &[&str] = &[
    "radar_bin",
    "lidar_bin",
    "tj4d_bin",
    "tj4d_image_set",
    "point_file_npy",
    "calib",
    "pose_json",
    "labels",
    "timestamps",
    "split_toml",
    "kitti_tracking",
    "kitti_detection",
    "ab3dmot_csv",
    "flo",
    "kitti_png",
    "image_jpeg",
    "image_png",
    "sample",
    "manifest",
    "prediction",
    "checkpoint",
    "optimizer",
    "train_config_json",
    "metrics_jsonl",
    "sim_toml",
    "prepare_toml",
    "tracker_toml",
    "flow_params_toml",
    "train_toml",
    "study_plan_toml",
    "findings_toml",
];

/// The shared data folder (`$CMFLOW_SHARED`, else `shared` beside the workspace root);
/// `None` when absent (the simulated seeds are used alone).
pub fn shared_dir() -> Option<PathBuf> {
    cmflow_vod::testing::find_shared_dir()
}

/// A scratch folder for the inputs: in `/dev/shm` where there is one (the harness rewrites one
/// file per input), else the system temporary folder.
pub fn scratch_dir() -> std::io::Result<tempfile::TempDir> {
    let shm = Path::new("/dev/shm");
    if shm.is_dir()
        && let Ok(dir) = tempfile::Builder::new().prefix("cmflow-fuzz").tempdir_in(shm)
    {
        return Ok(dir);
    }
    tempfile::tempdir()
}

/// Files the seeds come from, built on first use.
pub struct SeedBank {
    shared: Option<PathBuf>,
    work: tempfile::TempDir,
    fixture: Option<PathBuf>,
    net: Option<NetSeeds>,
}

fn read_dir_files(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|it| {
            it.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == ext))
                .collect()
        })
        .unwrap_or_default();
    out.sort();
    out
}

fn read_all(paths: &[PathBuf]) -> Vec<Vec<u8>> {
    paths.iter().filter_map(|p| std::fs::read(p).ok()).collect()
}

fn weighted(files: Vec<Vec<u8>>, weight: u32) -> Vec<(Vec<u8>, u32)> {
    files.into_iter().map(|f| (f, weight)).collect()
}

fn toml_of<T: serde::Serialize>(value: &T) -> Vec<u8> {
    toml::to_string(value).unwrap_or_default().into_bytes()
}

fn text_file(path: &Path) -> Result<String, String> {
    std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))
}

impl SeedBank {
    pub fn new() -> std::io::Result<Self> {
        Ok(Self {
            shared: shared_dir(),
            work: tempfile::tempdir()?,
            fixture: None,
            net: None,
        })
    }

    /// Whether real files from the shared data folder are used.
    pub fn has_shared(&self) -> bool {
        self.shared.is_some()
    }

    fn example(&self, sub: &str, ext: &str) -> Vec<Vec<u8>> {
        match &self.shared {
            Some(s) => read_all(&read_dir_files(&s.join("data/vod-example").join(sub), ext)),
            None => Vec::new(),
        }
    }

    fn cmflow_data(&self, rel: &str) -> Option<Vec<u8>> {
        std::fs::read(self.shared.as_ref()?.join("data/vod-cmflow").join(rel)).ok()
    }

    /// A fixture VoD layout (6 frames) run through `prepare`: a val and a test split.
    fn fixture(&mut self) -> Result<PathBuf, String> {
        if let Some(f) = &self.fixture {
            return Ok(f.clone());
        }
        let root = self.work.path().join("vod");
        let store = self.work.path().join("store");
        let frames = cmflow_samples::fixture::drive(0, 6, 3, 120, 5);
        cmflow_samples::fixture::write_layout(&root, &frames, false).map_err(|e| e.to_string())?;
        let clips = cmflow_samples::fixture::split_file(&root, &[("a", 0, 2, "val"), ("b", 3, 5, "test")])?;
        let times: BTreeMap<u32, f64> = (0..6).map(|f| (f, 1000.0 + 0.1 * f64::from(f))).collect();
        cmflow_vod::write_timestamps(&VodLayout::new(&root).timestamps(), &times).map_err(|e| e.to_string())?;
        let options = PrepareOptions {
            root: root.clone(),
            store: store.clone(),
            splits: vec![Split::Val, Split::Test],
            clips,
            tracks: None,
            flow: None,
            config: PrepareConfig {
                image_size: Some([1936, 1216]),
                ..PrepareConfig::default()
            },
        };
        cmflow_samples::prepare(&options, &|_| {}).map_err(|e| e.to_string())?;
        self.fixture = Some(self.work.path().to_owned());
        Ok(self.work.path().to_owned())
    }

    fn fixture_files(&mut self, sub: &str, ext: &str) -> Result<Vec<Vec<u8>>, String> {
        let dir = self.fixture()?.join(sub);
        Ok(read_all(&read_dir_files(&dir, ext)))
    }

    /// A small CMFlow network after one Adam step, its checkpoint and optimiser state.
    fn net(&mut self) -> Result<&NetSeeds, String> {
        if self.net.is_none() {
            let cfg = ModelConfig::new(ModelKind::Cmflow, SizePreset::Small);
            let ad = Device::flex().autodiff();
            let net = cfg.init(1, &ad);
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            let c1 = cmflow_nn::bench::random_cloud(&mut rng, 24);
            let c2 = cmflow_nn::bench::random_cloud(&mut rng, 20);
            let x = cmflow_nn::batch::pair_input(&[&c1], &[&c2], &[0.1], &cfg.neighbor_spec(), &ad)
                .map_err(|e| e.to_string())?;
            let out = net.forward(&cfg, &x, &ForwardOptions::default());
            let grads = GradientsParams::from_grads(out.flow.square().mean().backward(), &net);
            let mut optim = AdamConfig::new().init();
            let net = optim.step(1e-2, net, grads);
            let dir = self.work.path().join("net");
            std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
            let ck = dir.join("m.safetensors");
            checkpoint::save(&net, &ck).map_err(|e| e.to_string())?;
            let op = dir.join("m.optim.bpk");
            checkpoint::save_optimizer(&optim, &op).map_err(|e| e.to_string())?;
            let bytes = |p: &Path| std::fs::read(p).map_err(|e| e.to_string());
            let plain = cfg.init(2, &Device::flex());
            self.net = Some(NetSeeds {
                fresh: plain,
                checkpoint: bytes(&ck)?,
                optimizer: bytes(&op)?,
            });
        }
        self.net.as_ref().ok_or_else(|| "no network".to_owned())
    }

    fn samples(&mut self) -> Result<Vec<Vec<u8>>, String> {
        let mut out = self.fixture_files("store/test/b", "safetensors")?;
        out.extend(self.fixture_files("store/val/a", "safetensors")?);
        // One with every optional key.
        let first = out.first().ok_or("prepare wrote no samples")?;
        let mut s = Sample::from_bytes(first)?;
        let n = s.pc1.len();
        s.fg_mask = Some(vec![1; n]);
        s.fg_flow = Some(vec![[0.5, 0.0, -0.25]; n]);
        s.fg_score = Some(vec![0.75; n]);
        s.gt_fg = Some(vec![0; n]);
        s.radar_uv = Some(vec![[100.0, 200.0]; n]);
        s.opt_flow = Some(vec![[1.0, -2.0]; n]);
        s.opt_valid = Some(vec![1; n]);
        s.gt_static = Some(vec![1; n]);
        s.gt_flow = Some(vec![[0.1, 0.2, 0.3]; n]);
        out.push(s.to_bytes()?);
        Ok(out)
    }
}

fn path_target(
    name: &'static str,
    calls: &'static str,
    file: &'static str,
    format: Format,
    seeds: Vec<(Vec<u8>, u32)>,
    read: impl FnMut(&Path) -> ReadResult + 'static,
) -> Target {
    let mut read = read;
    Target {
        name,
        calls,
        file,
        format,
        seeds,
        names_file: true,
        alloc_ratio: 64,
        read: Box::new(move |p, _| read(p)),
    }
}

/// A float32 `.npy` of 8 points × 5 columns, as numpy writes it.
fn npy_seed() -> Vec<u8> {
    let data: Vec<u8> = (0..40).flat_map(|i| (i as f32 * 0.5).to_le_bytes()).collect();
    cmflow_vod::testing::npy_bytes("<f4", (8, 5), &data)
}

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

fn kitti_tracking_seed() -> Result<Vec<u8>, String> {
    let dir = tempfile::tempdir().map_err(err)?;
    let path = dir.path().join("0000.txt");
    let boxed = |id: u64, x: f64, class: ObjectClass| TrackedBox {
        id,
        class,
        camera_box: CameraBox {
            h: 1.5,
            w: 1.8,
            l: 4.2,
            location: Vec3::new(x, 1.6, 15.0 + x),
            rotation_y: 0.3 * x,
        },
        score: 0.9,
        velocity: Vec3::zeros(),
    };
    let frames = vec![
        (
            0,
            vec![boxed(1, 1.0, ObjectClass::Car), boxed(2, -3.0, ObjectClass::Pedestrian)],
        ),
        (1, vec![boxed(1, 1.5, ObjectClass::Car)]),
        (3, vec![boxed(4, 2.0, ObjectClass::Cyclist)]),
    ];
    let calib = cmflow_vod::rig::lidar_calibration();
    cmflow_tracker::write_kitti_tracking(&path, &frames, Some(&calib), VOD_IMAGE_SIZE).map_err(err)?;
    std::fs::read(&path).map_err(err)
}

fn flow_field(w: u32, h: u32) -> FlowField {
    FlowField {
        width: w,
        height: h,
        data: (0..w * h * 2).map(|i| (i % 17) as f32 * 0.75 - 6.0).collect(),
    }
}

fn encode_png(img: image::DynamicImage) -> Result<Vec<u8>, String> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png).map_err(err)?;
    Ok(bytes.into_inner())
}

fn encode_jpeg(img: &image::DynamicImage, quality: u8) -> Result<Vec<u8>, String> {
    let mut bytes = Vec::new();
    let rgb = img.to_rgb8();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality)
        .encode(rgb.as_raw(), rgb.width(), rgb.height(), image::ExtendedColorType::Rgb8)
        .map_err(err)?;
    Ok(bytes)
}

/// Builds the target `name`.
pub fn build(name: &str, bank: &mut SeedBank) -> Result<Target, String> {
    Ok(match name {
        "radar_bin" => {
            let mut seeds = weighted(bank.example("radar/training/velodyne", "bin"), 4);
            seeds.extend(weighted(bank.fixture_files("vod/radar/training/velodyne", "bin")?, 2));
            path_target(
                "radar_bin",
                "cmflow_vod::read_radar_bin",
                "00001.bin",
                Format::F32Records(7),
                seeds,
                |p| cmflow_vod::read_radar_bin(p).map(drop).map_err(err),
            )
        }
        "tj4d_bin" => {
            let points: Vec<f32> = (0..64).map(|i| (i as f32 * 0.37).sin() * 20.0).collect();
            let seed: Vec<u8> = points.iter().flat_map(|v| v.to_le_bytes()).collect();
            path_target(
                "tj4d_bin",
                "cmflow_vod::tj4d::read_tj4d_radar",
                "070070.bin",
                Format::F32Records(8),
                vec![(seed, 1)],
                |p| cmflow_vod::tj4d::read_tj4d_radar(p).map(drop).map_err(err),
            )
        }
        "tj4d_image_set" => path_target(
            "tj4d_image_set",
            "cmflow_vod::tj4d::read_image_set",
            "train.txt",
            Format::Text,
            vec![(b"070070\n070071\n070072\n\n070110\n".to_vec(), 1)],
            |p| cmflow_vod::tj4d::read_image_set(p).map(drop).map_err(err),
        ),
        "point_file_npy" => {
            let columns: cmflow_vod::PointColumns = "x,y,z,v_r,rcs".parse().map_err(err)?;
            path_target(
                "point_file_npy",
                "cmflow_vod::read_point_file (.npy)",
                "points.npy",
                Format::Binary,
                vec![(npy_seed(), 1)],
                move |p| cmflow_vod::read_point_file(p, &columns).map(drop).map_err(err),
            )
        }
        "lidar_bin" => {
            let full = bank.example("lidar/training/velodyne", "bin");
            let mut seeds: Vec<(Vec<u8>, u32)> = full
                .iter()
                .map(|f| (f[..f.len().min(16 * 2048)].to_vec(), 40))
                .collect();
            seeds.extend(weighted(full, 1));
            seeds.push((vec![0u8; 16 * 8], 4));
            path_target(
                "lidar_bin",
                "cmflow_vod::read_lidar_bin",
                "00001.bin",
                Format::F32Records(4),
                seeds,
                |p| cmflow_vod::read_lidar_bin(p).map(drop).map_err(err),
            )
        }
        "calib" => {
            let mut seeds = weighted(bank.example("lidar/training/calib", "txt"), 1);
            seeds.extend(weighted(bank.example("radar/training/calib", "txt"), 1));
            seeds.extend(bank.cmflow_data("vod_lidar_calib.txt").map(|f| (f, 1)));
            seeds.extend(bank.cmflow_data("vod_radar_calib.txt").map(|f| (f, 1)));
            seeds.extend(weighted(bank.fixture_files("vod/radar/training/calib", "txt")?, 1));
            path_target(
                "calib",
                "cmflow_vod::read_calib",
                "00001.txt",
                Format::Text,
                seeds,
                |p| cmflow_vod::read_calib(p).map(drop).map_err(err),
            )
        }
        "pose_json" => {
            let mut seeds = weighted(bank.example("lidar/training/pose", "json"), 1);
            seeds.extend(weighted(bank.example("radar/training/pose", "json"), 1));
            // The fixture writes poses where the VoD layout reads them (`lidar/training/pose`):
            // the only seeds on a clone without the shared data folder.
            seeds.extend(weighted(bank.fixture_files("vod/lidar/training/pose", "json")?, 1));
            path_target(
                "pose_json",
                "cmflow_vod::read_pose",
                "00001.json",
                Format::Text,
                seeds,
                |p| cmflow_vod::read_pose(p).map(drop).map_err(err),
            )
        }
        "labels" => {
            let mut seeds = weighted(bank.example("lidar/training/label_2", "txt"), 2);
            seeds.extend(weighted(bank.fixture_files("vod/lidar/training/label_2", "txt")?, 1));
            if let Some(s) = &bank.shared {
                let dir = s.join("data/vod-cmflow/label_track_pre/delft_1");
                let files = read_all(&read_dir_files(&dir, "txt"));
                seeds.extend(weighted(
                    files.into_iter().filter(|f| !f.is_empty()).take(4).collect(),
                    2,
                ));
            }
            path_target(
                "labels",
                "cmflow_vod::read_labels (16 and 17 columns)",
                "00001.txt",
                Format::Text,
                seeds,
                |p| cmflow_vod::read_labels(p).map(drop).map_err(err),
            )
        }
        "timestamps" => {
            let root = bank.fixture()?;
            let seeds = vec![(
                std::fs::read(VodLayout::new(root.join("vod")).timestamps()).map_err(err)?,
                1,
            )];
            path_target(
                "timestamps",
                "cmflow_vod::read_timestamps",
                "timestamps.txt",
                Format::Text,
                seeds,
                |p| cmflow_vod::read_timestamps(p).map(drop).map_err(err),
            )
        }
        "split_toml" => {
            let root = bank.fixture()?;
            let mut seeds = vec![(std::fs::read(root.join("vod/splits.toml")).map_err(err)?, 2)];
            seeds.push((cmflow_vod::builtin_cmflow_clips().to_toml().into_bytes(), 1));
            path_target(
                "split_toml",
                "cmflow_vod::ClipSet::read",
                "splits.toml",
                Format::Text,
                seeds,
                |p| ClipSet::read(p).map(drop).map_err(err),
            )
        }
        "kitti_tracking" => {
            let seeds = vec![(kitti_tracking_seed()?, 1)];
            path_target(
                "kitti_tracking",
                "cmflow_tracker::read_kitti_tracking",
                "0000.txt",
                Format::Text,
                seeds,
                |p| cmflow_tracker::read_kitti_tracking(p).map(drop).map_err(err),
            )
        }
        "kitti_detection" => {
            // KITTI object labels with a score: the 16-column label files minus the track id.
            let mut seeds = vec![(
                b"Car 0.00 0 -1.57 600.0 170.0 650.0 210.0 1.50 1.80 4.00 1.00 1.70 20.00 -1.52 0.93\n\
                  Pedestrian 0.5 1 0.2 1 2 3 4 1.7 0.6 0.8 -2.0 1.6 9.0 0.1\n\
                  DontCare -1 -1 -10 1 2 3 4 -1 -1 -1 -1000 -1000 -1000 -10 0\n"
                    .to_vec(),
                2,
            )];
            seeds.extend(weighted(bank.example("lidar/training/label_2", "txt"), 1));
            let opts = ReadOptions::default();
            path_target(
                "kitti_detection",
                "cmflow_tracker::read_kitti_detection_file",
                "00001.txt",
                Format::Text,
                seeds,
                move |p| {
                    cmflow_tracker::read_kitti_detection_file(p, &opts)
                        .map(drop)
                        .map_err(err)
                },
            )
        }
        "ab3dmot_csv" => {
            let seeds = vec![(
                b"0,2,296.5,161.6,455.2,292.0,8.4,2.0,1.8,4.4,-4.6,1.9,13.5,1.9,1.6\n\
                  0,1,100.0,120.0,140.0,260.0,3.1,1.7,0.6,0.8,2.0,1.6,9.0,0.0,0.0\n\
                  3,3,0,0,1,1,-3.2,1.7,0.6,0.8,2.0,1.6,9.0,0.0,0.0\n\
                  7,2,10,20,30,40,0.5,1.5,1.7,4.1,-1.0,1.6,30.0,-2.9,3.1\n"
                    .to_vec(),
                1,
            )];
            let opts = ReadOptions::default();
            // Then what `cmflow track` does with it: one entry per frame of first..=last.
            path_target(
                "ab3dmot_csv",
                "cmflow_tracker::read_ab3dmot_detections + frame_range/dense",
                "0001.txt",
                Format::Text,
                seeds,
                move |p| {
                    let set = cmflow_tracker::read_ab3dmot_detections(p, &opts).map_err(err)?;
                    let frames = set.frame_range();
                    drop(set.dense(&frames));
                    Ok(())
                },
            )
        }
        "flo" => {
            let dir = tempfile::tempdir().map_err(err)?;
            let mut seeds = Vec::new();
            for (w, h) in [(3u32, 2u32), (16, 9), (1, 1), (40, 30)] {
                let p = dir.path().join("s.flo");
                cmflow_vod::write_flo(&p, &flow_field(w, h)).map_err(err)?;
                seeds.push((std::fs::read(&p).map_err(err)?, 1));
            }
            path_target(
                "flo",
                "cmflow_optflow::read_flow_any (.flo → cmflow_vod::read_flo)",
                "flow.flo",
                Format::Flo,
                seeds,
                |p| cmflow_optflow::read_flow_any(p).map(drop).map_err(err),
            )
        }
        "kitti_png" => {
            let dir = tempfile::tempdir().map_err(err)?;
            let mut seeds = Vec::new();
            for (w, h) in [(8u32, 5u32), (31, 17), (2, 1)] {
                let p = dir.path().join("s.png");
                let flow = flow_field(w, h);
                let valid: Vec<bool> = (0..w * h).map(|i| i % 5 != 0).collect();
                cmflow_optflow::write_kitti_png(&p, &flow, Some(&valid)).map_err(err)?;
                seeds.push((std::fs::read(&p).map_err(err)?, 3));
            }
            // Not 16-bit RGB: must be refused cleanly.
            seeds.push((encode_png(image::DynamicImage::new_rgb8(4, 4))?, 1));
            let mut t = path_target(
                "kitti_png",
                "cmflow_optflow::read_flow_any (.png → read_kitti_png)",
                "flow.png",
                Format::Png,
                seeds,
                |p| cmflow_optflow::read_flow_any(p).map(drop).map_err(err),
            );
            t.alloc_ratio = PNG_RATIO;
            t
        }
        "image_jpeg" | "image_png" => {
            let real = bank.example("lidar/training/image_2", "jpg");
            let mut seeds = Vec::new();
            let png = name == "image_png";
            for bytes in real.iter().take(2) {
                let img = image::load_from_memory(bytes).map_err(err)?;
                let small = img.resize(64, 40, image::imageops::FilterType::Triangle);
                let tiny = img.resize(16, 10, image::imageops::FilterType::Triangle);
                if png {
                    seeds.push((encode_png(small.clone())?, 8));
                    seeds.push((encode_png(image::DynamicImage::ImageLuma16(tiny.to_luma16()))?, 8));
                    seeds.push((encode_png(image::DynamicImage::ImageRgba8(tiny.to_rgba8()))?, 4));
                } else {
                    seeds.push((encode_jpeg(&small, 80)?, 8));
                    seeds.push((encode_jpeg(&tiny, 30)?, 8));
                }
            }
            if png {
                seeds.push((encode_png(image::DynamicImage::new_luma8(5, 3))?, 2));
                seeds.push((encode_png(image::DynamicImage::new_rgb16(7, 2))?, 2));
            } else {
                seeds.push((encode_jpeg(&image::DynamicImage::new_rgb8(24, 16), 50)?, 2));
                // The camera images themselves, rarely (a full-size decode takes tens of ms).
                seeds.extend(weighted(real, 1).into_iter().take(1));
            }
            let mut t = path_target(
                if png { "image_png" } else { "image_jpeg" },
                "cmflow_optflow::load_gray + cmflow_vod::image_size",
                if png { "00001.png" } else { "00001.jpg" },
                if png { Format::Png } else { Format::Jpeg },
                seeds,
                |p| {
                    cmflow_vod::image_size(p).map_err(err)?;
                    cmflow_optflow::load_gray(p).map(drop).map_err(err)
                },
            );
            t.alloc_ratio = if png { PNG_RATIO } else { JPEG_RATIO };
            t
        }
        "sample" => {
            let seeds = weighted(bank.samples()?, 1);
            path_target(
                "sample",
                "cmflow_samples::Sample::read",
                "b/00003_00004.safetensors",
                Format::Safetensors,
                seeds,
                |p| Sample::read(p).map(drop).map_err(err),
            )
        }
        "manifest" => {
            let mut seeds = bank.fixture_files("store/test", "json")?;
            seeds.extend(bank.fixture_files("store/val", "json")?);
            // The store reads `<root>/test/manifest.json`; the harness writes the input there.
            path_target(
                "manifest",
                "cmflow_samples::SampleStore::read_manifest",
                "store/test/manifest.json",
                Format::Text,
                weighted(seeds, 1),
                |p| {
                    let root = p.parent().and_then(Path::parent).ok_or("no store root")?;
                    SampleStore::new(root).read_manifest(Split::Test).map(drop).map_err(err)
                },
            )
        }
        "prediction" => {
            let mut seeds = Vec::new();
            for (n, prob) in [(5usize, true), (1, false), (40, true)] {
                let p = cmflow_nn::infer::Prediction {
                    flow: (0..n).map(|i| [i as f32, -0.5, 0.25]).collect(),
                    static_prob: prob.then(|| vec![0.25; n]),
                    static_mask: (0..n).map(|i| i % 2 == 0).collect(),
                    radar2_from_radar1: [
                        1.0, 0.0, 0.0, 0.5, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
                    ],
                    hidden: None,
                };
                seeds.push((cmflow_nn::infer::encode_prediction(&p)?, 1));
            }
            path_target(
                "prediction",
                "cmflow_nn::infer::read_prediction",
                "00001_00002.safetensors",
                Format::Safetensors,
                seeds,
                |p| cmflow_nn::infer::read_prediction(p).map(drop).map_err(err),
            )
        }
        "checkpoint" => {
            let seeds = bank.net()?;
            let ck = seeds.checkpoint.clone();
            let net = seeds.fresh.clone();
            path_target(
                "checkpoint",
                "cmflow_nn::train::checkpoint::load",
                "best.safetensors",
                Format::Safetensors,
                vec![(ck, 1)],
                move |p| {
                    let mut n = net.clone();
                    checkpoint::load(&mut n, p).map_err(err)
                },
            )
        }
        "optimizer" => {
            let op = bank.net()?.optimizer.clone();
            let mut t = path_target(
                "optimizer",
                "cmflow_nn::train::checkpoint::load_optimizer",
                "last.optim.bpk",
                Format::Binary,
                vec![(op, 1)],
                |_| Ok(()),
            );
            // The checksum is taken from the input, so that every input reaches the decoder.
            t.read = Box::new(|p, bytes| {
                checkpoint::load_optimizer(AdamConfig::new().init(), p, checkpoint::fnv1a(bytes))
                    .map(drop)
                    .map_err(err)
            });
            t
        }
        "train_config_json" => {
            let mut seeds = Vec::new();
            let base = TrainConfig::default();
            seeds.push((serde_json::to_vec_pretty(&base).map_err(err)?, 2));
            let mut other = base.clone();
            other.model = ModelKind::Raflow;
            other.size = SizePreset::Small;
            other.max_train_samples = Some(10);
            seeds.push((serde_json::to_vec(&other).map_err(err)?, 1));
            let mut t = path_target(
                "train_config_json",
                "serde_json → TrainConfig + model_config (load_trained's parse)",
                "config.json",
                Format::Text,
                seeds,
                |p| {
                    let text = text_file(p)?;
                    let cfg: TrainConfig = serde_json::from_str(&text).map_err(err)?;
                    let _ = cfg.model_config();
                    Ok(())
                },
            );
            t.names_file = false;
            t
        }
        "metrics_jsonl" => {
            let log = |epoch: usize, val: bool| EpochLog {
                epoch,
                lr: 1e-3 * 0.9f64.powi(epoch as i32),
                steps: 12,
                train: Default::default(),
                val: val.then(Default::default),
                best: epoch == 1,
                seconds: 3.25,
            };
            let mut text = String::new();
            for (e, v) in [(0, true), (1, true), (2, false)] {
                text.push_str(&serde_json::to_string(&log(e, v)).map_err(err)?);
                text.push('\n');
            }
            path_target(
                "metrics_jsonl",
                "cmflow_nn::train::read_metrics_log",
                "metrics.jsonl",
                Format::Text,
                vec![(text.into_bytes(), 1)],
                |p| {
                    let run = p.parent().ok_or("no run folder")?;
                    cmflow_nn::train::read_metrics_log(run).map(drop).map_err(err)
                },
            )
        }
        "sim_toml" => {
            let base = SimConfig::preset(Preset::Tiny, 1);
            let seeds = vec![
                (base.to_toml().into_bytes(), 2),
                (SimConfig::preset(Preset::Demo, 2).to_toml().into_bytes(), 1),
                (
                    b"[clips]\nlengths = [8, 8]\nsplits = [\"train\", \"test\"]\n[camera]\nscale = 0.25\n".to_vec(),
                    2,
                ),
            ];
            path_target(
                "sim_toml",
                "cmflow_sim::SimConfig::merged_with_file (+ validate)",
                "sim.toml",
                Format::Text,
                seeds,
                move |p| base.merged_with_file(p).map(drop).map_err(err),
            )
        }
        "prepare_toml" => config_target::<PrepareConfig>("prepare_toml", "prepare.toml", |c| c.validate()),
        "tracker_toml" => config_target::<TrackerConfig>("tracker_toml", "tracker.toml", |c| c.validate().map_err(err)),
        "flow_params_toml" => {
            let mut t = config_target::<FlowParams>("flow_params_toml", "flow.toml", |c| c.validate().map_err(err));
            t.seeds.push((toml_of(&FlowParams::fast()), 1));
            t.seeds.push((toml_of(&FlowParams::accurate()), 1));
            t
        }
        "train_toml" => config_target::<TrainConfig>("train_toml", "train.toml", |c| {
            c.validate().map_err(err)?;
            let _ = c.model_config();
            Ok(())
        }),
        "study_plan_toml" => path_target(
            "study_plan_toml",
            "cmflow_study::Plan::read (cmflow study --plan)",
            "plan.toml",
            Format::Text,
            shipped_studies(&["paper.toml", "smoke.toml", "baselines.toml"])?,
            |p| cmflow_study::Plan::read(p).map(drop).map_err(err),
        ),
        "findings_toml" => {
            let plan = cmflow_study::Plan::read(&studies_dir().join("paper.toml")).map_err(err)?;
            path_target(
                "findings_toml",
                "cmflow_study::read_findings against studies/paper.toml (cmflow study --findings)",
                "findings.toml",
                Format::Text,
                shipped_studies(&["paper-findings.toml"])?,
                move |p| cmflow_study::read_findings(p, &plan).map(drop).map_err(err),
            )
        }
        other => return Err(format!("unknown reader {other:?} (known: {})", NAMES.join(", "))),
    })
}

/// The repository's `studies/` folder (the shipped plans and findings).
fn studies_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../studies")
}

/// The named files of `studies/` as seeds of equal weight.
fn shipped_studies(names: &[&str]) -> Result<Vec<(Vec<u8>, u32)>, String> {
    names
        .iter()
        .map(|n| {
            let path = studies_dir().join(n);
            std::fs::read(&path)
                .map(|b| (b, 1))
                .map_err(|e| format!("{}: {e}", path.display()))
        })
        .collect()
}

/// PNG's deflate expands at most ~1032:1.
const PNG_RATIO: usize = 1100;
/// Progressive JPEG can code long runs of empty blocks in a few bits; only the floor binds.
const JPEG_RATIO: usize = 4096;

/// A TOML config read as `cmflow` does (`toml::from_str`, then the config's own check).
fn config_target<T>(name: &'static str, file: &'static str, check: fn(&T) -> Result<(), String>) -> Target
where
    T: serde::de::DeserializeOwned + serde::Serialize + Default + 'static,
{
    let seeds = vec![(toml_of(&T::default()), 2)];
    let mut t = path_target(
        name,
        "toml::from_str (cmflow's read_config) + validate",
        file,
        Format::Text,
        seeds,
        move |p| {
            let text = text_file(p)?;
            let cfg: T = toml::from_str(&text).map_err(err)?;
            check(&cfg)
        },
    );
    t.names_file = false;
    t
}

/// Every seed must be read without error: a seed that fails means the target is wired wrong.
pub fn check_seeds(target: &mut Target, scratch: &Path) -> Result<(), String> {
    let path = scratch.join(target.file);
    for (i, (bytes, _)) in target.seeds.iter().enumerate() {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(err)?;
        }
        std::fs::write(&path, bytes).map_err(err)?;
        let result = (target.read)(&path, bytes);
        if let Err(e) = result
            && !(target.name == "kitti_png" && e.contains("16-bit"))
        {
            return Err(format!("{}: seed {i} is not read: {e}", target.name));
        }
    }
    Ok(())
}
