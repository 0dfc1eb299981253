//! `prepare`: a VoD log → the sample store, clips in parallel, resumable.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;

use rayon::prelude::*;

use cmflow_supervision::camera::{CameraError, FlowSource, pair_flow};
use cmflow_supervision::lidar::{LidarError, TrackSource, clip_tracks};
use cmflow_supervision::tracking_quality::{TrackingQuality, tracking_quality};
use cmflow_supervision::{BoxFlowStats, Compat, freeze_stationary_tracks};
use cmflow_vod::{
    ClipRange, ClipSet, FlowField, FrameId, ObjectLabel, Split, VodError, VodLayout, frame_name, read_clip_poses,
    read_labels, read_timestamps,
};

use crate::frame::{AnnotationFile, FrameRequest, RadarFrame, frame_image_size, load_frame};
use crate::pair::build_sample;
use crate::quality::{PseudoLabelQuality, pseudo_label_quality};
use crate::store::{FORMAT, VERSION};
use crate::{Manifest, ManifestEntry, PrepareConfig, Sample, SampleError, SampleStore, SkippedPair, SplitSummary};

/// Why `prepare` stopped.
#[derive(Debug, thiserror::Error)]
pub enum PrepareError {
    #[error(transparent)]
    Vod(#[from] VodError),
    #[error(transparent)]
    Sample(#[from] SampleError),
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("LiDAR tracks of clip {clip}")]
    Lidar {
        clip: String,
        #[source]
        source: LidarError,
    },
    #[error(transparent)]
    Camera(#[from] CameraError),
    #[error(
        "{store}: this store was prepared with a different configuration, or by another cmflow \
         version (see its prepare.toml); use another --out, or delete the store to start over"
    )]
    ConfigMismatch { store: PathBuf },
    #[error(
        "the {split} split has {pairs} pairs but not a single moving point: its ground truth is \
         unusable for scene-flow evaluation. Check that the labels carry track ids that persist \
         across frames (VoD's tracking release), that the poses are right, and the label folder \
         (label_dir). This is the failure of the official preprocessing reported as CMFlow issue #16."
    )]
    NoMovingPoints { split: Split, pairs: usize },
}

/// What to prepare.
#[derive(Clone, Debug)]
pub struct PrepareOptions {
    /// The VoD root.
    pub root: PathBuf,
    /// The store folder to create or complete.
    pub store: PathBuf,
    pub splits: Vec<Split>,
    pub clips: ClipSet,
    /// Where the train split's LiDAR object tracks come from (`None`: no LiDAR cue).
    pub tracks: Option<TrackSource>,
    /// Where the train split's optical flow comes from (`None`: no camera cue).
    pub flow: Option<FlowSource>,
    pub config: PrepareConfig,
}

/// Progress events, for a progress bar.
#[derive(Clone, Copy, Debug)]
pub enum Progress {
    /// Work starts on `pairs` pairs in total.
    Start { pairs: usize },
    /// One more pair is finished (written, reused from a previous run, or skipped).
    Pair,
}

/// What `prepare` did, per split.
#[derive(Clone, Debug)]
pub struct PrepareReport {
    pub summaries: Vec<SplitSummary>,
    /// Samples written by this run and samples found from an earlier run.
    pub written: usize,
    pub reused: usize,
    /// Box statistics of this run's annotations (boxes whose track id is absent in the next
    /// frame etc.) and of its LiDAR tracks.
    pub boxes: BoxFlowStats,
    pub track_boxes: BoxFlowStats,
    /// Pairs of this run whose camera cue was absent (missing image or flow file).
    pub camera_absent: usize,
    /// Pseudo-label quality of the train split against ground truth, when it has both.
    pub quality: Option<PseudoLabelQuality>,
    /// Points dropped for NaN/inf coordinates in the frames this run read.
    pub dropped_non_finite: usize,
    /// Whether pair intervals came from timestamps.
    pub timestamps: bool,
}

#[derive(Default)]
struct ClipOutcome {
    entries: Vec<ManifestEntry>,
    skipped: Vec<SkippedPair>,
    written: usize,
    reused: usize,
    boxes: BoxFlowStats,
    track_boxes: BoxFlowStats,
    camera_absent: usize,
    dropped_non_finite: usize,
    tracking: Option<TrackingQuality>,
}

/// Per-frame track labels of a clip, and the tracker's agreement with annotations.
type ClipTrackLabels = (Vec<Vec<ObjectLabel>>, Option<TrackingQuality>);

