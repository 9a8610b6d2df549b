//! Design: from a plant's design model and options to gains, a report and a certificate.
//!
//! Pure computation (no IO): the `design` command and start-up design call these.

pub mod adaptive;
pub mod augment;
mod chapter9;
pub mod checks;
pub mod composite;
pub mod decoupling;
pub mod lmis;
pub mod nonlinear;
pub mod options;
pub mod pitch;
pub mod simultaneous;
pub mod strategies;

pub use options::DesignOptions;
pub use strategies::{
    design, design_with, Design, DesignError, DesignReport, SolvedProblem, Strategy,
};
