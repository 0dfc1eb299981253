//! Loss curves of training runs (`cmflow curves` and the demo report).

use std::path::Path;

use cmflow_nn::train::EpochLog;
use cmflow_viz::{PlotSpec, Series, VizError, line_plot};

fn with_markers(mut s: Series) -> Series {
    s.markers = true;
    s
}

/// Two pictures per set of runs: the training loss and the validation EPE per epoch.
pub fn write_curves(runs: &[(&str, &[EpochLog])], loss_png: &Path, val_png: &Path) -> Result<(), VizError> {
    let loss: Vec<Series> = runs
        .iter()
        .map(|(name, log)| {
            let points = log
                .iter()
                .map(|e| (e.epoch as f64 + 1.0, f64::from(e.train.total)))
                .collect();
            with_markers(Series::new(format!("{name} (train loss)"), points))
        })
        .collect();
    line_plot(
        loss_png,
        &PlotSpec::new("Training loss per epoch", "epoch", "loss"),
        &loss,
    )?;
    let val: Vec<Series> = runs
        .iter()
        .map(|(name, log)| {
            let points = log
                .iter()
                .filter_map(|e| e.val.map(|v| (e.epoch as f64 + 1.0, v.epe)))
                .collect();
            with_markers(Series::new(format!("{name} (val EPE)"), points))
        })
        .collect();
    line_plot(
        val_png,
        &PlotSpec::new("Validation end-point error per epoch", "epoch", "EPE [m]"),
        &val,
    )?;
    Ok(())
}