struct Job<'a> {
    layout: &'a VodLayout,
    store: &'a SampleStore,
    options: &'a PrepareOptions,
    timestamps: Option<&'a BTreeMap<FrameId, f64>>,
    progress: &'a (dyn Fn(Progress) + Sync),
}

/// Runs the preparation. Every sample file is written atomically and finished samples are
/// reused on a rerun, so an interrupted run can simply be started again. A labelled split
/// without a single moving point is an error (after its manifest is written).
pub fn prepare(options: &PrepareOptions, progress: &(dyn Fn(Progress) + Sync)) -> Result<PrepareReport, PrepareError> {
    options.config.validate().map_err(PrepareError::Config)?;
    let layout = VodLayout::new(&options.root);
    let store = SampleStore::new(&options.store);
    claim_store(&store, &options.config)?;
    let stale = cmflow_vod::remove_stale_temporaries(store.root())?;
    if stale > 0 {
        tracing::info!(
            "{}: removed {stale} temporary files of an interrupted run",
            store.root().display()
        );
    }
    let timestamps = load_timestamps(&layout)?;
    let total = options
        .splits
        .iter()
        .flat_map(|s| options.clips.clips_of(*s))
        .map(|(_, r)| r.pairs())
        .sum();
    progress(Progress::Start { pairs: total });
    let job = Job {
        layout: &layout,
        store: &store,
        options,
        timestamps: timestamps.as_ref(),
        progress,
    };
    let mut report = PrepareReport {
        summaries: Vec::new(),
        written: 0,
        reused: 0,
        boxes: BoxFlowStats::default(),
        track_boxes: BoxFlowStats::default(),
        camera_absent: 0,
        quality: None,
        dropped_non_finite: 0,
        timestamps: timestamps.is_some(),
    };
    let mut failure = None;
    for &split in &options.splits {
        let clips = options.clips.clips_of(split);
        let outcomes = clips
            .par_iter()
            .map(|(name, range)| job.clip(split, name, *range))
            .collect::<Result<Vec<_>, _>>()?;
        let mut entries = Vec::new();
        let mut skipped = Vec::new();
        let mut tracking: Option<TrackingQuality> = None;
        for o in outcomes {
            entries.extend(o.entries);
            skipped.extend(o.skipped);
            report.written += o.written;
            report.reused += o.reused;
            report.boxes += o.boxes;
            report.track_boxes += o.track_boxes;
            report.camera_absent += o.camera_absent;
            report.dropped_non_finite += o.dropped_non_finite;
            if let Some(t) = o.tracking {
                *tracking.get_or_insert_with(TrackingQuality::default) += t;
            }
        }
        if split == Split::Train {
            report.quality = train_quality(&store, &entries, &options.config, tracking)?;
        }
        let summary = SplitSummary::from_entries(split, &entries, skipped.len());
        store.write_manifest(&Manifest {
            format: FORMAT.into(),
            version: VERSION,
            split,
            source: options.root.display().to_string(),
            config: options.config.clone(),
            summary: summary.clone(),
            samples: entries,
            skipped,
        })?;
        if split.is_labelled() && summary.pairs > 0 && summary.moving_points == 0 && failure.is_none() {
            failure = Some(PrepareError::NoMovingPoints {
                split,
                pairs: summary.pairs,
            });
        }
        report.summaries.push(summary);
    }
    match failure {
        Some(e) => Err(e),
        None => Ok(report),
    }
}

/// Scores the train split's pseudo labels against its ground truth, when it has both.
fn train_quality(
    store: &SampleStore,
    entries: &[ManifestEntry],
    config: &PrepareConfig,
    tracking: Option<TrackingQuality>,
) -> Result<Option<PseudoLabelQuality>, PrepareError> {
    if !entries.iter().any(|e| e.moving.is_some()) {
        return Ok(None);
    }
    let samples = entries
        .iter()
        .filter(|e| e.moving.is_some())
        .map(|e| Sample::read(&store.split_dir(Split::Train).join(&e.file)))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(
        pseudo_label_quality(&samples, &config.motion_label_params()).map(|mut q| {
            q.tracking = tracking;
            q
        }),
    )
}

/// Writes the resolved configuration next to the store, or checks that an existing store was
/// made with the same one (a resumed run must not mix configurations). The check compares the
/// written text, not the parsed values: a store made by an older cmflow lacks the newer keys,
/// which would parse to today's defaults and let samples made under other rules be reused.
fn claim_store(store: &SampleStore, config: &PrepareConfig) -> Result<(), PrepareError> {
    let text = toml::to_string(config).map_err(|e| PrepareError::Config(e.to_string()))?;
    let path = store.config_path();
    match std::fs::read_to_string(&path) {
        Ok(existing) if existing == text => Ok(()),
        Ok(_) => Err(PrepareError::ConfigMismatch {
            store: store.root().to_owned(),
        }),
        Err(_) => Ok(cmflow_vod::write_atomic(&path, text.as_bytes())?),
    }
}

