//! Line plots with axes, labels and a legend (loss curves, trajectories), drawn with plotters
//! into an RGB buffer and written through [`crate::write_png`] (atomic).
//!
//! Text uses the DejaVu Sans font embedded by the `dejavu` crate through plotters' `ab_glyph`
//! backend, so no system font library is needed.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::{Color as _, FontStyle, register_font};

use crate::{Color, VizError};

/// One clip's trajectories for [`trajectory_pictures`]: each run's poses by name (the
/// recorded one among them).
pub struct ClipRuns<'a> {
    pub clip: &'a str,
    pub runs: Vec<(&'a str, &'a [[f64; 16]])>,
}

/// Writes [`trajectory_plot`] of each clip to `dir/trajectory_<clip>.png` (a `/` in a clip
/// name becomes `_`) and returns the paths in order: what `eval --plots`, `viz --all` and
/// the demo report write.
pub fn trajectory_pictures(dir: &Path, clips: &[ClipRuns]) -> Result<Vec<PathBuf>, VizError> {
    clips
        .iter()
        .map(|c| {
            let path = dir.join(format!("trajectory_{}.png", c.clip.replace('/', "_")));
            trajectory_plot(&path, c.clip, &c.runs)?;
            Ok(path)
        })
        .collect()
}

/// Writes the trajectory plot of one clip: each run's positions (row-major 4×4 poses in the
/// first radar frame) seen from above, x forward up, y left to the left as on a map.
pub fn trajectory_plot(path: &Path, clip: &str, runs: &[(&str, &[[f64; 16]])]) -> Result<(), VizError> {
    let series: Vec<Series> = runs
        .iter()
        .map(|(name, poses)| Series::new(*name, poses.iter().map(|p| (-p[7], p[3])).collect()))
        .collect();
    let mut spec = PlotSpec::new(
        format!("{clip}: trajectory in the first radar frame"),
        "−y (right) [m]",
        "x (forward) [m]",
    );
    spec.equal_axes = true;
    line_plot(path, &spec, &series)
}

/// One named line.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    /// `None`: the next of a fixed set of line colours.
    pub color: Option<Color>,
    /// Draw a dot at every point as well (useful for short series such as a few epochs).
    pub markers: bool,
}

impl Series {
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
            color: None,
            markers: false,
        }
    }
}

/// A plot's frame and text.
#[derive(Clone, Debug, PartialEq)]
pub struct PlotSpec {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub width: u32,
    pub height: u32,
    /// Same scale on both axes (a trajectory seen from above).
    pub equal_axes: bool,
}

impl PlotSpec {
    pub fn new(title: impl Into<String>, x_label: impl Into<String>, y_label: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            width: 900,
            height: 600,
            equal_axes: false,
        }
    }
}

const FONT: &str = "sans-serif";

fn register_embedded_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        if register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_err() {
            tracing::warn!("could not register the embedded DejaVu font; plot text may be missing");
        }
    });
}

/// The data range of all finite points, padded by 5 % (and widened when flat), optionally
/// made square around its centre in data units for `equal_axes`.
fn ranges(series: &[Series], spec: &PlotSpec) -> ((f64, f64), (f64, f64)) {
    let finite = series
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|(x, y)| x.is_finite() && y.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in finite {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if !x0.is_finite() {
        return ((0.0, 1.0), (0.0, 1.0));
    }
    let pad = |lo: f64, hi: f64| {
        let span = (hi - lo).max(1e-9 * hi.abs().max(1.0));
        let span = if hi - lo <= 0.0 { span.max(1.0) } else { span };
        (lo - 0.05 * span, hi + 0.05 * span)
    };
    let (xr, yr) = (pad(x0, x1), pad(y0, y1));
    if !spec.equal_axes {
        return (xr, yr);
    }
    // Data units per pixel must match on both axes.
    let per_px = ((xr.1 - xr.0) / f64::from(spec.width)).max((yr.1 - yr.0) / f64::from(spec.height));
    let centre = |r: (f64, f64), px: u32| {
        let c = 0.5 * (r.0 + r.1);
        let half = 0.5 * per_px * f64::from(px);
        (c - half, c + half)
    };
    (centre(xr, spec.width), centre(yr, spec.height))
}

/// Line colours for series without their own (Tableau 10).
const SERIES_COLOURS: [Color; 6] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
];

