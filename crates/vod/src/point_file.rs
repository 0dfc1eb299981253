//! A radar cloud in no known layout, for `cmflow infer --pc1 A --pc2 B`: a float32 binary
//! (row-major, one record of C numbers per point, as VoD's and TJ4DRadSet's `.bin` scans) or a
//! NumPy `.npy` 2-D array (float32 or float64, C order), its columns named by the user, read
//! into cmflow's point layout `x y z RCS v_r`.

use std::path::Path;
use std::str::FromStr;

use crate::VodError;

/// What one column of a point file holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PointColumn {
    X,
    Y,
    Z,
    /// The radial (Doppler) velocity, m/s, as measured (not ego-compensated).
    RadialVelocity,
    /// The radar cross-section (dBsm), or what the radar reports in its place.
    Rcs,
    /// Read past.
    Ignored,
}

/// The columns of a point file, in file order (`x,y,z,v_r,rcs,_`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PointColumns(Vec<PointColumn>);

impl FromStr for PointColumns {
    type Err = String;

    /// Names separated by commas: `x`, `y`, `z`, `v_r` (also `vr`, `doppler`), `rcs`; any other
    /// name (`_`, `range`, `power`…) is a column read past. `x`, `y`, `z` and `v_r` must each
    /// appear once; `rcs` at most once.
    fn from_str(s: &str) -> Result<Self, String> {
        let columns: Vec<PointColumn> = s
            .split(',')
            .map(|name| match name.trim().to_ascii_lowercase().as_str() {
                "x" => PointColumn::X,
                "y" => PointColumn::Y,
                "z" => PointColumn::Z,
                "v_r" | "vr" | "doppler" => PointColumn::RadialVelocity,
                "rcs" => PointColumn::Rcs,
                _ => PointColumn::Ignored,
            })
            .collect();
        let count = |c: PointColumn| columns.iter().filter(|&&k| k == c).count();
        for (column, name) in [
            (PointColumn::X, "x"),
            (PointColumn::Y, "y"),
            (PointColumn::Z, "z"),
            (PointColumn::RadialVelocity, "v_r"),
        ] {
            if count(column) != 1 {
                return Err(format!("{s:?}: column {name} must appear exactly once"));
            }
        }
        if count(PointColumn::Rcs) > 1 {
            return Err(format!("{s:?}: column rcs appears more than once"));
        }
        Ok(Self(columns))
    }
}

impl PointColumns {
    /// Numbers per point.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Whether the file has an RCS column (without one, cmflow's RCS feature is 0).
    pub fn has_rcs(&self) -> bool {
        self.0.contains(&PointColumn::Rcs)
    }

    /// One record of the file as cmflow's `x y z RCS v_r`.
    fn point(&self, record: &[f64]) -> [f32; 5] {
        let mut p = [0.0f32; 5];
        for (column, &value) in self.0.iter().zip(record) {
            let slot = match column {
                PointColumn::X => 0,
                PointColumn::Y => 1,
                PointColumn::Z => 2,
                PointColumn::Rcs => 3,
                PointColumn::RadialVelocity => 4,
                PointColumn::Ignored => continue,
            };
            p[slot] = value as f32;
        }
        p
    }
}

/// Reads the points of `path` (`.npy` by its extension, else float32 binary) with `columns`.
/// A file that is not a whole number of records, an array of another width or type, a
/// non-finite number in a used column, or no points at all is an error naming the file.
pub fn read_point_file(path: &Path, columns: &PointColumns) -> Result<Vec<[f32; 5]>, VodError> {
    let bytes = std::fs::read(path).map_err(|e| VodError::io(path, e))?;
    let is_npy = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("npy"));
    let values = if is_npy {
        npy_values(path, &bytes, columns.len())?
    } else {
        binary_values(path, &bytes, columns.len())?
    };
    if values.is_empty() {
        return Err(VodError::format(path, "no points"));
    }
    let mut points = Vec::with_capacity(values.len() / columns.len());
    for (index, record) in values.chunks_exact(columns.len()).enumerate() {
        let used_finite = columns
            .0
            .iter()
            .zip(record)
            .all(|(c, v)| *c == PointColumn::Ignored || v.is_finite());
        if !used_finite {
            return Err(VodError::format(path, format!("point {index} has a non-finite value")));
        }
        points.push(columns.point(record));
    }
    Ok(points)
}

fn binary_values(path: &Path, bytes: &[u8], width: usize) -> Result<Vec<f64>, VodError> {
    let record = 4 * width;
    if !bytes.len().is_multiple_of(record) {
        return Err(VodError::format(
            path,
            format!(
                "{} bytes is not a whole number of {width}-column float32 records ({record} bytes each); check --columns",
                bytes.len()
            ),
        ));
    }
    Ok(bytes
        .chunks_exact(4)
        .map(|b| f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])))
        .collect())
}

