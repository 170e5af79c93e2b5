//! Saving and loading trained models as JSON, as `gp` does.
//!
//! A file holds a `format` name (`"dkl.gp"` or `"dkl.multi"`), a format
//! `version` (checked first, so a file of another version is reported as
//! such rather than as a schema error), the configuration, the base kernel,
//! the training data in data units, every network (weights, batch-norm
//! parameters and running statistics) and per output the standardisation
//! and the hyperparameters in model units. The posterior is not stored: it
//! is recomputed on first use, and predicts bit for bit as the saved
//! model's (floats are written and parsed exactly). Loading validates every
//! shape and value and says what is wrong.

use std::path::Path;

use ad_core::matrix_io::MatrixData;
use faer::Mat;
use gp::{Hyperparameters, KernelKind, Standardization};
use serde::{Deserialize, Serialize};

use crate::batchnorm::BatchNorm;
use crate::config::{Activation, DklConfig};
use crate::error::{DklError, Result};
use crate::kernel::DeepKernel;
use crate::linear::Linear;
use crate::mlp::{HiddenLayer, Mlp};
use crate::model::{DklGp, check_hypers};
use crate::multi::{Layout, MultiDkl, Shared};

/// The format version this library writes and reads.
pub const FORMAT_VERSION: u32 = 1;

