//! The gateway on a MAVLink bus, sans-IO: run configuration ([`config`]), the link-loss
//! failsafe ([`failsafe`]), fault-threshold announcements with hysteresis
//! ([`threshold`]) and the protocol core that ties them to the FE/FTC loop ([`core`]).
//! The sockets, timers, signals and files are in `app::run_cmd`.

pub mod config;
pub mod core;
pub mod failsafe;
pub mod threshold;

pub use self::core::{CoreSetup, GatewayCore, GatewayStats, Law, LinkId, Outgoing};
pub use config::{ClockMode, GatewayConfig, GatewayFile, Mode};