fn rgb(c: Color) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

/// Draws `series` as lines (non-finite points are skipped) and writes the PNG atomically.
pub fn line_plot(path: &Path, spec: &PlotSpec, series: &[Series]) -> Result<(), VizError> {
    register_embedded_font();
    let (w, h) = (spec.width.max(200), spec.height.max(150));
    let mut buffer = vec![255u8; w as usize * h as usize * 3];
    let ((x0, x1), (y0, y1)) = ranges(series, spec);
    let fail = |e: &dyn std::fmt::Display| VizError::Encode {
        path: path.to_owned(),
        message: format!("plot: {e}"),
    };
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(&spec.title, (FONT, 22))
            .margin(12)
            .x_label_area_size(42)
            .y_label_area_size(64)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| fail(&e))?;
        chart
            .configure_mesh()
            .x_desc(spec.x_label.as_str())
            .y_desc(spec.y_label.as_str())
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .draw()
            .map_err(|e| fail(&e))?;
        for (i, s) in series.iter().enumerate() {
            let colour = rgb(s.color.unwrap_or(SERIES_COLOURS[i % SERIES_COLOURS.len()]));
            let points: Vec<(f64, f64)> = s
                .points
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect();
            chart
                .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))
                .map_err(|e| fail(&e))?
                .label(s.name.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
            if s.markers {
                chart
                    .draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                    .map_err(|e| fail(&e))?;
            }
        }
        if series.iter().any(|s| !s.name.is_empty()) {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font((FONT, 14))
                .draw()
                .map_err(|e| fail(&e))?;
        }
        root.present().map_err(|e| fail(&e))?;
    }
    crate::write_png(path, w, h, &buffer)
}

/// One bar: a value with an optional interval drawn as a whisker.
#[derive(Clone, Debug, PartialEq)]
pub struct Bar {
    pub label: String,
    pub value: f64,
    /// `(lo, hi)`, e.g. a 95 % confidence interval.
    pub interval: Option<(f64, f64)>,
}

/// The width at which every bar is as wide as the longest label (about 7 px a character at the
/// axis font), plus the y axis.
fn width_for_labels(bars: &[Bar]) -> u32 {
    let longest = bars.iter().map(|b| b.label.chars().count()).max().unwrap_or(0);
    let per_bar = 20 + 7 * longest as u32;
    100 + per_bar * bars.len() as u32
}

