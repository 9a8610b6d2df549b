//! The CAN signal map: which DBC signal carries which named plant signal (SI units), as
//! data (`config/can/*.toml`), not code (ARCHITECTURE.md §3.5).
//!
//! ```toml
//! plant = "wind-turbine"
//! dbc = "wind-turbine.dbc"        # relative to this file
//! bitrate = 1000000
//! [nodes]
//! gateway = 1                     # heartbeat COB-ID 0x701; the bus master (SYNC)
//! emulator = 2                    # 0x702
//! heartbeat_ms = 100              # producer period
//! heartbeat_timeout_ms = 350      # consumer time: lost after this long without a beat
//! [[measurement]]                 # emulator → gateway, after each SYNC
//! signal = "beta1_rad"
//! dbc = "PitchMeasured.Beta1"     # MESSAGE.SIGNAL
//! scale = 57.29577951308232       # DBC physical value = scale · signal + offset
//! [[command]]                     # gateway → emulator
//! [[estimate]]                    # gateway → bus, fault estimates
//! step = ["Angles.Step"]          # optional: unsigned DBC signals that carry the step
//!                                 # index k (mod 2^size) of the SYNC their frame answers
//! ```
//!
//! A step signal tags a frame with its period, so a late measurement frame (real time:
//! it missed its SYNC window and arrives in the next one) is told from a current one and
//! dropped instead of mixed in; the emulator writes k into it, the gateway checks it.
//!
//! Loading checks everything it can name: the file parses (serde, with the line), the DBC
//! loads ([`crate::dbc::DbcError`]), every `dbc` key names an existing message and signal,
//! no DBC signal is bound twice, a message carries signals of one direction only, node ids
//! are 1–127 and differ. Errors name the file, the key path and the line.

