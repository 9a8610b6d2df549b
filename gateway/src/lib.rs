//! FE/FTC library of the HIL gateway: LMI synthesis, design certificates, observers,
//! controllers, strategies, and the simulation front end used by the `ftc-gateway`
//! binary.
#![warn(missing_docs)]
#![allow(non_snake_case)]

pub mod app;
pub mod certificate;
pub mod design;
pub mod gains;
pub mod hil;
pub mod lmi;
pub mod plot;
pub mod runtime;
