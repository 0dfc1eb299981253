//! The same scenes as the PNG pictures, written as a [rerun](https://rerun.io) recording (`.rrd`,
//! open it with `rerun FILE.rrd`). Only with the `rerun` feature.
//!
//! Layout of the recording (radar frame: x forward, y left, z up; metres):
//! - `world/pc1`, `world/pc2`: the two clouds; pc1 coloured as in the flow picture;
//! - `world/warped_pc1`: pc1 moved by the predicted flow (it should land on pc2);
//! - `world/object_motion`: arrows of each moving point's own motion (flow beyond the ego motion),
//!   true length, flow colour wheel;
//! - `world/motion`: pc1 coloured by predicted vs true motion (the middle picture's colours);
//! - `camera/image` (+ `camera/image/radar`): the camera image with the projected radar points;
//! - `odometry/<clip>/<name>`: trajectories, static (not on the timeline);
//! - `sample`: the sample id and the colour legend.
//!
//! Each scene sits on the `frame` timeline at its first frame's number. The file is written to a
//! temporary name next to the target and renamed when [`Recording::finish`] succeeds, so a failed
//! run leaves no half-written `.rrd`.

use std::path::{Path, PathBuf};

use rerun::components::{Color, LineStrip3D};
use rerun::{
    Arrows3D, EncodedImage, LineStrips3D, Points2D, Points3D, RecordingStream, RecordingStreamBuilder, TextDocument,
    ViewCoordinates,
};

use crate::{ImagePoint, VizError};

/// One frame pair's scene. Per-point slices are indexed like `pc1`.
pub struct RadarScene<'a> {
    /// Position on the `frame` timeline (the pair's first frame number).
    pub frame: i64,
    /// Shown in the `sample` text, e.g. the sample id.
    pub title: &'a str,
    pub pc1: &'a [[f32; 3]],
    pub pc2: &'a [[f32; 3]],
    /// Predicted flow of each pc1 point.
    pub flow: &'a [[f32; 3]],
    /// Colour of each pc1 point in the flow view.
    pub flow_colours: &'a [[u8; 3]],
    /// Arrows of the points seen moving: (pc1 index, own motion, colour).
    pub motion_arrows: &'a [(usize, [f32; 3], [u8; 3])],
    /// Colour of each pc1 point in the segmentation view.
    pub motion_colours: &'a [[u8; 3]],
    /// Colour legend, shown with the title.
    pub legend: &'a str,
    pub camera: Option<CameraScene<'a>>,
}

/// The camera image of a scene (an encoded JPEG or PNG file) and the projected points.
pub struct CameraScene<'a> {
    pub image_file: &'a Path,
    pub points: &'a [ImagePoint],
}

/// Point radius in the 3D view, metres.
const POINT_RADIUS: f32 = 0.12;
const PC2_COLOUR: [u8; 3] = [150, 150, 160];
const WARPED_COLOUR: [u8; 3] = [60, 220, 120];

/// A rerun recording being written.
pub struct Recording {
    stream: RecordingStream,
    tmp: PathBuf,
    path: PathBuf,
}

fn colours(rgb: &[[u8; 3]]) -> Vec<Color> {
    rgb.iter().map(|c| Color::from_rgb(c[0], c[1], c[2])).collect()
}

impl Recording {
    /// Starts a recording that [`Recording::finish`] will place at `path`; `application` names it
    /// in the viewer.
    pub fn create(path: &Path, application: &'static str) -> Result<Self, VizError> {
        let tmp = cmflow_vod::temp_path_beside(path)?;
        let stream = RecordingStreamBuilder::new(application)
            .save(&tmp)
            .map_err(|e| rerun_error(path, e))?;
        let recording = Self {
            stream,
            tmp,
            path: path.to_owned(),
        };
        recording
            .stream
            .log_static("world", &ViewCoordinates::FLU())
            .map_err(|e| recording.error(e))?;
        Ok(recording)
    }

