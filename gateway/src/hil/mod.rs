//! The gateway, sans-IO: run configuration ([`config`]), the link-loss failsafe
//! ([`failsafe`]), fault-threshold announcements with hysteresis ([`threshold`]), the
//! bus-independent per-period mode logic of control, augment and monitor ([`period`]),
//! and the MAVLink protocol core that ties them to the FE/FTC loop ([`core`]); the CAN
//! core (`app::run_can`) drives the same [`period::PeriodLoop`]. The sockets, timers,
//! signals and files are in `app::run_cmd` and `app::run_can`.

pub mod config;
pub mod core;
pub mod failsafe;
pub mod period;
pub mod threshold;

pub use self::core::{CoreSetup, GatewayCore, GatewayStats, Law, LinkId, Outgoing};
pub use config::{ClockMode, GatewayConfig, GatewayFile, Mode};
