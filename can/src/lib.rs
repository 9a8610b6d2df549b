//! The CAN side of the HIL gateway: what the plant emulator and the gateway need to talk
//! over a CAN bus, and nothing that knows about plants or designs.
//!
//! # Layout
//! - [`frame`]: the transport-neutral frame (classic data/RTR/error, CAN FD), `Copy`, no
//!   allocation.
//! - [`slcan`]: the Lawicel ASCII protocol as a sans-IO codec (USB-CAN adapters, ptys, TCP).
//! - [`dbc`]: DBC databases (parsed with `can-dbc`), validated (overlaps, bounds), with
//!   exact factor/offset decoding and range-checked encoding.
//! - [`signal_map`]: the TOML map binding named plant signals (SI units) to DBC signals.
//! - [`canopen`]: SYNC (0x080) and heartbeats (0x700 + node), the heartbeat consumer.
//! - [`candump`]: the candump log format (writer and line parser).
//! - [`transport`]: SocketCAN and SLCAN links behind one [`transport::CanLink`] — the only
//!   IO in this crate.
//!
//! # Contract
//! Everything except [`transport`] (and the file reads of [`dbc::Database::load`],
//! [`signal_map::CanSignalMap::load`] and [`candump::CandumpWriter`]) is deterministic and
//! does no IO; time arrives as `now_ns` from the caller. Bad input (a wrong DLC, an unknown
//! id, an RTR, error or FD frame where a classic data frame is expected, a malformed SLCAN
//! line, a DBC that does not parse or whose signals overlap) is an error value naming what
//! was wrong, never a panic.
#![warn(missing_docs)]

pub mod candump;
pub mod canopen;
pub mod dbc;
pub mod frame;
pub mod signal_map;
pub mod slcan;
pub mod transport;

pub use frame::{CanFrame, CanId, FrameKind};
