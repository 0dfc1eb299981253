//! Reports: Markdown tables laid out like the paper's Table 1 (plus a second table with the
//! segmentation, ego-motion, official-MRNE and three-way columns), a reader for such tables,
//! and per-frame CSV / JSON files written atomically.

use std::path::Path;

use serde::Serialize;

use crate::{EvalError, FrameMetrics, Summary};

/// Shown for a metric that no frame defines.
pub const MISSING: &str = "–";

/// Decimals of every numeric cell.
const DECIMALS: usize = 4;

fn cell(value: Option<f64>) -> String {
    value.map_or_else(|| MISSING.to_owned(), |v| format!("{v:.DECIMALS$}"))
}

/// A method name as a cell: `|` would end the cell, so it is escaped.
fn name_cell(name: &str) -> String {
    name.replace('|', "\\|")
}

fn table(header: &[&str], rows: impl Iterator<Item = Vec<String>>) -> String {
    let mut out = format!("| {} |\n", header.join(" | "));
    let align: Vec<&str> = (0..header.len())
        .map(|i| if i == 0 { ":---" } else { "---:" })
        .collect();
    out.push_str(&format!("| {} |\n", align.join(" | ")));
    for row in rows {
        out.push_str(&format!("| {} |\n", row.join(" | ")));
    }
    out
}

/// Table 1 of the paper: the scene-flow metrics (headline MRNE and 50-50 RNE).
pub fn flow_table(rows: &[(&str, &Summary)]) -> String {
    let header = [
        "Method",
        "EPE [m] ↓",
        "AccS ↑",
        "AccR ↑",
        "RNE [m] ↓",
        "MRNE [m] ↓",
        "SRNE [m] ↓",
        "50-50 RNE ↓",
        "SAS ↑",
        "RAS ↑",
    ];
    table(
        &header,
        rows.iter().map(|(name, s)| {
            let mut r = vec![name_cell(name)];
            r.extend(
                [
                    Some(s.epe),
                    Some(s.acc_s),
                    Some(s.acc_r),
                    Some(s.rne),
                    s.mrne,
                    s.srne,
                    s.rne_50_50,
                    Some(s.sas),
                    Some(s.ras),
                ]
                .map(cell),
            );
            r
        }),
    )
}

/// Segmentation (acc, official mIoU, mIoU over present classes, sen), ego motion (RTE, RAE), the official zero-filled MRNE and
/// 50-50 RNE, the three-way EPE and the frame count.
pub fn detail_table(rows: &[(&str, &Summary)]) -> String {
    let header = [
        "Method",
        "acc ↑",
        "mIoU ↑",
        "mIoU (present classes) ↑",
        "sen ↑",
        "RTE [m] ↓",
        "RAE [°] ↓",
        "MRNE official [m] ↓",
        "50-50 RNE official ↓",
        "EPE BS [m] ↓",
        "EPE FS [m] ↓",
        "EPE FD [m] ↓",
        "EPE 3-way [m] ↓",
        "frames",
    ];
    table(
        &header,
        rows.iter().map(|(name, s)| {
            let mut r = vec![name_cell(name)];
            r.extend(
                [
                    s.seg_acc,
                    s.miou,
                    s.miou_present,
                    s.sen,
                    s.rte_m,
                    s.rae_deg,
                    Some(s.mrne_official),
                    s.rne_50_50_official,
                    s.epe_bs,
                    s.epe_fs,
                    s.epe_fd,
                    s.epe_3way,
                ]
                .map(cell),
            );
            r.push(s.counts.frames.to_string());
            r
        }),
    )
}

/// Both tables, Table 1 first, separated by a blank line.
pub fn markdown_table(rows: &[(&str, &Summary)]) -> String {
    format!("{}\n{}", flow_table(rows), detail_table(rows))
}

/// Splits a table line into cells on unescaped `|`, unescaping `\|`.
fn split_cells(line: &str) -> Vec<String> {
    let mut cells = Vec::new();
    let mut current = String::new();
    let mut chars = line.trim().chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '\\' if chars.peek() == Some(&'|') => {
                current.push('|');
                chars.next();
            }
            '|' => cells.push(std::mem::take(&mut current)),
            _ => current.push(c),
        }
    }
    cells.push(current);
    // A line `| a | b |` splits into "", " a ", " b ", "": drop the outer empties.
    if cells.first().is_some_and(|c| c.trim().is_empty()) {
        cells.remove(0);
    }
    if cells.last().is_some_and(|c| c.trim().is_empty()) {
        cells.pop();
    }
    cells.into_iter().map(|c| c.trim().to_owned()).collect()
}

