//! Gain artifacts: what `design` writes and the loop loads (ARCHITECTURE.md §3.4).
//!
//! A gains file (TOML or JSON, by extension) carries the observer and controller in the
//! unified forms of [`crate::runtime`] and its provenance: plant and design-model
//! fingerprint, option fingerprint, strategy, solver and status of every solve, the γ
//! values, the certificate and the generator. Loading checks shapes and finiteness, and
//! the loop refuses gains whose plant fingerprint differs from the plant it runs on.
#![allow(non_snake_case)]

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// A matrix as rows (`[[a, b], [c, d]]`) in files.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Rows(pub Vec<Vec<f64>>);

impl Rows {
    /// From a matrix.
    pub fn from_matrix(m: &DMatrix<f64>) -> Rows {
        Rows(
            (0..m.nrows())
                .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
                .collect(),
        )
    }

    /// To a matrix with `cols` columns (needed for 0-row matrices); errors name the key.
    pub fn to_matrix(
        &self,
        key: &str,
        rows: usize,
        cols: usize,
    ) -> Result<DMatrix<f64>, GainsError> {
        let r = self.0.len();
        if r != rows || self.0.iter().any(|row| row.len() != cols) {
            let found = format!("{}×{}", r, self.0.first().map(|x| x.len()).unwrap_or(0));
            return Err(GainsError::Shape {
                key: key.into(),
                found,
                want: format!("{rows}×{cols}"),
            });
        }
        if self.0.iter().flatten().any(|v| !v.is_finite()) {
            return Err(GainsError::NonFinite { key: key.into() });
        }
        Ok(DMatrix::from_fn(rows, cols, |i, j| self.0[i][j]))
    }
}

/// The independent check of a design, as recorded in the artifact.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CertificateRecord {
    /// All closed-loop / error-dynamics matrices checked are Hurwitz.
    pub hurwitz: bool,
    /// Largest real part of any checked eigenvalue.
    pub max_real_eigenvalue: f64,
    /// H∞ norms computed independently of the LMI, by name (e.g. `controller`, `observer`).
    pub hinf: BTreeMap<String, f64>,
    /// The bounds the design claims for them (γ), by the same names.
    pub claimed: BTreeMap<String, f64>,
    /// Free-form notes (what was checked and why a bound is or is not a certificate).
    #[serde(default)]
    pub notes: Vec<String>,
}

/// Where gains came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// Plant name or file.
    pub plant: String,
    /// Fingerprint of the design model the gains were made for.
    pub plant_fingerprint: String,
    /// Fingerprint of the design options.
    pub options_fingerprint: String,
    /// Strategy name.
    pub strategy: String,
    /// Solver and version.
    pub solver: String,
    /// Status of each solve, in order.
    pub solver_status: Vec<String>,
    /// Every γ the design optimises, by name.
    pub gamma: BTreeMap<String, f64>,
    /// The independent certificate.
    pub certificate: CertificateRecord,
    /// Program and version that wrote the file.
    pub generator: String,
}

/// Observer gains in the unified form ż = N z + G u + L y, x̄̂ = z + H y.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObserverGains {
    /// Observer family (`luenberger`, `augmented-luenberger`, `asuio`, ...).
    pub kind: String,
    /// nz × nz.
    pub N: Rows,
    /// nz × m.
    pub G: Rows,
    /// nz × p.
    pub L: Rows,
    /// nz × p.
    pub H: Rows,
    /// Rows of x̄̂ that estimate the design state x (one per design state).
    pub state_rows: Vec<usize>,
    /// Rows of x̄̂ that estimate the actuator faults f (one per fault of the design model).
    pub fault_rows: Vec<usize>,
    /// Rows of x̄̂ that estimate the sensor faults f_s.
    #[serde(default)]
    pub sensor_fault_rows: Vec<usize>,
    /// Nonlinear ASUIO (ch. 9): the matrix in front of ḡ(x̂̄) = [g(x̂); 0] in
    /// ż = N z + G u + L y + N_g ḡ(x̂̄); g is the plant's own Lipschitz nonlinearity.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub Ng: Option<Rows>,
}