/// The header of a NumPy `.npy` file (format versions 1–3): its element type, order, shape,
/// and where the data starts.
struct NpyHeader {
    descr: String,
    fortran_order: bool,
    shape: Vec<u64>,
    data_offset: usize,
}

/// Parses the fixed `.npy` header: magic, version, header length, then a Python dict literal
/// with the keys `descr`, `fortran_order` and `shape`. Written here rather than taken from a
/// crate: the one maintained reader (`npyz`) brings a Python-literal parser and a
/// stack-switching crate with assembly into the lowest reader crate, for three keys.
fn npy_header(bytes: &[u8]) -> Result<NpyHeader, String> {
    let rest = bytes.strip_prefix(b"\x93NUMPY").ok_or("no .npy magic (\\x93NUMPY)")?;
    let (length, offset): (usize, usize) = match rest {
        [1, _, a, b, ..] => (usize::from(u16::from_le_bytes([*a, *b])), 10),
        [2 | 3, _, a, b, c, d, ..] => (u32::from_le_bytes([*a, *b, *c, *d]) as usize, 12),
        [major, ..] => return Err(format!("format version {major} (expected 1, 2 or 3)")),
        [] => return Err("the file ends after its magic".into()),
    };
    let text = bytes
        .get(offset..offset.saturating_add(length))
        .ok_or("the header is cut short")?;
    let text = std::str::from_utf8(text).map_err(|_| "the header is not text")?;
    let value = |key: &str| -> Result<&str, String> {
        let at = text
            .find(&format!("'{key}'"))
            .ok_or(format!("the header has no '{key}'"))?;
        let after = text[at + key.len() + 2..].trim_start();
        after
            .strip_prefix(':')
            .map(str::trim_start)
            .ok_or(format!("'{key}' has no value"))
    };
    let descr = value("descr")?;
    let descr = descr
        .strip_prefix('\'')
        .and_then(|d| d.split('\'').next())
        .ok_or("'descr' is not a quoted type")?
        .to_string();
    let fortran_order = value("fortran_order")?.starts_with("True");
    let shape = value("shape")?;
    let inner = shape
        .strip_prefix('(')
        .and_then(|s| s.split(')').next())
        .ok_or("'shape' is not a tuple")?;
    let shape = inner
        .split(',')
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .map(|t| {
            t.parse::<u64>()
                .map_err(|_| format!("shape entry {t:?} is not a count"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(NpyHeader {
        descr,
        fortran_order,
        shape,
        data_offset: offset + length,
    })
}

fn npy_values(path: &Path, bytes: &[u8], width: usize) -> Result<Vec<f64>, VodError> {
    let bad = |message: String| VodError::format(path, message);
    let header = npy_header(bytes).map_err(|e| bad(format!("not a NumPy .npy file: {e}")))?;
    let shape = &header.shape;
    if shape.len() != 2 || shape[1] != width as u64 {
        return Err(bad(format!(
            "array of shape {shape:?}, expected (points, {width}) for the {width} columns given"
        )));
    }
    if header.fortran_order {
        return Err(bad(
            "a Fortran-order array; save it in C order (numpy.ascontiguousarray)".into(),
        ));
    }
    let (item, big_endian) = match header.descr.as_str() {
        "<f4" | "=f4" => (4, false),
        ">f4" => (4, true),
        "<f8" | "=f8" => (8, false),
        ">f8" => (8, true),
        other => return Err(bad(format!("array of type {other}, expected float32 or float64"))),
    };
    let data = &bytes[header.data_offset.min(bytes.len())..];
    let claimed = shape[0].saturating_mul(width as u64).saturating_mul(item as u64);
    if claimed != data.len() as u64 {
        // Checked before reading: a header's shape alone never sizes an allocation.
        return Err(bad(format!(
            "the header says {} points ({claimed} bytes of data) but the file holds {} bytes of data",
            shape[0],
            data.len()
        )));
    }
    let number = |b: &[u8]| -> f64 {
        match (item, big_endian) {
            (4, false) => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            (4, true) => f64::from(f32::from_be_bytes([b[0], b[1], b[2], b[3]])),
            (_, false) => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
            (_, true) => f64::from_be_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        }
    };
    Ok(data.chunks_exact(item).map(number).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::npy_bytes;

    fn write(dir: &Path, name: &str, bytes: &[u8]) -> std::path::PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        path
    }

    fn f32_bytes(values: &[f32]) -> Vec<u8> {
        values.iter().flat_map(|v| v.to_le_bytes()).collect()
    }

    #[test]
    fn columns_are_named_once_and_mapped_into_cmflows_order() {
        let columns: PointColumns = "x,y,z,v_r,range,power,alpha,beta".parse().unwrap();
        assert_eq!((columns.len(), columns.has_rcs()), (8, false));
        assert!("x,y,z".parse::<PointColumns>().unwrap_err().contains("v_r"));
        assert!("x,x,y,z,v_r".parse::<PointColumns>().unwrap_err().contains("x"));
        assert!("x,y,z,v_r,rcs,rcs".parse::<PointColumns>().unwrap_err().contains("rcs"));
        let dir = tempfile::tempdir().unwrap();
        let columns: PointColumns = "rcs,x,y,z,_,v_r".parse().unwrap();
        let path = write(dir.path(), "a.bin", &f32_bytes(&[7.0, 1.0, 2.0, 3.0, 99.0, -4.0]));
        assert_eq!(read_point_file(&path, &columns).unwrap(), [[1.0, 2.0, 3.0, 7.0, -4.0]]);
    }

    #[test]
    fn npy_files_of_float32_and_float64_read_like_binaries() {
        let dir = tempfile::tempdir().unwrap();
        let columns: PointColumns = "x,y,z,v_r".parse().unwrap();
        let values = [1.0f32, 2.0, 3.0, -1.5, 4.0, 5.0, 6.0, 0.5];
        let expected = vec![[1.0, 2.0, 3.0, 0.0, -1.5], [4.0, 5.0, 6.0, 0.0, 0.5]];
        let f4 = write(dir.path(), "a.npy", &npy_bytes("<f4", (2, 4), &f32_bytes(&values)));
        assert_eq!(read_point_file(&f4, &columns).unwrap(), expected);
        let f8: Vec<u8> = values.iter().flat_map(|v| f64::from(*v).to_le_bytes()).collect();
        let f8 = write(dir.path(), "b.npy", &npy_bytes("<f8", (2, 4), &f8));
        assert_eq!(read_point_file(&f8, &columns).unwrap(), expected);
        let be: Vec<u8> = values.iter().flat_map(|v| f64::from(*v).to_be_bytes()).collect();
        let be = write(dir.path(), "c.npy", &npy_bytes(">f8", (2, 4), &be));
        assert_eq!(read_point_file(&be, &columns).unwrap(), expected);
    }

    #[test]
    fn malformed_files_are_named_with_their_problem() {
        let dir = tempfile::tempdir().unwrap();
        let columns: PointColumns = "x,y,z,v_r".parse().unwrap();
        let mut fortran = npy_bytes("<f4", (1, 4), &f32_bytes(&[0.0; 4]));
        let at = fortran.windows(5).position(|w| w == b"False").unwrap();
        fortran.splice(at..at + 5, *b"True ");
        let cases: Vec<(std::path::PathBuf, &str)> = vec![
            (write(dir.path(), "short.bin", &f32_bytes(&[1.0; 6])), "whole number"),
            (write(dir.path(), "empty.bin", &[]), "no points"),
            (
                write(dir.path(), "nan.bin", &f32_bytes(&[1.0, f32::NAN, 0.0, 0.0])),
                "non-finite",
            ),
            (write(dir.path(), "text.npy", b"x,y,z\n1,2,3\n"), "not a NumPy"),
            (
                write(dir.path(), "wide.npy", &npy_bytes("<f4", (1, 5), &f32_bytes(&[0.0; 5]))),
                "shape",
            ),
            (
                write(dir.path(), "int.npy", &npy_bytes("<i4", (1, 4), &[0; 16])),
                "float32 or float64",
            ),
            (
                write(dir.path(), "cut.npy", &npy_bytes("<f4", (2, 4), &f32_bytes(&[0.0; 5]))),
                "header says 2 points",
            ),
            (write(dir.path(), "v9.npy", b"\x93NUMPY\x09\x00"), "format version 9"),
            (write(dir.path(), "fortran.npy", &fortran), "Fortran"),
            (
                write(dir.path(), "huge.npy", &npy_bytes("<f4", (1 << 40, 4), &[])),
                "header says",
            ),
        ];
        for (path, needle) in cases {
            let err = read_point_file(&path, &columns).unwrap_err().to_string();
            assert!(
                err.contains(needle) && err.contains(path.to_str().unwrap()),
                "{needle}: {err}"
            );
        }
        let missing = read_point_file(&dir.path().join("none.bin"), &columns).unwrap_err();
        assert!(missing.is_missing());
    }
}