    fn error(&self, e: impl std::fmt::Display) -> VizError {
        rerun_error(&self.path, e)
    }

    /// Logs one frame pair's scene at its place on the `frame` timeline.
    pub fn log_scene(&self, scene: &RadarScene) -> Result<(), VizError> {
        check_lengths(scene).map_err(|m| self.error(m))?;
        let rec = &self.stream;
        rec.set_time_sequence("frame", scene.frame);
        let log = |entity: &str, archetype: &dyn rerun::AsComponents| rec.log(entity, archetype);
        let warped: Vec<[f32; 3]> = scene
            .pc1
            .iter()
            .zip(scene.flow)
            .map(|(p, f)| [p[0] + f[0], p[1] + f[1], p[2] + f[2]])
            .collect();
        let pc2_colours = vec![PC2_COLOUR; scene.pc2.len()];
        let warped_colours = vec![WARPED_COLOUR; warped.len()];
        let cloud = |points: &[[f32; 3]], rgb: &[[u8; 3]]| {
            Points3D::new(points.iter().copied())
                .with_colors(colours(rgb))
                .with_radii([POINT_RADIUS])
        };
        let origins = scene.motion_arrows.iter().map(|(i, _, _)| scene.pc1[*i]);
        let arrows = Arrows3D::from_vectors(scene.motion_arrows.iter().map(|(_, m, _)| *m))
            .with_origins(origins)
            .with_colors(
                scene
                    .motion_arrows
                    .iter()
                    .map(|(_, _, c)| Color::from_rgb(c[0], c[1], c[2])),
            );
        let text = TextDocument::new(format!("{}\n\n{}", scene.title, scene.legend));
        let logged = log("world/pc1", &cloud(scene.pc1, scene.flow_colours))
            .and_then(|()| log("world/pc2", &cloud(scene.pc2, &pc2_colours)))
            .and_then(|()| log("world/warped_pc1", &cloud(&warped, &warped_colours)))
            .and_then(|()| log("world/object_motion", &arrows))
            .and_then(|()| log("world/motion", &cloud(scene.pc1, scene.motion_colours)))
            .and_then(|()| log("sample", &text));
        logged.map_err(|e| self.error(e))?;
        if let Some(camera) = &scene.camera {
            self.log_camera(camera)?;
        }
        Ok(())
    }

    fn log_camera(&self, camera: &CameraScene) -> Result<(), VizError> {
        let image = EncodedImage::from_file(camera.image_file).map_err(|e| rerun_error(camera.image_file, e))?;
        let points = Points2D::new(camera.points.iter().map(|p| [p.u as f32, p.v as f32]))
            .with_colors(
                camera
                    .points
                    .iter()
                    .map(|p| Color::from_rgb(p.color[0], p.color[1], p.color[2])),
            )
            .with_radii([3.0]);
        self.stream
            .log("camera/image", &image)
            .and_then(|()| self.stream.log("camera/image/radar", &points))
            .map_err(|e| self.error(e))
    }

    /// Logs a trajectory (positions in one frame, metres) as a static line under
    /// `odometry/<clip>/<name>`.
    pub fn log_trajectory(
        &self,
        clip: &str,
        name: &str,
        positions: &[[f32; 3]],
        colour: [u8; 3],
    ) -> Result<(), VizError> {
        let line = LineStrips3D::new([LineStrip3D::from_iter(positions.iter().copied())])
            .with_colors([Color::from_rgb(colour[0], colour[1], colour[2])])
            .with_labels([name.to_owned()]);
        self.stream
            .log_static(format!("odometry/{clip}/{name}"), &line)
            .map_err(|e| self.error(e))
    }

    /// Flushes the recording and moves it to its final path.
    pub fn finish(mut self) -> Result<PathBuf, VizError> {
        self.stream.flush_blocking().map_err(|e| self.error(e))?;
        // Dropping the last handle closes the file (its writer thread ends) before the rename.
        drop(std::mem::replace(&mut self.stream, RecordingStream::disabled()));
        std::fs::rename(&self.tmp, &self.path).map_err(|e| self.error(e))?;
        Ok(self.path.clone())
    }
}

