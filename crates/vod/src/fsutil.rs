use std::io::Write;
use std::path::{Path, PathBuf};

use crate::{Result, VodError};

/// The temporary name next to `path` that an atomic write goes through (`.NAME.PID.tmp` in the
/// same folder, so the final rename stays on one file system). Parent folders are created.
pub fn temp_path_beside(path: &Path) -> Result<PathBuf> {
    let parent = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| VodError::io(parent, e))?;
    let name = path
        .file_name()
        .ok_or_else(|| VodError::format(path, "not a file path"))?
        .to_string_lossy();
    Ok(parent.join(format!(".{name}.{}.tmp", std::process::id())))
}

/// Writes `bytes` to `path` atomically: a temporary file in the same folder, flushed, then
/// renamed over the target, so a reader never sees a half-written file and a killed run
/// leaves at most a stray `.tmp` file. Parent folders are created.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = temp_path_beside(path)?;
    let result = (|| {
        let mut file = std::fs::File::create(&tmp)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        VodError::io(path, e)
    })
}

/// Reads a whole file, mapping errors to [`VodError`].
pub(crate) fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| VodError::io(path, e))
}

/// Reads a whole text file.
pub(crate) fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| VodError::io(path, e))
}