fn is_separator(cells: &[String]) -> bool {
    !cells.is_empty()
        && cells.iter().all(|c| {
            let core = c.trim_matches(':');
            !core.is_empty() && core.chars().all(|ch| ch == '-')
        })
}

/// The rows of the first Markdown table in `text` (header first, the `---` row dropped), each
/// a list of trimmed cells. Empty when `text` has no table.
pub fn parse_markdown_table(text: &str) -> Vec<Vec<String>> {
    text.lines()
        .skip_while(|l| !l.trim_start().starts_with('|'))
        .take_while(|l| l.trim_start().starts_with('|'))
        .map(split_cells)
        .filter(|cells| !is_separator(cells))
        .collect()
}

fn csv_field(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_owned()
    }
}

fn opt<T: ToString>(v: Option<T>) -> String {
    v.map_or_else(String::new, |v| v.to_string())
}

/// Column names of [`per_frame_csv`].
pub const PER_FRAME_COLUMNS: [&str; 27] = [
    "id",
    "n_points",
    "n_moving",
    "n_static",
    "epe",
    "acc_s",
    "acc_r",
    "rne",
    "mrne",
    "srne",
    "rne_50_50",
    "sas",
    "ras",
    "seg_acc",
    "miou",
    "miou_present",
    "sen",
    "rte_m",
    "rae_deg",
    "ego_trusted",
    "epe_bs",
    "epe_fs",
    "epe_fd",
    "epe_3way",
    "n_bs",
    "n_fs",
    "n_fd",
];

fn frame_row(f: &FrameMetrics) -> Vec<String> {
    vec![
        csv_field(&f.id),
        f.n_points.to_string(),
        f.n_moving.to_string(),
        f.n_static.to_string(),
        f.epe.to_string(),
        f.acc_s.to_string(),
        f.acc_r.to_string(),
        f.rne.to_string(),
        opt(f.mrne),
        opt(f.srne),
        opt(f.rne_50_50),
        f.sas.to_string(),
        f.ras.to_string(),
        opt(f.seg_acc),
        opt(f.miou),
        opt(f.miou_present),
        opt(f.sen),
        opt(f.rte_m),
        opt(f.rae_deg),
        f.ego_trusted.to_string(),
        opt(f.epe_bs),
        opt(f.epe_fs),
        opt(f.epe_fd),
        opt(f.epe_3way),
        opt(f.n_bs),
        opt(f.n_fs),
        opt(f.n_fd),
    ]
}

/// One CSV line per frame, with a header. Undefined metrics are empty cells; numbers are
/// written in Rust's shortest round-trip form.
pub fn per_frame_csv(frames: &[FrameMetrics]) -> String {
    let mut out = PER_FRAME_COLUMNS.join(",");
    out.push('\n');
    for f in frames {
        out.push_str(&frame_row(f).join(","));
        out.push('\n');
    }
    out
}

/// Writes [`per_frame_csv`] atomically.
pub fn write_per_frame_csv(path: &Path, frames: &[FrameMetrics]) -> Result<(), EvalError> {
    cmflow_vod::write_atomic(path, per_frame_csv(frames).as_bytes())?;
    Ok(())
}

/// Writes any serialisable value (a [`Summary`], the frame list) as pretty JSON, atomically.
pub fn write_json<T: Serialize + ?Sized>(path: &Path, value: &T) -> Result<(), EvalError> {
    let mut bytes = serde_json::to_vec_pretty(value).map_err(|source| EvalError::Json {
        path: path.to_owned(),
        source,
    })?;
    bytes.push(b'\n');
    cmflow_vod::write_atomic(path, &bytes)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_split_on_unescaped_bars_only() {
        assert_eq!(split_cells("| a \\| b | 1.0 |"), vec!["a | b", "1.0"]);
        assert_eq!(split_cells("|x|"), vec!["x"]);
        assert!(is_separator(&split_cells("| :--- | ---: |")));
        assert!(!is_separator(&split_cells("| – | 1 |")));
    }

    #[test]
    fn first_table_only_and_no_table() {
        let text = "intro\n\n| h1 | h2 |\n|---|---|\n| a | b |\n\n| other |\n|---|\n| c |\n";
        assert_eq!(parse_markdown_table(text), vec![vec!["h1", "h2"], vec!["a", "b"]]);
        assert!(parse_markdown_table("no table here").is_empty());
    }

    #[test]
    fn csv_quotes_awkward_ids() {
        assert_eq!(csv_field("a,b"), "\"a,b\"");
        assert_eq!(csv_field("say \"hi\""), "\"say \"\"hi\"\"\"");
        assert_eq!(csv_field("delft_4/00100_00101"), "delft_4/00100_00101");
    }
}