/// Vertical bars from zero with whiskers, one per label (in order), written as a PNG
/// (atomically). Non-finite values draw no bar. The image widens past `spec.width` where the
/// labels need it, so they never run into one another.
pub fn bar_chart(path: &Path, spec: &PlotSpec, bars: &[Bar]) -> Result<(), VizError> {
    register_embedded_font();
    let (w, h) = (spec.width.max(200).max(width_for_labels(bars)), spec.height.max(150));
    let mut buffer = vec![255u8; w as usize * h as usize * 3];
    let top = bars
        .iter()
        .flat_map(|b| [b.value, b.interval.map_or(b.value, |i| i.1)])
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let bottom = bars
        .iter()
        .flat_map(|b| [b.value, b.interval.map_or(b.value, |i| i.0)])
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::min);
    let span = (top - bottom).max(1e-9);
    let (y0, y1) = (bottom - 0.05 * span * f64::from(bottom < 0.0), top + 0.08 * span);
    let fail = |e: &dyn std::fmt::Display| VizError::Encode {
        path: path.to_owned(),
        message: format!("bar chart: {e}"),
    };
    let n = bars.len().max(1);
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(&e))?;
        let labels: Vec<String> = bars.iter().map(|b| b.label.clone()).collect();
        let mut chart = ChartBuilder::on(&root)
            .caption(&spec.title, (FONT, 22))
            .margin(12)
            .x_label_area_size(60)
            .y_label_area_size(64)
            .build_cartesian_2d(-0.5f64..n as f64 - 0.5, y0..y1)
            .map_err(|e| fail(&e))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n)
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 {
                    labels.get(i as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .x_desc(spec.x_label.as_str())
            .y_desc(spec.y_label.as_str())
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .draw()
            .map_err(|e| fail(&e))?;
        for (i, b) in bars.iter().enumerate() {
            if !b.value.is_finite() {
                continue;
            }
            let colour = rgb(SERIES_COLOURS[i % SERIES_COLOURS.len()]);
            let x = i as f64;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x - 0.35, 0.0), (x + 0.35, b.value)],
                    colour.mix(0.8).filled(),
                )))
                .map_err(|e| fail(&e))?;
            if let Some((lo, hi)) = b.interval.filter(|(lo, hi)| lo.is_finite() && hi.is_finite()) {
                let whisker = vec![(x, lo), (x, hi)];
                let caps = [
                    vec![(x - 0.12, lo), (x + 0.12, lo)],
                    vec![(x - 0.12, hi), (x + 0.12, hi)],
                ];
                for line in std::iter::once(whisker).chain(caps) {
                    chart
                        .draw_series(std::iter::once(PathElement::new(line, BLACK.stroke_width(2))))
                        .map_err(|e| fail(&e))?;
                }
            }
        }
        root.present().map_err(|e| fail(&e))?;
    }
    crate::write_png(path, w, h, &buffer)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bars_have_their_colours_and_whiskers() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bars.png");
        let bars = [
            Bar {
                label: "a".into(),
                value: 0.12,
                interval: Some((0.10, 0.14)),
            },
            Bar {
                label: "b".into(),
                value: 0.2,
                interval: None,
            },
            Bar {
                label: "nan".into(),
                value: f64::NAN,
                interval: None,
            },
        ];
        bar_chart(&path, &PlotSpec::new("EPE", "config", "EPE [m]"), &bars).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        let blueish = img.pixels().filter(|p| p.0[2] > 150 && p.0[0] < 120).count();
        assert!(blueish > 1000, "{blueish} pixels of the first bar");
        assert_eq!(img.width(), 900, "three short labels keep the asked width");

        let many: Vec<Bar> = (0..14)
            .map(|i| Bar {
                label: format!("cmflow-olc-{i:02}"),
                ..bars[0].clone()
            })
            .collect();
        bar_chart(&path, &PlotSpec::new("EPE", "config", "EPE [m]"), &many).unwrap();
        let wide = image::open(&path).unwrap().to_rgb8();
        assert_eq!(wide.width(), 100 + 14 * (20 + 7 * 13), "14 labels of 13 characters");
    }

    #[test]
    fn a_plot_has_ink_in_each_series_colour() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("loss.png");
        let red: Color = [220, 30, 30];
        let mut s = Series::new("train", (0..10).map(|i| (i as f64, 1.0 / (1.0 + i as f64))).collect());
        s.color = Some(red);
        s.markers = true;
        let t = Series::new("val", vec![(0.0, 0.8), (9.0, f64::NAN), (5.0, 0.3)]);
        line_plot(&path, &PlotSpec::new("loss", "epoch", "loss"), &[s, t]).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (900, 600));
        let reds = img.pixels().filter(|p| p.0 == red).count();
        assert!(reds > 100, "{reds} red pixels");
        let dark = img.pixels().filter(|p| p.0.iter().all(|&c| c < 60)).count();
        assert!(dark > 500, "axes and text should draw dark pixels, got {dark}");
    }

    #[test]
    fn equal_axes_use_one_scale_and_empty_input_still_draws() {
        let series = [Series::new("path", vec![(0.0, 0.0), (100.0, 10.0)])];
        let mut spec = PlotSpec::new("t", "x", "y");
        spec.equal_axes = true;
        let ((x0, x1), (y0, y1)) = ranges(&series, &spec);
        let sx = (x1 - x0) / f64::from(spec.width);
        let sy = (y1 - y0) / f64::from(spec.height);
        assert!((sx - sy).abs() < 1e-12 && x0 <= 0.0 && x1 >= 100.0 && y0 <= 0.0 && y1 >= 10.0);
        let dir = tempfile::tempdir().unwrap();
        line_plot(&dir.path().join("e.png"), &spec, &[]).unwrap();
    }
}
