//! Saving and loading trained models as JSON.
//!
//! A file holds a `format` name, a format `version` (checked first, so a
//! file of another version is reported as such rather than as a schema
//! error), the configuration, the training data in data units, and per
//! output the standardisation and the hyperparameters in model units (the
//! exact values the posterior is computed from, so a loaded model predicts
//! bit for bit as the saved one). The posterior itself is not stored: it is
//! recomputed on first use. Loading validates every shape and value and
//! says what is wrong.

use std::path::Path;

use ad_core::matrix_io::MatrixData;
use faer::Mat;
use serde::{Deserialize, Serialize};

use crate::config::GpConfig;
use crate::data::Standardization;
use crate::error::{GpError, Result};
use crate::exact::ExactGp;
use crate::hyper::Hyperparameters;
use crate::multi::MultiOutputGp;

/// The format version this library writes and reads.
pub const FORMAT_VERSION: u32 = 1;

const EXACT_FORMAT: &str = "gp.exact";
const MULTI_FORMAT: &str = "gp.multi_output";

/// One output's saved state.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct OutputFile {
    standardization: Standardization,
    /// Model units.
    hyperparameters: Hyperparameters,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    format: String,
    version: u32,
    config: GpConfig,
    /// `n x E`, data units.
    inputs: MatrixData,
    /// `n x D`, data units.
    targets: MatrixData,
    outputs: Vec<OutputFile>,
}

fn invalid(reason: impl Into<String>) -> GpError {
    GpError::InvalidFile { reason: reason.into() }
}

fn output_file(gp: &ExactGp) -> OutputFile {
    OutputFile {
        standardization: gp.standardization().clone(),
        hyperparameters: gp.model_hyperparameters().clone(),
    }
}

fn to_json(file: &ModelFile) -> Result<String> {
    Ok(serde_json::to_string_pretty(file)?)
}

/// Parses and validates a file of the given format into its parts.
fn parse(json: &str, format: &str) -> Result<(ModelFile, Mat<f64>, Mat<f64>)> {
    let value: serde_json::Value = serde_json::from_str(json)?;
    let obj = value
        .as_object()
        .ok_or_else(|| invalid("the file is not a JSON object"))?;
    let version = obj.get("version").ok_or_else(|| invalid("missing field `version`"))?;
    let version = version
        .as_u64()
        .ok_or_else(|| invalid(format!("`version` must be a non-negative integer, got {version}")))?;
    if version != u64::from(FORMAT_VERSION) {
        return Err(GpError::UnsupportedVersion {
            found: u32::try_from(version).unwrap_or(u32::MAX),
            supported: FORMAT_VERSION,
        });
    }
    match obj.get("format").and_then(|f| f.as_str()) {
        Some(f) if f == format => {}
        Some(f) => {
            return Err(invalid(format!(
                "`format` is \"{f}\", expected \"{format}\" (wrong model type for this loader?)"
            )));
        }
        None => return Err(invalid("missing string field `format`")),
    }
    let file: ModelFile = serde_json::from_value(value)?;
    file.config.validate().map_err(|e| invalid(format!("config: {e}")))?;
    let x = file.inputs.to_mat().map_err(|e| invalid(format!("inputs: {e}")))?;
    let y = file.targets.to_mat().map_err(|e| invalid(format!("targets: {e}")))?;
    crate::data::validate_training(x.as_ref(), y.as_ref(), y.ncols()).map_err(|e| invalid(e.to_string()))?;
    if file.outputs.len() != y.ncols() {
        return Err(invalid(format!(
            "{} output records for {} target columns",
            file.outputs.len(),
            y.ncols()
        )));
    }
    for (a, o) in file.outputs.iter().enumerate() {
        o.standardization
            .validate(x.ncols())
            .map_err(|e| invalid(format!("output {a}: {e}")))?;
        o.hyperparameters
            .validate(x.ncols())
            .map_err(|e| invalid(format!("output {a}: {e}")))?;
    }
    Ok((file, x, y))
}

fn build_output(file: &ModelFile, x: &Mat<f64>, y: &Mat<f64>, a: usize) -> ExactGp {
    let o = &file.outputs[a];
    ExactGp::from_parts(
        file.config.clone(),
        x.clone(),
        y.as_ref().subcols(a, 1).to_owned(),
        o.standardization.clone(),
        o.hyperparameters.clone(),
        a,
    )
}

fn write(path: &Path, json: &str) -> Result<()> {
    std::fs::write(path, json).map_err(|source| GpError::Io {
        path: path.display().to_string(),
        source,
    })
}

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| GpError::Io {
        path: path.display().to_string(),
        source,
    })
}

impl ExactGp {
    /// The model as JSON (format `gp.exact`, version [`FORMAT_VERSION`]).
    pub fn to_json(&self) -> Result<String> {
        to_json(&ModelFile {
            format: EXACT_FORMAT.into(),
            version: FORMAT_VERSION,
            config: self.config().clone(),
            inputs: MatrixData::from_mat(self.inputs()),
            targets: MatrixData::from_mat(self.targets()),
            outputs: vec![output_file(self)],
        })
    }

    /// A model from [`to_json`](Self::to_json) output; every shape and value
    /// is checked.
    pub fn from_json(json: &str) -> Result<Self> {
        let (file, x, y) = parse(json, EXACT_FORMAT)?;
        if y.ncols() != 1 {
            return Err(invalid(format!(
                "a single-output model has 1 target column, the file has {}",
                y.ncols()
            )));
        }
        Ok(build_output(&file, &x, &y, 0))
    }

    /// Writes [`to_json`](Self::to_json) to `path`.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        write(path.as_ref(), &self.to_json()?)
    }

    /// Reads a model written by [`save`](Self::save).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        Self::from_json(&read(path.as_ref())?)
    }
}

impl MultiOutputGp {
    /// The model as JSON (format `gp.multi_output`, version
    /// [`FORMAT_VERSION`]).
    pub fn to_json(&self) -> Result<String> {
        let first = self.output(0);
        let (n, d) = (self.len(), self.num_outputs());
        let targets = Mat::from_fn(n, d, |i, a| self.output(a).targets()[(i, 0)]);
        to_json(&ModelFile {
            format: MULTI_FORMAT.into(),
            version: FORMAT_VERSION,
            config: first.config().clone(),
            inputs: MatrixData::from_mat(first.inputs()),
            targets: MatrixData::from_mat(targets.as_ref()),
            outputs: self.outputs().iter().map(output_file).collect(),
        })
    }

    /// A model from [`to_json`](Self::to_json) output; every shape and value
    /// is checked.
    pub fn from_json(json: &str) -> Result<Self> {
        let (file, x, y) = parse(json, MULTI_FORMAT)?;
        let outputs = (0..y.ncols()).map(|a| build_output(&file, &x, &y, a)).collect();
        Ok(MultiOutputGp::from_outputs(outputs))
    }

    /// Writes [`to_json`](Self::to_json) to `path`.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        write(path.as_ref(), &self.to_json()?)
    }

    /// Reads a model written by [`save`](Self::save).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        Self::from_json(&read(path.as_ref())?)
    }
}
