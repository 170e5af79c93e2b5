//! The run directory: every file written atomically (a temporary file, then
//! a rename), so an interrupted run never leaves a half-written file and
//! `--resume` loses nothing that was reported as saved.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize, de::DeserializeOwned};

use crate::error::{PilcoError, Result};

/// Format tag and version of a run directory (in `run.json`).
pub const RUN_FORMAT: &str = "pilco.run";
/// Version of the run-directory layout; another version is refused on resume.
pub const RUN_VERSION: u32 = 1;

/// What `run.json` records.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunInfo {
    /// Always [`RUN_FORMAT`].
    pub format: String,
    /// [`RUN_VERSION`] of the program that wrote it.
    pub version: u32,
    /// Version of the `pilco` crate that wrote it.
    pub crate_version: String,
}

/// A run directory.
#[derive(Debug, Clone)]
pub struct RunDir {
    path: PathBuf,
}

impl RunDir {
    /// Opens `path` for a new run: creates it if needed and refuses one that
    /// already holds a run (use [`RunDir::open`]).
    pub fn create(path: &Path) -> Result<Self> {
        std::fs::create_dir_all(path).map_err(PilcoError::io(path))?;
        let dir = Self {
            path: path.to_path_buf(),
        };
        if dir.file("run.json").exists() {
            return Err(PilcoError::RunDir {
                path: path.to_path_buf(),
                message: "already holds a run; pass --resume to continue it or choose another --out".into(),
            });
        }
        dir.write_json(
            "run.json",
            &RunInfo {
                format: RUN_FORMAT.into(),
                version: RUN_VERSION,
                crate_version: env!("CARGO_PKG_VERSION").into(),
            },
        )?;
        Ok(dir)
    }

    /// Opens an existing run directory, checking its format and version.
    pub fn open(path: &Path) -> Result<Self> {
        let dir = Self {
            path: path.to_path_buf(),
        };
        if !path.is_dir() {
            return Err(PilcoError::RunDir {
                path: path.to_path_buf(),
                message: "does not exist".into(),
            });
        }
        let info: RunInfo = dir.read_json("run.json")?;
        if info.format != RUN_FORMAT || info.version != RUN_VERSION {
            return Err(PilcoError::RunDir {
                path: path.to_path_buf(),
                message: format!(
                    "was written as `{}` version {} (by pilco {}); this program reads `{RUN_FORMAT}` version {RUN_VERSION}",
                    info.format, info.version, info.crate_version
                ),
            });
        }
        Ok(dir)
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The path of a file in the directory.
    pub fn file(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    /// Writes `bytes` to `name` atomically.
    pub fn write_atomic(&self, name: &str, bytes: &[u8]) -> Result<()> {
        write_atomic(&self.file(name), bytes)
    }

    /// Writes a value as pretty JSON, atomically.
    pub fn write_json<T: Serialize>(&self, name: &str, value: &T) -> Result<()> {
        let text = serde_json::to_string_pretty(value).map_err(|e| PilcoError::CorruptFile {
            path: self.file(name),
            message: format!("could not serialise: {e}"),
        })?;
        self.write_atomic(name, text.as_bytes())
    }

    /// Reads a file as text.
    pub fn read_text(&self, name: &str) -> Result<String> {
        let path = self.file(name);
        std::fs::read_to_string(&path).map_err(PilcoError::io(&path))
    }

    /// Reads a JSON file; a malformed one is an error naming the file.
    pub fn read_json<T: DeserializeOwned>(&self, name: &str) -> Result<T> {
        let text = self.read_text(name)?;
        serde_json::from_str(&text).map_err(|e| PilcoError::CorruptFile {
            path: self.file(name),
            message: e.to_string(),
        })
    }
}

/// Writes `bytes` to `path` atomically: to `.<name>.tmp` beside it, then
/// renamed over it.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    std::fs::write(&tmp, bytes).map_err(PilcoError::io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(PilcoError::io(path))
}