const SINGLE_FORMAT: &str = "dkl.gp";
const MULTI_FORMAT: &str = "dkl.multi";

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LinearFile {
    /// `in x out`.
    weight: MatrixData,
    /// `1 x out`.
    bias: MatrixData,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct BatchNormFile {
    gamma: Vec<f64>,
    beta: Vec<f64>,
    running_mean: Vec<f64>,
    running_var: Vec<f64>,
    momentum: f64,
    eps: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct HiddenFile {
    linear: LinearFile,
    batch_norm: Option<BatchNormFile>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct NetworkFile {
    activation: Activation,
    hidden: Vec<HiddenFile>,
    output: LinearFile,
    /// Absent in files written before the option existed.
    #[serde(default)]
    skip_input: bool,
}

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
    config: DklConfig,
    kernel: KernelKind,
    shared_network: bool,
    /// `n x E`, data units.
    inputs: MatrixData,
    /// `n x D`, data units.
    targets: MatrixData,
    /// One per output, or one shared.
    networks: Vec<NetworkFile>,
    outputs: Vec<OutputFile>,
}

fn invalid(reason: impl Into<String>) -> DklError {
    DklError::InvalidFile { reason: reason.into() }
}

fn row_vec(m: &Mat<f64>) -> Vec<f64> {
    (0..m.ncols()).map(|k| m[(0, k)]).collect()
}

fn linear_file(l: &Linear) -> LinearFile {
    LinearFile {
        weight: MatrixData::from_mat(l.weight()),
        bias: MatrixData::from_mat(l.bias()),
    }
}

fn network_file(net: &Mlp) -> NetworkFile {
    NetworkFile {
        activation: net.activation(),
        hidden: net
            .hidden_layers()
            .iter()
            .map(|h| HiddenFile {
                linear: linear_file(&h.linear),
                batch_norm: h.norm.as_ref().map(|n| BatchNormFile {
                    gamma: row_vec(&n.gamma),
                    beta: row_vec(&n.beta),
                    running_mean: n.running_mean.clone(),
                    running_var: n.running_var.clone(),
                    momentum: n.momentum,
                    eps: n.eps,
                }),
            })
            .collect(),
        output: linear_file(net.output_layer()),
        skip_input: net.skip_input(),
    }
}

fn linear_from(f: &LinearFile, what: &str) -> Result<Linear> {
    let w = f.weight.to_mat().map_err(|e| invalid(format!("{what} weight: {e}")))?;
    let b = f.bias.to_mat().map_err(|e| invalid(format!("{what} bias: {e}")))?;
    if w.nrows() == 0 || w.ncols() == 0 {
        return Err(invalid(format!(
            "{what} weight has shape {} x {}",
            w.nrows(),
            w.ncols()
        )));
    }
    crate::data::check_finite("layer weights", w.as_ref()).map_err(|e| invalid(format!("{what}: {e}")))?;
    crate::data::check_finite("layer bias", b.as_ref()).map_err(|e| invalid(format!("{what}: {e}")))?;
    Linear::from_parts(w, b).map_err(|e| invalid(format!("{what}: {e}")))
}

fn network_from(f: &NetworkFile, k: usize) -> Result<Mlp> {
    let mut hidden = Vec::with_capacity(f.hidden.len());
    for (l, h) in f.hidden.iter().enumerate() {
        let linear = linear_from(&h.linear, &format!("network {k}, hidden layer {l}"))?;
        let norm = match &h.batch_norm {
            None => None,
            Some(b) => {
                let what = format!("network {k}, hidden layer {l}, batch norm");
                let c = linear.output_dim();
                if b.gamma.len() != c || b.beta.len() != c {
                    return Err(invalid(format!(
                        "{what}: {} gammas and {} betas for width {c}",
                        b.gamma.len(),
                        b.beta.len()
                    )));
                }
                if !(b.momentum > 0.0 && b.momentum <= 1.0 && b.eps > 0.0 && b.eps.is_finite()) {
                    return Err(invalid(format!(
                        "{what}: momentum {} must be in (0, 1] and eps {} positive",
                        b.momentum, b.eps
                    )));
                }
                if b.gamma
                    .iter()
                    .chain(&b.beta)
                    .chain(&b.running_mean)
                    .any(|v| !v.is_finite())
                {
                    return Err(invalid(format!("{what}: non-finite parameter or running mean")));
                }
                let mut n = BatchNorm::new(c, b.momentum, b.eps);
                n.gamma = Mat::from_fn(1, c, |_, j| b.gamma[j]);
                n.beta = Mat::from_fn(1, c, |_, j| b.beta[j]);
                n.set_running_stats(b.running_mean.clone(), b.running_var.clone())
                    .map_err(|e| invalid(format!("{what}: {e}")))?;
                Some(n)
            }
        };
        hidden.push(HiddenLayer { linear, norm });
    }
    let output = linear_from(&f.output, &format!("network {k}, output layer"))?;
    Mlp::from_layers(hidden, output, f.activation)
        .map(|net| net.with_skip_input(f.skip_input))
        .map_err(|e| invalid(format!("network {k}: {e}")))
}

/// A parsed file, its inputs and targets, and its networks.
type Parsed = (ModelFile, Mat<f64>, Mat<f64>, Vec<Mlp>);

/// Parses and validates a file of `format` into its parts.
fn parse(json: &str, format: &str) -> Result<Parsed> {
    let value: serde_json::Value = serde_json::from_str(json)?;
    let obj = value
        .as_object()
        .ok_or_else(|| invalid("the file is not a JSON object"))?;
    let version = obj.get("version").ok_or_else(|| invalid("missing field `version`"))?;
    let version = version
        .as_u64()
        .ok_or_else(|| invalid(format!("`version` must be a non-negative integer, got {version}")))?;
    if version != u64::from(FORMAT_VERSION) {
        return Err(DklError::UnsupportedVersion {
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
    let want_nets = if file.shared_network { 1 } else { y.ncols() };
    if file.networks.len() != want_nets {
        return Err(invalid(format!(
            "{} networks, expected {want_nets} (shared_network = {})",
            file.networks.len(),
            file.shared_network
        )));
    }
    let nets = file
        .networks
        .iter()
        .enumerate()
        .map(|(k, n)| network_from(n, k))
        .collect::<Result<Vec<_>>>()?;
    for (k, net) in nets.iter().enumerate() {
        if net.input_dim() != x.ncols() {
            return Err(invalid(format!(
                "network {k} takes {} inputs, the data has {}",
                net.input_dim(),
                x.ncols()
            )));
        }
    }
    for (a, o) in file.outputs.iter().enumerate() {
        o.standardization
            .validate(x.ncols())
            .map_err(|e| invalid(format!("output {a}: {e}")))?;
        let net = &nets[if file.shared_network { 0 } else { a }];
        check_hypers(&file.config, net, &o.hyperparameters).map_err(|e| invalid(format!("output {a}: {e}")))?;
    }
    Ok((file, x, y, nets))
}

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| DklError::Io {
        path: path.display().to_string(),
        source,
    })
}

fn write(path: &Path, json: &str) -> Result<()> {
    std::fs::write(path, json).map_err(|source| DklError::Io {
        path: path.display().to_string(),
        source,
    })
}

impl DklGp<KernelKind> {
    /// The model as JSON (see [`crate::io`]).
    pub fn to_json(&self) -> Result<String> {
        let file = ModelFile {
            format: SINGLE_FORMAT.into(),
            version: FORMAT_VERSION,
            config: self.config().clone(),
            kernel: *self.kernel().base(),
            shared_network: false,
            inputs: MatrixData::from_mat(self.inputs()),
            targets: MatrixData::from_mat(self.targets()),
            networks: vec![network_file(self.network())],
            outputs: vec![OutputFile {
                standardization: self.standardization().clone(),
                hyperparameters: self.model_hyperparameters().clone(),
            }],
        };
        Ok(serde_json::to_string_pretty(&file)?)
    }

    /// A model from [`to_json`](Self::to_json) output; every shape and
    /// value is checked.
    pub fn from_json(json: &str) -> Result<Self> {
        let (file, x, y, mut nets) = parse(json, SINGLE_FORMAT)?;
        if y.ncols() != 1 {
            return Err(invalid(format!(
                "a single-output model file has {} target columns",
                y.ncols()
            )));
        }
        let o = file
            .outputs
            .into_iter()
            .next()
            .ok_or_else(|| invalid("no output record"))?;
        let kernel = DeepKernel::new(file.kernel, nets.remove(0));
        Ok(DklGp::from_parts(
            file.config,
            kernel,
            x,
            y,
            o.standardization,
            o.hyperparameters,
            0,
        ))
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

impl MultiDkl<KernelKind> {
    /// The model as JSON (see [`crate::io`]).
    pub fn to_json(&self) -> Result<String> {
        let file = match &self.layout {
            Layout::Independent(o) => {
                let x = o[0].inputs();
                let y = Mat::from_fn(x.nrows(), o.len(), |i, a| o[a].targets()[(i, 0)]);
                ModelFile {
                    format: MULTI_FORMAT.into(),
                    version: FORMAT_VERSION,
                    config: o[0].config().clone(),
                    kernel: *o[0].kernel().base(),
                    shared_network: false,
                    inputs: MatrixData::from_mat(x),
                    targets: MatrixData::from_mat(y.as_ref()),
                    networks: o.iter().map(|m| network_file(m.network())).collect(),
                    outputs: o
                        .iter()
                        .map(|m| OutputFile {
                            standardization: m.standardization().clone(),
                            hyperparameters: m.model_hyperparameters().clone(),
                        })
                        .collect(),
                }
            }
            Layout::Shared(s) => ModelFile {
                format: MULTI_FORMAT.into(),
                version: FORMAT_VERSION,
                config: s.config.clone(),
                kernel: *s.kernel.base(),
                shared_network: true,
                inputs: MatrixData::from_mat(s.x.as_ref()),
                targets: MatrixData::from_mat(s.y.as_ref()),
                networks: vec![network_file(s.kernel.network())],
                outputs: s
                    .standardization
                    .iter()
                    .zip(&s.hypers)
                    .map(|(st, h)| OutputFile {
                        standardization: st.clone(),
                        hyperparameters: h.clone(),
                    })
                    .collect(),
            },
        };
        Ok(serde_json::to_string_pretty(&file)?)
    }

    /// A model from [`to_json`](Self::to_json) output; every shape and
    /// value is checked.
    pub fn from_json(json: &str) -> Result<Self> {
        let (file, x, y, nets) = parse(json, MULTI_FORMAT)?;
        if file.shared_network {
            let kernel = DeepKernel::new(
                file.kernel,
                nets.into_iter().next().ok_or_else(|| invalid("no network"))?,
            );
            let (st, h): (Vec<_>, Vec<_>) = file
                .outputs
                .into_iter()
                .map(|o| (o.standardization, o.hyperparameters))
                .unzip();
            return Ok(MultiDkl {
                layout: Layout::Shared(Box::new(Shared::from_saved(file.config, kernel, x, y, st, h))),
            });
        }
        let outputs = nets
            .into_iter()
            .zip(file.outputs)
            .enumerate()
            .map(|(a, (net, o))| {
                DklGp::from_parts(
                    file.config.clone(),
                    DeepKernel::new(file.kernel, net),
                    x.clone(),
                    y.subcols(a, 1).to_owned(),
                    o.standardization,
                    o.hyperparameters,
                    a,
                )
            })
            .collect();
        Ok(MultiDkl {
            layout: Layout::Independent(outputs),
        })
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
