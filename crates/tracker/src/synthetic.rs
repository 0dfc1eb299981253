//! Synthetic inputs for tests and benchmarks: LiDAR scans of boxes on a ground plane, and
//! multi-object detection sequences. Not a simulator; just enough structure to exercise
//! the detector and the tracker reproducibly.

use cmflow_geometry::{CameraBox, Vec3};
use cmflow_vod::{LidarPoint, ObjectClass};

use crate::detection::Detection;

/// An upright box in the LiDAR frame standing on the ground.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneBox {
    /// BEV centre `(x, y)` in the LiDAR frame.
    pub centre: [f64; 2],
    pub yaw: f64,
    /// `(length, width, height)`.
    pub size: [f64; 3],
}

/// A small deterministic generator (SplitMix64) so scenes do not need an RNG dependency.
#[derive(Clone, Debug)]
pub struct SplitMix(pub u64);

impl SplitMix {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

/// How [`lidar_scene`] samples a scan.
#[derive(Clone, Debug, PartialEq)]
pub struct ScanSettings {
    /// The ground is `z = −sensor_height + slope_x · x`.
    pub sensor_height: f64,
    pub slope_x: f64,
    /// Ground is sampled over `|x|, |y| ≤ extent`.
    pub extent: f64,
    pub ground_spacing: f64,
    /// Spacing of points on object surfaces.
    pub surface_spacing: f64,
    /// Uniform noise of ±`noise` m per coordinate.
    pub noise: f64,
    pub seed: u64,
}

impl Default for ScanSettings {
    fn default() -> Self {
        Self {
            sensor_height: 1.9,
            slope_x: 0.01,
            extent: 40.0,
            ground_spacing: 0.2,
            surface_spacing: 0.05,
            noise: 0.01,
            seed: 7,
        }
    }
}

/// A LiDAR scan: the ground plane sampled on a grid (not under the boxes), plus the
/// sensor-facing walls and the roof of every box.
pub fn lidar_scene(boxes: &[SceneBox], settings: &ScanSettings) -> Vec<LidarPoint> {
    let ScanSettings {
        sensor_height,
        slope_x,
        extent,
        ground_spacing,
        surface_spacing,
        noise,
        seed,
    } = *settings;
    let mut rng = SplitMix(seed);
    let ground_z = |x: f64| -sensor_height + slope_x * x;
    let mut out = Vec::new();
    let mut push = |p: Vec3, rng: &mut SplitMix| {
        let jitter = |rng: &mut SplitMix| rng.uniform(-noise, noise);
        out.push(LidarPoint {
            x: (p.x + jitter(rng)) as f32,
            y: (p.y + jitter(rng)) as f32,
            z: (p.z + jitter(rng)) as f32,
            reflectance: 0.5,
        });
    };
    let n = (2.0 * extent / ground_spacing) as i64;
    for i in 0..=n {
        for j in 0..=n {
            let (x, y) = (-extent + i as f64 * ground_spacing, -extent + j as f64 * ground_spacing);
            let inside_any = boxes.iter().any(|b| {
                let (s, c) = b.yaw.sin_cos();
                let (dx, dy) = (x - b.centre[0], y - b.centre[1]);
                (dx * c + dy * s).abs() <= b.size[0] / 2.0 && (-dx * s + dy * c).abs() <= b.size[1] / 2.0
            });
            if !inside_any {
                push(Vec3::new(x, y, ground_z(x)), &mut rng);
            }
        }
    }
    for b in boxes {
        let (s, c) = b.yaw.sin_cos();
        let axis_l = Vec3::new(c, s, 0.0);
        let axis_w = Vec3::new(-s, c, 0.0);
        let bottom = ground_z(b.centre[0]);
        let centre = Vec3::new(b.centre[0], b.centre[1], bottom);
        let [l, w, h] = b.size;
        // Walls: (outward normal, half-extent to the wall, length of the wall, its axis).
        let walls = [
            (axis_l, l / 2.0, w, axis_w),
            (-axis_l, l / 2.0, w, axis_w),
            (axis_w, w / 2.0, l, axis_l),
            (-axis_w, w / 2.0, l, axis_l),
        ];
        let steps = |len: f64| ((len / surface_spacing).ceil() as usize).max(1);
        for (normal, offset, span, along) in walls {
            let wall_centre = centre + normal * offset;
            if normal.dot(&(-wall_centre)) <= 0.0 {
                continue; // faces away from the sensor at the origin
            }
            for a in 0..=steps(span) {
                for k in 0..=steps(h) {
                    let t = a as f64 / steps(span) as f64 - 0.5;
                    let z = k as f64 / steps(h) as f64 * h;
                    push(wall_centre + along * (t * span) + Vec3::new(0.0, 0.0, z), &mut rng);
                }
            }
        }
        for a in 0..=steps(l) {
            for k in 0..=steps(w) {
                let (tl, tw) = (a as f64 / steps(l) as f64 - 0.5, k as f64 / steps(w) as f64 - 0.5);
                push(
                    centre + axis_l * (tl * l) + axis_w * (tw * w) + Vec3::new(0.0, 0.0, h),
                    &mut rng,
                );
            }
        }
    }
    out
}

/// A detection sequence of `objects` cars moving at constant velocity in camera
/// coordinates over `frames` frames, with position noise of ±`noise` m and scores in
/// [0.5, 1). Objects are spread over a 40 × 50 m area ahead of the camera.
pub fn detection_sequence(objects: usize, frames: usize, noise: f64, seed: u64) -> Vec<Vec<Detection>> {
    let mut rng = SplitMix(seed);
    let starts: Vec<(Vec3, Vec3, f64)> = (0..objects)
        .map(|k| {
            // A grid of lanes keeps objects apart, as real traffic mostly is.
            let lane = (k % 5) as f64;
            let row = (k / 5) as f64;
            let location = Vec3::new(-16.0 + 8.0 * lane, 1.6, 8.0 + 10.0 * row);
            let speed = rng.uniform(-0.8, 0.8);
            let ry = if speed >= 0.0 {
                -std::f64::consts::FRAC_PI_2
            } else {
                std::f64::consts::FRAC_PI_2
            };
            (location, Vec3::new(0.0, 0.0, speed), ry)
        })
        .collect();
    (0..frames)
        .map(|f| {
            starts
                .iter()
                .map(|(p0, v, ry)| {
                    let mut location = p0 + v * f as f64;
                    location.x += rng.uniform(-noise, noise);
                    location.z += rng.uniform(-noise, noise);
                    Detection {
                        class: ObjectClass::Car,
                        camera_box: CameraBox {
                            h: 1.5,
                            w: 1.8,
                            l: 4.2,
                            location,
                            rotation_y: ry + rng.uniform(-0.05, 0.05),
                        },
                        score: rng.uniform(0.5, 1.0),
                    }
                })
                .collect()
        })
        .collect()
}

/// A detection sequence with the true object behind every detection.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LabelledSequence {
    pub frames: Vec<Vec<Detection>>,
    /// `truth[k][i]`: the object that `frames[k][i]` sees.
    pub truth: Vec<Vec<usize>>,
}