impl Drop for Recording {
    /// A recording dropped without [`Recording::finish`] (an error on the way) leaves no file.
    fn drop(&mut self) {
        // After `finish` the temporary file has been renamed, so this finds nothing.
        let _ = std::fs::remove_file(&self.tmp);
    }
}

fn check_lengths(scene: &RadarScene) -> Result<(), String> {
    let n = scene.pc1.len();
    let per_point = [
        ("flow", scene.flow.len()),
        ("flow colours", scene.flow_colours.len()),
        ("motion colours", scene.motion_colours.len()),
    ];
    for (what, len) in per_point {
        if len != n {
            return Err(format!("{}: {what} has {len} entries for {n} points", scene.title));
        }
    }
    if let Some((i, _, _)) = scene.motion_arrows.iter().find(|(i, _, _)| *i >= n) {
        return Err(format!("{}: arrow of point {i}, but pc1 has {n} points", scene.title));
    }
    Ok(())
}

fn rerun_error(path: &Path, e: impl std::fmt::Display) -> VizError {
    VizError::Recording {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene<'a>(
        pc: &'a [[f32; 3]],
        flow: &'a [[f32; 3]],
        rgb: &'a [[u8; 3]],
        arrows: &'a [(usize, [f32; 3], [u8; 3])],
    ) -> RadarScene<'a> {
        RadarScene {
            frame: 7,
            title: "clip/7_8",
            pc1: pc,
            pc2: pc,
            flow,
            flow_colours: rgb,
            motion_arrows: arrows,
            motion_colours: rgb,
            legend: "legend",
            camera: None,
        }
    }

    #[test]
    fn a_recording_is_written_whole_under_its_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("scenes.rrd");
        let pc = [[1.0, 0.0, 0.0], [5.0, 2.0, 0.5]];
        let flow = [[0.1, 0.0, 0.0], [0.0, 0.0, 0.0]];
        let rgb = [[255, 0, 0], [0, 0, 255]];
        let arrows = [(0, [0.1, 0.0, 0.0], [255, 0, 0])];
        let rec = Recording::create(&path, "cmflow_test").unwrap();
        rec.log_scene(&scene(&pc, &flow, &rgb, &arrows)).unwrap();
        rec.log_trajectory("clip", "predicted", &[[0.0; 3], [1.0, 0.0, 0.0]], [0, 200, 0])
            .unwrap();
        assert!(!path.exists(), "the recording appears only when finished");
        assert_eq!(rec.finish().unwrap(), path);
        let bytes = std::fs::read(&path).unwrap();
        // rerun's file format starts with the magic bytes "RRF2".
        assert_eq!(&bytes[..4], b"RRF2");
        assert!(bytes.len() > 200, "{} bytes", bytes.len());
        let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(leftovers.len(), 1, "no temporary file left");
    }

    #[test]
    fn mismatched_scenes_are_refused_and_leave_no_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.rrd");
        let pc = [[1.0, 0.0, 0.0], [5.0, 2.0, 0.5]];
        let flow = [[0.1, 0.0, 0.0]];
        let rgb = [[255, 0, 0], [0, 0, 255]];
        let rec = Recording::create(&path, "cmflow_test").unwrap();
        let err = rec.log_scene(&scene(&pc, &flow, &rgb, &[])).unwrap_err().to_string();
        assert!(err.contains("flow has 1 entries for 2 points"), "{err}");
        let arrows = [(2, [0.0; 3], [0; 3])];
        let flow = [[0.0; 3]; 2];
        let err = rec
            .log_scene(&scene(&pc, &flow, &rgb, &arrows))
            .unwrap_err()
            .to_string();
        assert!(err.contains("arrow of point 2"), "{err}");
        drop(rec);
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }
}