use crate::dbc::{Database, DbcError, DecodeError, EncodeError, MessageDef};
use crate::frame::{CanFrame, CanId};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// A signal-map error with the file, the key path and (where found) the line.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MapError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The TOML does not fit the schema.
    #[error("{}: {message}", file.display())]
    Toml {
        /// File.
        file: PathBuf,
        /// serde's message (with line and column).
        message: String,
    },
    /// The DBC it names cannot be used.
    #[error(transparent)]
    Dbc(#[from] DbcError),
    /// A key has an unusable value.
    #[error("{}{}: {key}: {message}", file.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    Invalid {
        /// File.
        file: PathBuf,
        /// Key path, e.g. `command[1].dbc`.
        key: String,
        /// Line, if located.
        line: Option<usize>,
        /// What is wrong.
        message: String,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMap {
    plant: String,
    dbc: PathBuf,
    #[serde(default = "default_bitrate")]
    bitrate: u32,
    #[serde(default)]
    nodes: RawNodes,
    #[serde(default)]
    measurement: Vec<RawBinding>,
    #[serde(default)]
    command: Vec<RawBinding>,
    #[serde(default)]
    estimate: Vec<RawBinding>,
    #[serde(default)]
    step: Vec<String>,
}

fn default_bitrate() -> u32 {
    1_000_000
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNodes {
    #[serde(default = "one")]
    gateway: u8,
    #[serde(default = "two")]
    emulator: u8,
    #[serde(default = "hb_ms")]
    heartbeat_ms: u64,
    #[serde(default)]
    heartbeat_timeout_ms: Option<u64>,
}

impl Default for RawNodes {
    fn default() -> Self {
        RawNodes {
            gateway: 1,
            emulator: 2,
            heartbeat_ms: 100,
            heartbeat_timeout_ms: None,
        }
    }
}

fn one() -> u8 {
    1
}
fn two() -> u8 {
    2
}
fn hb_ms() -> u64 {
    100
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBinding {
    signal: String,
    dbc: String,
    #[serde(default = "unit")]
    scale: f64,
    #[serde(default)]
    offset: f64,
}

fn unit() -> f64 {
    1.0
}

/// Node ids and heartbeat timing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Nodes {
    /// The gateway's node id (bus master).
    pub gateway: u8,
    /// The emulator's node id.
    pub emulator: u8,
    /// Heartbeat producer period, ms.
    pub heartbeat_ms: u64,
    /// Heartbeat consumer timeout, ms (default 3.5 periods).
    pub heartbeat_timeout_ms: u64,
}

/// One bound signal.
#[derive(Clone, Debug)]
pub struct Binding {
    /// Plant signal name.
    pub signal: String,
    /// DBC `MESSAGE.SIGNAL`.
    pub dbc: String,
    /// Index of the message in the database.
    pub message: usize,
    /// Index of the signal in the message.
    pub dbc_signal: usize,
    /// DBC value = scale · signal + offset.
    pub scale: f64,
    /// Offset.
    pub offset: f64,
}

/// The signals of one direction, grouped by frame.
#[derive(Clone, Debug)]
pub struct Direction {
    /// Bindings in file order (the order of the caller's value vector).
    pub bindings: Vec<Binding>,
    /// Messages this direction sends, in first-use order (indices into the database).
    pub messages: Vec<usize>,
}

impl Direction {
    /// Plant signal names, in value order.
    pub fn names(&self) -> Vec<String> {
        self.bindings.iter().map(|b| b.signal.clone()).collect()
    }

    /// Bitmask (bit i = `messages[i]`) of a complete set.
    pub fn full_mask(&self) -> u64 {
        if self.messages.len() >= 64 {
            u64::MAX
        } else {
            (1u64 << self.messages.len()) - 1
        }
    }
}

/// A validated CAN signal map with its DBC.
#[derive(Clone, Debug)]
pub struct CanSignalMap {
    /// Where it came from.
    pub file: PathBuf,
    /// Plant name.
    pub plant: String,
    /// Bus bit rate (SLCAN `Sn`).
    pub bitrate: u32,
    /// Node ids.
    pub nodes: Nodes,
    /// The DBC.
    pub db: Database,
    /// Emulator → gateway.
    pub measurement: Direction,
    /// Gateway → emulator.
    pub command: Direction,
    /// Gateway → bus (estimates).
    pub estimate: Direction,
    /// Per DBC message (by index): the signal carrying the step index, if any.
    pub step_signal: Vec<Option<usize>>,
}

fn line_of(text: &str, needle: &str) -> Option<usize> {
    text.lines().position(|l| l.contains(needle)).map(|i| i + 1)
}

impl CanSignalMap {
    /// Read and validate a signal map (and the DBC it names).
    pub fn load(path: &Path) -> Result<CanSignalMap, MapError> {
        let text = std::fs::read_to_string(path).map_err(|source| MapError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Validate signal-map text; `file` names it and anchors the relative DBC path.
    pub fn parse(text: &str, file: &Path) -> Result<CanSignalMap, MapError> {
        let raw: RawMap = toml::from_str(text).map_err(|e| MapError::Toml {
            file: file.to_path_buf(),
            message: e.to_string().trim_end().replace('\n', " "),
        })?;
        let invalid = |key: String, needle: &str, message: String| MapError::Invalid {
            file: file.to_path_buf(),
            line: line_of(text, needle),
            key,
            message,
        };
        let dbc_path = if raw.dbc.is_absolute() {
            raw.dbc.clone()
        } else {
            file.parent().unwrap_or(Path::new(".")).join(&raw.dbc)
        };
        let db = Database::load(&dbc_path)?;
        let n = &raw.nodes;
        for (k, v) in [("gateway", n.gateway), ("emulator", n.emulator)] {
            if !crate::canopen::valid_node(v) {
                return Err(invalid(
                    format!("nodes.{k}"),
                    k,
                    format!("node id {v} is not 1–127"),
                ));
            }
        }
        if n.gateway == n.emulator {
            return Err(invalid(
                "nodes.emulator".into(),
                "emulator",
                "the emulator and the gateway need different node ids".into(),
            ));
        }
        if n.heartbeat_ms == 0 {
            return Err(invalid(
                "nodes.heartbeat_ms".into(),
                "heartbeat_ms",
                "must be > 0".into(),
            ));
        }
        let nodes = Nodes {
            gateway: n.gateway,
            emulator: n.emulator,
            heartbeat_ms: n.heartbeat_ms,
            heartbeat_timeout_ms: n.heartbeat_timeout_ms.unwrap_or(n.heartbeat_ms * 7 / 2),
        };
        let mut used: Vec<(usize, usize, String)> = Vec::new();
        let mut owner_dir: Vec<(usize, &'static str)> = Vec::new();
        let mut dirs = Vec::new();
        for (dname, list) in [
            ("measurement", &raw.measurement),
            ("command", &raw.command),
            ("estimate", &raw.estimate),
        ] {
            let mut bindings = Vec::new();
            let mut messages = Vec::new();
            for (i, b) in list.iter().enumerate() {
                let key = format!("{dname}[{i}]");
                let needle = format!("\"{}\"", b.dbc);
                let (mname, sname) = b.dbc.split_once('.').ok_or_else(|| {
                    invalid(
                        format!("{key}.dbc"),
                        &needle,
                        format!("`{}` is not MESSAGE.SIGNAL", b.dbc),
                    )
                })?;
                let mi = db
                    .messages
                    .iter()
                    .position(|m| m.name == mname)
                    .ok_or_else(|| {
                        invalid(
                            format!("{key}.dbc"),
                            &needle,
                            format!("no message `{mname}` in {}", dbc_path.display()),
                        )
                    })?;
                let si = db.messages[mi].signal_index(sname).ok_or_else(|| {
                    invalid(
                        format!("{key}.dbc"),
                        &needle,
                        format!("message {mname} has no signal `{sname}`"),
                    )
                })?;
                if let Some((_, _, k)) = used.iter().find(|(m, s, _)| *m == mi && *s == si) {
                    return Err(invalid(
                        format!("{key}.dbc"),
                        &needle,
                        format!("{} is already bound by {k}", b.dbc),
                    ));
                }
                if let Some((_, d)) = owner_dir.iter().find(|(m, d)| *m == mi && *d != dname) {
                    return Err(invalid(
                        format!("{key}.dbc"),
                        &needle,
                        format!("message {mname} already carries {d} signals"),
                    ));
                }
                if !(b.scale.is_finite() && b.scale != 0.0 && b.offset.is_finite()) {
                    return Err(invalid(
                        format!("{key}.scale"),
                        &needle,
                        format!("scale {} / offset {} cannot be inverted", b.scale, b.offset),
                    ));
                }
                used.push((mi, si, key.clone()));
                owner_dir.push((mi, dname));
                if !messages.contains(&mi) {
                    messages.push(mi);
                }
                bindings.push(Binding {
                    signal: b.signal.clone(),
                    dbc: b.dbc.clone(),
                    message: mi,
                    dbc_signal: si,
                    scale: b.scale,
                    offset: b.offset,
                });
            }
            if messages.len() > 64 {
                return Err(invalid(
                    dname.into(),
                    dname,
                    "more than 64 messages in one direction".into(),
                ));
            }
            dirs.push(Direction { bindings, messages });
        }
        let mut step_signal = vec![None; db.messages.len()];
        for (i, name) in raw.step.iter().enumerate() {
            let key = format!("step[{i}]");
            let needle = format!("\"{name}\"");
            let found = name.split_once('.').and_then(|(mname, sname)| {
                let mi = db.messages.iter().position(|m| m.name == mname)?;
                Some((mi, db.messages[mi].signal_index(sname)?))
            });
            let Some((mi, si)) = found else {
                return Err(invalid(
                    key,
                    &needle,
                    format!("`{name}` is not a MESSAGE.SIGNAL of {}", dbc_path.display()),
                ));
            };
            let sig = &db.messages[mi].signals[si];
            if used.iter().any(|(m, s, _)| *m == mi && *s == si) {
                return Err(invalid(
                    key,
                    &needle,
                    format!("{name} is also bound to a plant signal"),
                ));
            }
            if sig.kind != crate::dbc::ValueKind::Unsigned
                || sig.size > 32
                || sig.factor != 1.0
                || sig.offset != 0.0
            {
                return Err(invalid(
                    key,
                    &needle,
                    format!("{name} must be an unsigned integer signal of at most 32 bits, factor 1, offset 0"),
                ));
            }
            if step_signal[mi].replace(si).is_some() {
                return Err(invalid(
                    key,
                    &needle,
                    format!("message {} has two step signals", db.messages[mi].name),
                ));
            }
        }
        let estimate = dirs.pop().expect("3");
        let command = dirs.pop().expect("3");
        let measurement = dirs.pop().expect("3");
        Ok(CanSignalMap {
            step_signal,
            file: file.to_path_buf(),
            plant: raw.plant,
            bitrate: raw.bitrate,
            nodes,
            db,
            measurement,
            command,
            estimate,
        })
    }

    /// The message of a database index.
    pub fn message(&self, i: usize) -> &MessageDef {
        &self.db.messages[i]
    }

    /// Encode the frames of `dir` from `values` (in the direction's binding order),
    /// calling `out` for each frame. Unbound DBC signals carry raw 0.
    pub fn encode(
        &self,
        dir: &Direction,
        values: &[f64],
        out: impl FnMut(CanFrame),
    ) -> Result<(), EncodeError> {
        self.encode_at(dir, values, 0, out)
    }

    /// [`CanSignalMap::encode`], with `step` (mod 2^size) in the messages' step signals.
    pub fn encode_at(
        &self,
        dir: &Direction,
        values: &[f64],
        step: u32,
        mut out: impl FnMut(CanFrame),
    ) -> Result<(), EncodeError> {
        let mut buf = [0.0f64; 64];
        for &mi in &dir.messages {
            let m = &self.db.messages[mi];
            let n = m.signals.len().min(64);
            for (k, s) in m.signals.iter().take(n).enumerate() {
                buf[k] = s.offset;
            }
            for (b, &v) in dir.bindings.iter().zip(values) {
                if b.message == mi && b.dbc_signal < 64 {
                    buf[b.dbc_signal] = b.scale * v + b.offset;
                }
            }
            if let Some((si, v)) = self.step_value(mi, step).filter(|&(si, _)| si < 64) {
                buf[si] = v;
            }
            out(m.encode(&buf[..n])?);
        }
        Ok(())
    }

    /// Decode a frame of `dir` into `values` (binding order); returns the bit of its
    /// message in [`Direction::full_mask`], or `None` if the id is not one of `dir`'s.
    pub fn decode(
        &self,
        dir: &Direction,
        frame: &CanFrame,
        values: &mut [f64],
    ) -> Result<Option<u64>, DecodeError> {
        let Some(mi) = self.db.index_of(frame.id()) else {
            return Ok(None);
        };
        let Some(pos) = dir.messages.iter().position(|&m| m == mi) else {
            return Ok(None);
        };
        let m = &self.db.messages[mi];
        let mut buf = [0.0f64; 64];
        let n = m.signals.len().min(64);
        m.decode(frame, &mut buf[..n])?;
        for (b, v) in dir.bindings.iter().zip(values.iter_mut()) {
            if b.message == mi && b.dbc_signal < 64 {
                *v = (buf[b.dbc_signal] - b.offset) / b.scale;
            }
        }
        Ok(Some(1u64 << pos))
    }

    /// The step signal of message `mi` and the physical value that tags `step`, if the
    /// message has one (for encoders that fill the signal values themselves).
    pub fn step_value(&self, mi: usize, step: u32) -> Option<(usize, f64)> {
        let si = self.step_signal.get(mi).copied().flatten()?;
        Some((
            si,
            step_mod(step, self.db.messages[mi].signals[si].size) as f64,
        ))
    }

    /// Whether `f` is tagged with `step` (mod 2^size): `None` when its message has no step
    /// signal (or does not decode).
    pub fn step_matches(&self, f: &CanFrame, step: u32) -> Option<bool> {
        let mi = self.db.index_of(f.id())?;
        let si = self.step_signal[mi]?;
        let m = &self.db.messages[mi];
        let mut buf = [0.0f64; 64];
        let n = m.signals.len().min(64);
        m.decode(f, &mut buf[..n]).ok()?;
        Some(buf.get(si)? == &(step_mod(step, m.signals[si].size) as f64))
    }

    /// The full step index whose tag `f` carries, taken as the latest one not after `near`
    /// (a tag mod 2^size is ambiguous only for frames 2^size periods late); `None`
    /// when its message has no step signal.
    pub fn step_near(&self, f: &CanFrame, near: u32) -> Option<u32> {
        let mi = self.db.index_of(f.id())?;
        let si = self.step_signal[mi]?;
        let m = &self.db.messages[mi];
        let mut buf = [0.0f64; 64];
        let n = m.signals.len().min(64);
        m.decode(f, &mut buf[..n]).ok()?;
        let bits = m.signals[si].size;
        let tag = *buf.get(si)? as u32;
        let back = step_mod(near.wrapping_sub(tag), bits);
        Some(near.wrapping_sub(back))
    }

    /// Whether an id belongs to any message of the DBC.
    pub fn knows(&self, id: CanId) -> bool {
        self.db.index_of(id).is_some()
    }
}

fn step_mod(step: u32, bits: u16) -> u32 {
    if bits >= 32 {
        step
    } else {
        step & ((1u32 << bits) - 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir() -> PathBuf {
        let d = std::env::temp_dir().join(format!("ftc-can-map-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(
            d.join("t.dbc"),
            "VERSION \"\"\nNS_ :\nBS_:\nBU_: GW EMU\n\
             BO_ 385 Meas: 4 EMU\n SG_ A : 0|16@1- (0.01,0) [-90|90] \"deg\" GW\n SG_ B : 16|16@1+ (1,0) [0|0] \"\" GW\n\
             BO_ 513 Cmd: 2 GW\n SG_ U : 0|16@1- (0.001,0) [-12|12] \"V\" EMU\n",
        )
        .unwrap();
        d
    }

    #[test]
    fn map_round_trip_and_errors() {
        let d = dir();
        let f = d.join("m.toml");
        let ok = "plant = \"p\"\ndbc = \"t.dbc\"\n[[measurement]]\nsignal = \"a_rad\"\ndbc = \"Meas.A\"\nscale = 57.29577951308232\n[[command]]\nsignal = \"u_v\"\ndbc = \"Cmd.U\"\n";
        let m = CanSignalMap::parse(ok, &f).unwrap();
        assert_eq!(m.nodes.heartbeat_timeout_ms, 350);
        let mut frames = Vec::new();
        m.encode(&m.measurement, &[0.5], |fr| frames.push(fr))
            .unwrap();
        assert_eq!(frames.len(), 1);
        let mut y = [0.0];
        assert_eq!(
            m.decode(&m.measurement, &frames[0], &mut y).unwrap(),
            Some(1)
        );
        assert!((y[0] - 0.5).abs() < 0.01 / 57.0, "{y:?}");
        assert_eq!(m.decode(&m.command, &frames[0], &mut y).unwrap(), None);
        // out of the DBC range: 2 rad = 114.6°
        let e = m.encode(&m.measurement, &[2.0], |_| {}).unwrap_err();
        assert_eq!(e.signal, "A");

        let bad = ok.replace("Meas.A", "Meas.Z");
        let e = CanSignalMap::parse(&bad, &f).unwrap_err().to_string();
        assert!(
            e.contains("m.toml:5: measurement[0].dbc: message Meas has no signal `Z`"),
            "{e}"
        );
        let bad = ok.replace("Cmd.U", "Meas.B");
        let e = CanSignalMap::parse(&bad, &f).unwrap_err().to_string();
        assert!(e.contains("already carries measurement signals"), "{e}");
        let bad = ok.replace("Cmd.U", "Meas.A");
        let e = CanSignalMap::parse(&bad, &f).unwrap_err().to_string();
        assert!(e.contains("already bound by measurement[0]"), "{e}");
        let bad = ok.replace("t.dbc", "missing.dbc");
        let e = CanSignalMap::parse(&bad, &f).unwrap_err().to_string();
        assert!(e.contains("missing.dbc"), "{e}");
        let bad = format!("{ok}[nodes]\ngateway = 2\n");
        let e = CanSignalMap::parse(&bad, &f).unwrap_err().to_string();
        assert!(e.contains("different node ids"), "{e}");
        let bad = ok.replace("scale", "scal");
        let e = CanSignalMap::parse(&bad, &f).unwrap_err().to_string();
        assert!(e.contains("unknown field `scal`"), "{e}");
    }
}