/// A pedestrian of 0.7 × 0.6 × 1.7 m standing at `(x, z)` (camera coordinates), heading along x.
fn pedestrian_at(x: f64, z: f64, score: f64) -> Detection {
    Detection {
        class: ObjectClass::Pedestrian,
        camera_box: CameraBox {
            h: 1.7,
            w: 0.6,
            l: 0.7,
            location: Vec3::new(x, 1.6, z),
            rotation_y: 0.0,
        },
        score,
    }
}

/// Whether someone in `others` hides the object at `at` from a sensor at the origin: nearer
/// by more than 0.3 m and within 0.3 m of its line of sight (a person's half width).
fn hidden(at: (f64, f64), mut others: impl Iterator<Item = (f64, f64)>) -> bool {
    let (range, bearing) = (at.0.hypot(at.1), at.0.atan2(at.1));
    others.any(|(x, z)| x.hypot(z) < range - 0.3 && (x.atan2(z) - bearing).abs() * range < 0.3)
}

/// A crowd on a zebra crossing 8 m ahead of a waiting car: two lanes 0.8 m apart, three
/// people in each, about 1.2 m apart, the near lane walking right and the far lane left at
/// 1.4 m/s (10 frames/s). People in one lane hide those in the other as they pass, for a few
/// frames at a time, as a LiDAR sees them; detected boxes jitter by ±5 cm.
pub fn zebra_crossing(frames: usize, seed: u64) -> LabelledSequence {
    let mut rng = SplitMix(seed);
    let walkers: Vec<(f64, f64, f64)> = (0..6)
        .map(|i| {
            let (lane, place) = (i / 3, (i % 3) as f64);
            let direction = if lane == 0 { 1.0 } else { -1.0 };
            let x0 = -direction * (4.0 + 1.2 * place) + rng.uniform(-0.2, 0.2);
            let speed = 0.14 * rng.uniform(0.97, 1.03);
            (x0, 8.0 + 0.8 * lane as f64, direction * speed)
        })
        .collect();
    let mut out = LabelledSequence::default();
    for k in 0..frames {
        let at: Vec<(f64, f64)> = walkers.iter().map(|&(x0, z, v)| (x0 + v * k as f64, z)).collect();
        let (mut dets, mut truth) = (Vec::new(), Vec::new());
        for (i, &p) in at.iter().enumerate() {
            let others = at.iter().enumerate().filter(|&(j, _)| j != i).map(|(_, &q)| q);
            if hidden(p, others) {
                continue;
            }
            let (x, z) = (p.0 + rng.uniform(-0.05, 0.05), p.1 + rng.uniform(-0.05, 0.05));
            dets.push(pedestrian_at(x, z, rng.uniform(0.3, 1.0)));
            truth.push(i);
        }
        out.frames.push(dets);
        out.truth.push(truth);
    }
    out
}

/// One cyclist (1.8 × 0.6 × 1.7 m) crossing 30 m ahead at 5 m/s while the camera drives
/// towards it at 15 m/s, in camera coordinates (no poses): its box moves 1.58 m per frame,
/// 1.5 m of it across the box's 0.6 m width, so consecutive boxes do not overlap.
pub fn fast_crossing_cyclist(frames: usize) -> Vec<Vec<Detection>> {
    (0..frames)
        .map(|k| {
            let k = k as f64;
            vec![Detection {
                class: ObjectClass::Cyclist,
                camera_box: CameraBox {
                    h: 1.7,
                    w: 0.6,
                    l: 1.8,
                    location: Vec3::new(-8.0 + 0.5 * k, 1.6, 30.0 - 1.5 * k),
                    rotation_y: 0.0,
                },
                score: 0.8,
            }]
        })
        .collect()
}