fn load_timestamps(layout: &VodLayout) -> Result<Option<BTreeMap<FrameId, f64>>, VodError> {
    match read_timestamps(&layout.timestamps()) {
        Ok(t) => {
            tracing::info!("pair intervals from {}", layout.timestamps().display());
            Ok(Some(t))
        }
        Err(e) if e.is_missing() => {
            tracing::info!("no timestamps file; pair intervals use the configured default dt");
            Ok(None)
        }
        Err(e) => Err(e),
    }
}

impl Job<'_> {
    /// Where a frame's annotations are: required for val/test, optional for train (used for
    /// ground truth and the pseudo-label quality report when present).
    fn annotation_file(&self, split: Split, frame: FrameId) -> AnnotationFile {
        let file = format!("{}.txt", frame_name(frame));
        let path = match &self.options.config.label_dir {
            Some(dir) if dir.is_absolute() => dir.join(file),
            Some(dir) => self.layout.root().join(dir).join(file),
            None => self.layout.label(frame),
        };
        AnnotationFile {
            path,
            required: split.is_labelled(),
        }
    }

    /// The train split's LiDAR tracks for a whole clip, and their agreement with annotations.
    fn tracks(
        &self,
        clip: &str,
        frames: &[FrameId],
        world_from_camera: &[cmflow_geometry::Transform3],
    ) -> Result<Option<ClipTrackLabels>, PrepareError> {
        let Some(source) = &self.options.tracks else {
            return Ok(None);
        };
        let source = match source {
            TrackSource::Detector(config) => {
                // The detector keeps objects in the camera view; it needs the real image size.
                let mut config = config.clone();
                if let Some(&first) = frames.first() {
                    let (w, h) = frame_image_size(self.layout, first, &self.options.config)?;
                    (config.image_width, config.image_height) = (w, h);
                }
                TrackSource::Detector(config)
            }
            other => other.clone(),
        };
        let tracks = clip_tracks(
            self.layout,
            clip,
            frames,
            world_from_camera,
            &source,
            &self.options.config.tracker,
        )
        .map_err(|source| PrepareError::Lidar {
            clip: clip.to_owned(),
            source,
        })?;
        if tracks.dropped_detections > 0 {
            tracing::warn!(
                "{clip}: {} detections dropped for NaN or negative sizes",
                tracks.dropped_detections
            );
        }
        let mut labels = tracks.labels;
        let stationary = &self.options.config.stationary_tracks;
        if self.options.config.compat == Compat::Fixed && stationary.enabled {
            let times = self.frame_times(frames);
            let frozen = freeze_stationary_tracks(&mut labels, world_from_camera, &times, stationary);
            tracing::info!("{clip}: {frozen} boxes of stationary tracks frozen in place");
        }
        let annotations: Option<Vec<Vec<ObjectLabel>>> = frames
            .iter()
            .map(|&f| read_labels(&self.annotation_file(Split::Train, f).path).ok())
            .collect();
        let quality = annotations.map(|a| tracking_quality(&labels, &a, world_from_camera));
        Ok(Some((labels, quality)))
    }

    /// Each frame's time in seconds: its timestamp when every frame has one, else frame
    /// index × the default interval.
    fn frame_times(&self, frames: &[FrameId]) -> Vec<f64> {
        let stamped: Option<Vec<f64>> = self
            .timestamps
            .and_then(|t| frames.iter().map(|f| t.get(f).copied()).collect());
        stamped.unwrap_or_else(|| {
            (0..frames.len())
                .map(|i| i as f64 * self.options.config.default_dt)
                .collect()
        })
    }

    /// The optical flow of a train pair, or `None` when the cue is absent (logged).
    fn flow(&self, f1: FrameId, f2: FrameId) -> Result<Option<FlowField>, PrepareError> {
        let Some(source) = &self.options.flow else {
            return Ok(None);
        };
        match pair_flow(self.layout, f1, f2, source) {
            Ok(flow) => Ok(Some(flow)),
            Err(e @ CameraError::Absent { .. }) => {
                tracing::warn!("{e}");
                Ok(None)
            }
            Err(e) => Err(e.into()),
        }
    }

    fn dt(&self, f1: FrameId, f2: FrameId) -> f64 {
        let default = self.options.config.default_dt;
        let Some(times) = self.timestamps else {
            return default;
        };
        match (times.get(&f1), times.get(&f2)) {
            (Some(t1), Some(t2)) if t2 > t1 => t2 - t1,
            _ => {
                tracing::warn!(
                    "no increasing timestamps for frames {}–{}; using dt = {default} s",
                    frame_name(f1),
                    frame_name(f2)
                );
                default
            }
        }
    }

    fn clip(&self, split: Split, clip: &str, range: ClipRange) -> Result<ClipOutcome, PrepareError> {
        let frames = range.frames();
        let mut outcome = ClipOutcome::default();
        // Reuse finished samples; only the frames of missing pairs are read.
        let mut todo = Vec::new();
        for i in 0..frames.len().saturating_sub(1) {
            let (f1, f2) = (frames[i], frames[i + 1]);
            let path = self.store.sample_path(split, clip, f1, f2);
            if path.is_file() {
                match Sample::read(&path) {
                    Ok(sample) => {
                        outcome.entries.push(ManifestEntry::of(
                            &sample,
                            SampleStore::relative_sample_path(clip, f1, f2),
                        ));
                        outcome.reused += 1;
                        (self.progress)(Progress::Pair);
                        continue;
                    }
                    Err(e) => tracing::warn!("{e}; rebuilding it"),
                }
            }
            todo.push(i);
        }
        if todo.is_empty() {
            return Ok(outcome);
        }
        let poses = read_clip_poses(self.layout, &frames)?;
        let tracks = if split == Split::Train {
            self.tracks(clip, &frames, &poses.odom_from_camera)?
        } else {
            None
        };
        if let Some((_, quality)) = &tracks {
            outcome.tracking = *quality;
        }
        let needed: BTreeSet<usize> = todo.iter().flat_map(|&i| [i, i + 1]).collect();
        let loaded: BTreeMap<usize, RadarFrame> = needed
            .par_iter()
            .map(|&i| {
                let req = FrameRequest {
                    frame: frames[i],
                    odom_from_camera: poses.odom_from_camera[i],
                    pose_filled: poses.is_filled(i),
                    annotations: Some(self.annotation_file(split, frames[i])),
                    tracks: tracks.as_ref().map(|(labels, _)| labels[i].clone()),
                    time: self.timestamps.and_then(|t| t.get(&frames[i]).copied()),
                    config: &self.options.config,
                };
                load_frame(self.layout, &req).map(|f| (i, f))
            })
            .collect::<Result<_, _>>()?;
        outcome.dropped_non_finite = loaded.values().map(|f| f.dropped_non_finite).sum();
        type Built = (usize, Option<Sample>, BoxFlowStats, BoxFlowStats, bool);
        let built: Vec<Built> = todo
            .par_iter()
            .map(|&i| {
                let (f1, f2) = (&loaded[&i], &loaded[&(i + 1)]);
                let dt = self.dt(f1.frame, f2.frame);
                let flow = if split == Split::Train {
                    self.flow(f1.frame, f2.frame)?
                } else {
                    None
                };
                let camera_absent = split == Split::Train && self.options.flow.is_some() && flow.is_none();
                let (sample, gt, tracked) = build_sample(clip, f1, f2, dt, flow.as_ref(), &self.options.config);
                Ok((i, sample, gt, tracked, camera_absent))
            })
            .collect::<Result<_, PrepareError>>()?;
        for (i, sample, gt_stats, track_stats, camera_absent) in built {
            let (f1, f2) = (frames[i], frames[i + 1]);
            outcome.boxes += gt_stats;
            outcome.track_boxes += track_stats;
            outcome.camera_absent += usize::from(camera_absent);
            match sample {
                Some(sample) => {
                    sample.write(&self.store.sample_path(split, clip, f1, f2))?;
                    outcome.entries.push(ManifestEntry::of(
                        &sample,
                        SampleStore::relative_sample_path(clip, f1, f2),
                    ));
                    outcome.written += 1;
                }
                None => {
                    tracing::warn!(
                        "{clip} {}–{}: a cloud is empty after the FoV and height filter; pair skipped",
                        frame_name(f1),
                        frame_name(f2)
                    );
                    outcome.skipped.push(SkippedPair {
                        clip: clip.to_owned(),
                        frame1: f1,
                        frame2: f2,
                        reason: "empty cloud after filtering".into(),
                    });
                }
            }
            (self.progress)(Progress::Pair);
        }
        outcome.entries.sort_by_key(|e| e.frame1);
        Ok(outcome)
    }
}