/// Adaptive sliding-mode term u ← u − ϱ sign(s, θ₀), s = N₁ x̂, ϱ = η̂ + ε, dη̂/dt = σ‖s‖.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SlidingGains {
    /// m × n switching matrix N₁.
    pub N1: Rows,
    /// Offset ε of the switching gain.
    pub epsilon: f64,
    /// Adaptation rate σ.
    pub sigma: f64,
    /// Width θ₀ of the smooth sign s/(‖s‖ + θ₀) (0: the discontinuous unit vector).
    pub theta0: f64,
}

/// Run-time settings a design carries.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LoopSettings {
    /// First-order low-pass on every measured output before the observer (Hz), as the
    /// book's helicopter does (7 Hz).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output_filter_hz: Option<f64>,
    /// RK4 sub-steps of the nonlinear controller ODE per control period.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub substeps: Option<u32>,
}

/// Static control law u = K x̂ + K_f f̂ (design input coordinates).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControllerGains {
    /// m × n state feedback.
    pub K: Rows,
    /// m × q fault compensation (zero for the nominal strategy).
    pub Kf: Rows,
    /// Adaptive sliding-mode term (chs. 5, 9).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sliding: Option<SlidingGains>,
}

/// A gains artifact.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    /// Where it came from.
    pub provenance: Provenance,
    /// Observer.
    pub observer: ObserverGains,
    /// Control law.
    pub controller: ControllerGains,
    /// Run-time settings.
    #[serde(default, rename = "loop")]
    pub loop_settings: LoopSettings,
}

/// Errors loading or checking gains.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GainsError {
    /// File IO.
    #[error("cannot read {path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// Parse error.
    #[error("{path}: {message}")]
    Parse {
        /// File.
        path: String,
        /// Why.
        message: String,
    },
    /// Wrong matrix shape.
    #[error("{key} is {found}, expected {want}")]
    Shape {
        /// Key path.
        key: String,
        /// What the file has.
        found: String,
        /// What the plant needs.
        want: String,
    },
    /// Non-finite entry.
    #[error("{key} has a non-finite entry")]
    NonFinite {
        /// Key path.
        key: String,
    },
    /// Designed for another plant.
    #[error(
        "gains were designed for plant `{gains_plant}` (design-model fingerprint {gains}), but the plant here \
         (`{plant}`) has fingerprint {here}: re-run `ftc-gateway design` for this plant and parameters"
    )]
    WrongPlant {
        /// Plant in the file.
        gains_plant: String,
        /// Fingerprint in the file.
        gains: String,
        /// Plant here.
        plant: String,
        /// Fingerprint here.
        here: String,
    },
    /// The continuous-time design is unstable when sampled at the loop's period.
    #[error(
        "the gains are unstable when sampled at dt = {dt_s} s (closed-loop spectral radius {radius:.6} ≥ 1); \
         the design has modes up to |λ| = {fastest:.1} rad/s: run the loop faster or design for slower dynamics"
    )]
    SampledUnstable {
        /// Period.
        dt_s: f64,
        /// Spectral radius.
        radius: f64,
        /// Fastest continuous mode.
        fastest: f64,
    },
    /// Index out of range.
    #[error("{key}: row {row} is out of range for an observer of order {order}")]
    Row {
        /// Key.
        key: String,
        /// Row.
        row: usize,
        /// Observer order.
        order: usize,
    },
}

impl Gains {
    /// Read a gains file (`.json` as JSON, anything else as TOML).
    pub fn load(path: &Path) -> Result<Gains, GainsError> {
        let text = std::fs::read_to_string(path).map_err(|e| GainsError::Io {
            path: path.display().to_string(),
            source: e,
        })?;
        let p = path.display().to_string();
        if path.extension().is_some_and(|e| e == "json") {
            serde_json::from_str(&text).map_err(|e| GainsError::Parse {
                path: p,
                message: e.to_string(),
            })
        } else {
            toml::from_str(&text).map_err(|e| GainsError::Parse {
                path: p,
                message: e.to_string(),
            })
        }
    }

    /// Write (`.json` as JSON, otherwise TOML), atomically.
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        let text = if path.extension().is_some_and(|e| e == "json") {
            serde_json::to_string_pretty(self).map_err(std::io::Error::other)?
        } else {
            toml::to_string(self).map_err(std::io::Error::other)?
        };
        let tmp = path.with_extension("partial");
        std::fs::write(&tmp, text)?;
        std::fs::rename(&tmp, path)
    }
}
