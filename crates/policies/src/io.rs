//! Saving and loading trained policies as JSON.
//!
//! ```json
//! { "format": "dkl-pilco-policy", "version": 1,
//!   "policy": { "kind": "rbf", "action_max": [1.0], "squash": "tanh", ... } }
//! ```
//!
//! The file holds exactly the flat parameter blocks (matrices as
//! `{rows, cols, data}` with row-major `data`) and the settings, so a loaded
//! policy equals the saved one bit for bit (floats are written in shortest
//! round-trip form and parsed exactly). For the RBF policy the lengthscales
//! are stored as their unconstrained parameters `lengthscale_params`
//! (`l = 1e-3 + softplus(p)`). Loading checks the format tag and version
//! first, then every shape and value, and says what is wrong.

use std::path::Path;

use ad_core::matrix_io::MatrixData;
use serde::{Deserialize, Serialize};

use crate::any::AnyPolicy;
use crate::error::{PolicyError, Result};
use crate::linear::LinearPolicy;
use crate::mlp::{Activation, Layer, MlpPolicy};
use crate::policy::Policy;
use crate::rbf::{RbfOptions, RbfPolicy, RbfWeights};
use crate::squash::Squash;

/// The format tag of a saved policy.
pub const FORMAT: &str = "dkl-pilco-policy";

/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;

#[derive(Deserialize)]
struct Header {
    format: String,
    version: u32,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SavedPolicy {
    format: String,
    version: u32,
    policy: PolicyData,
}

#[derive(Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
enum PolicyData {
    Rbf(RbfData),
    Linear(LinearData),
    Mlp(MlpData),
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RbfData {
    action_max: Vec<f64>,
    squash: Squash,
    weights: RbfWeights,
    target_noise: f64,
    centres: MatrixData,
    targets: MatrixData,
    lengthscale_params: MatrixData,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LinearData {
    action_max: Vec<f64>,
    squash: Squash,
    weight: MatrixData,
    bias: Vec<f64>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct MlpData {
    action_max: Vec<f64>,
    squash: Squash,
    activation: Activation,
    layers: Vec<LayerData>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LayerData {
    weight: MatrixData,
    bias: Vec<f64>,
}

fn bias_vec(m: faer::MatRef<'_, f64>) -> Vec<f64> {
    (0..m.ncols()).map(|j| m[(0, j)]).collect()
}

impl AnyPolicy {
    fn to_data(&self) -> PolicyData {
        match self {
            AnyPolicy::Rbf(p) => PolicyData::Rbf(RbfData {
                action_max: p.action_max().to_vec(),
                squash: p.squash(),
                weights: p.weights(),
                target_noise: p.target_noise(),
                centres: MatrixData::from_mat(p.centres()),
                targets: MatrixData::from_mat(p.targets()),
                lengthscale_params: MatrixData::from_mat(p.lengthscale_params()),
            }),
            AnyPolicy::Linear(p) => PolicyData::Linear(LinearData {
                action_max: p.action_max().to_vec(),
                squash: p.squash(),
                weight: MatrixData::from_mat(p.weight()),
                bias: bias_vec(p.bias()),
            }),
            AnyPolicy::Mlp(p) => PolicyData::Mlp(MlpData {
                action_max: p.action_max().to_vec(),
                squash: p.squash(),
                activation: p.activation(),
                layers: p
                    .layers()
                    .iter()
                    .map(|l| LayerData {
                        weight: MatrixData::from_mat(l.weight.as_ref()),
                        bias: bias_vec(l.bias.as_ref()),
                    })
                    .collect(),
            }),
        }
    }

    fn from_data(data: PolicyData) -> Result<Self> {
        Ok(match data {
            PolicyData::Rbf(d) => AnyPolicy::Rbf(RbfPolicy::from_params(
                d.centres.to_mat()?,
                d.targets.to_mat()?,
                d.lengthscale_params.to_mat()?,
                d.action_max,
                RbfOptions {
                    squash: d.squash,
                    weights: d.weights,
                    target_noise: d.target_noise,
                },
            )?),
            PolicyData::Linear(d) => {
                AnyPolicy::Linear(LinearPolicy::new(d.weight.to_mat()?, &d.bias, d.action_max, d.squash)?)
            }
            PolicyData::Mlp(d) => {
                let mut layers = Vec::with_capacity(d.layers.len());
                for l in d.layers {
                    let bias = faer::Mat::from_fn(1, l.bias.len(), |_, j| l.bias[j]);
                    layers.push(Layer {
                        weight: l.weight.to_mat()?,
                        bias,
                    });
                }
                AnyPolicy::Mlp(MlpPolicy::new(layers, d.activation, d.action_max, d.squash)?)
            }
        })
    }

    /// The policy as pretty-printed JSON (module docs).
    pub fn to_json(&self) -> Result<String> {
        let saved = SavedPolicy {
            format: FORMAT.to_string(),
            version: FORMAT_VERSION,
            policy: self.to_data(),
        };
        Ok(serde_json::to_string_pretty(&saved)?)
    }

    /// A policy from JSON written by [`to_json`](Self::to_json): errors name a
    /// wrong format tag or version, a malformed structure, or a bad shape or
    /// value.
    pub fn from_json(json: &str) -> Result<Self> {
        let header: Header = serde_json::from_str(json)?;
        if header.format != FORMAT {
            return Err(PolicyError::Format {
                expected: FORMAT,
                found: header.format,
            });
        }
        if header.version != FORMAT_VERSION {
            return Err(PolicyError::Version {
                found: header.version,
                supported: FORMAT_VERSION,
            });
        }
        let saved: SavedPolicy = serde_json::from_str(json)?;
        Self::from_data(saved.policy)
    }

    /// Writes [`to_json`](Self::to_json) to `path`.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let json = self.to_json()?;
        std::fs::write(path, json).map_err(|source| PolicyError::Io {
            path: path.display().to_string(),
            source,
        })
    }

    /// Reads a policy written by [`save`](Self::save).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let json = std::fs::read_to_string(path).map_err(|source| PolicyError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_json(&json)
    }
}
