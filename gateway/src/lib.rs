//! FE/FTC library of the HIL gateway: LMI synthesis, design certificates, observers,
//! controllers, strategies, and the simulation front end used by the `ftc-gateway`
//! binary.
#![warn(missing_docs)]
#![allow(non_snake_case)]
// `!(x < y)` is how range checks here reject NaN together with out-of-range values.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Design errors are cold (at most one per design) and carry the full context of what
// failed; their size does not matter.
#![allow(clippy::result_large_err)]

pub mod app;
pub mod certificate;
pub mod design;
pub mod gains;
pub mod hil;
pub mod lmi;
pub mod plot;
pub mod runtime;
pub mod score;
