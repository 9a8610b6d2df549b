//! candump's log format, one frame a line: `(1700000000.123456) vcan0 123#DEADBEEF`, as
//! `candump -l` writes it and `canplayer`, `log2asc` and python-can's `CanutilsLogReader`
//! read it. RTR is `123#R` (`123#R3` with a DLC), CAN FD `123##<flags><data>`, error
//! frames carry `CAN_ERR_FLAG` in an 8-digit id (`20000004#…`).
//!
//! [`CandumpWriter`] buffers and flushes every 256 lines and on [`CandumpWriter::flush`]
//! or drop, so an interrupted run keeps what it logged; timestamps come from the caller.
//! [`parse_line`] reads a line back (used by tests and the VM harness's checks).

use crate::frame::{CanFrame, CanId};
use std::io::{self, BufWriter, Write};
use std::path::Path;

/// Writes frames in candump log format.
pub struct CandumpWriter<W: Write> {
    out: BufWriter<W>,
    iface: String,
    pending: u32,
    /// Lines written.
    pub lines: u64,
}

impl CandumpWriter<std::fs::File> {
    /// Create (truncate) a log file.
    pub fn create(path: &Path, iface: &str) -> io::Result<Self> {
        if let Some(dir) = path.parent() {
            if !dir.as_os_str().is_empty() {
                std::fs::create_dir_all(dir)?;
            }
        }
        Ok(Self::new(std::fs::File::create(path)?, iface))
    }
}

impl<W: Write> CandumpWriter<W> {
    /// Log to `out`, naming the interface `iface` on every line.
    pub fn new(out: W, iface: &str) -> Self {
        CandumpWriter {
            out: BufWriter::new(out),
            iface: iface.to_string(),
            pending: 0,
            lines: 0,
        }
    }

    /// Log one frame seen at `unix_us` (µs since the Unix epoch).
    pub fn write(&mut self, unix_us: u64, frame: &CanFrame) -> io::Result<()> {
        let iface = std::mem::take(&mut self.iface);
        let r = self.write_on(unix_us, &iface, frame);
        self.iface = iface;
        r
    }

    /// Log one frame seen on another interface `iface` (one log of several buses, as
    /// `candump -l any` writes it).
    pub fn write_on(&mut self, unix_us: u64, iface: &str, frame: &CanFrame) -> io::Result<()> {
        writeln!(
            self.out,
            "({}.{:06}) {} {}",
            unix_us / 1_000_000,
            unix_us % 1_000_000,
            iface,
            frame
        )?;
        self.lines += 1;
        self.pending += 1;
        if self.pending >= 256 {
            self.flush()?;
        }
        Ok(())
    }

    /// Flush buffered lines to the file.
    pub fn flush(&mut self) -> io::Result<()> {
        self.pending = 0;
        self.out.flush()
    }
}

impl<W: Write> Drop for CandumpWriter<W> {
    fn drop(&mut self) {
        let _ = self.out.flush();
    }
}

/// A line of a candump log.
#[derive(Clone, Debug, PartialEq)]
pub struct LogLine {
    /// Timestamp, s since the Unix epoch.
    pub time_s: f64,
    /// Interface name.
    pub iface: String,
    /// The frame.
    pub frame: CanFrame,
}

/// Why a log line could not be read.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("candump line `{line}`: {reason}")]
pub struct LogError {
    /// The line.
    pub line: String,
    /// What is wrong.
    pub reason: &'static str,
}

fn hex_bytes(s: &str, out: &mut [u8; 64]) -> Result<usize, &'static str> {
    let b = s.as_bytes();
    if !b.len().is_multiple_of(2) {
        return Err("odd number of data digits");
    }
    if b.len() / 2 > 64 {
        return Err("more than 64 data bytes");
    }
    for i in 0..b.len() / 2 {
        out[i] = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).map_err(|_| "data is not hex")?;
    }
    Ok(b.len() / 2)
}

/// Parse one line of a candump log.
pub fn parse_line(line: &str) -> Result<LogLine, LogError> {
    let err = |reason| LogError {
        line: line.chars().take(80).collect(),
        reason,
    };
    let mut parts = line.split_whitespace();
    let ts = parts.next().ok_or_else(|| err("empty line"))?;
    let time_s: f64 = ts
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .and_then(|t| t.parse().ok())
        .ok_or_else(|| err("timestamp is not `(seconds.micros)`"))?;
    let iface = parts.next().ok_or_else(|| err("no interface"))?.to_string();
    let body = parts.next().ok_or_else(|| err("no frame"))?;
    let (id_s, rest) = body
        .split_once('#')
        .ok_or_else(|| err("no `#` in the frame"))?;
    let raw = u32::from_str_radix(id_s, 16).map_err(|_| err("id is not hex"))?;
    let mut data = [0u8; 64];
    let frame = if raw & 0x2000_0000 != 0 && id_s.len() == 8 {
        let n = hex_bytes(rest, &mut data).map_err(err)?;
        CanFrame::error(raw & 0x1FFF_FFFF, &data[..n]).map_err(|_| err("bad error frame"))?
    } else {
        let id = if id_s.len() == 8 {
            CanId::extended(raw & 0x1FFF_FFFF)
        } else if id_s.len() == 3 {
            CanId::standard(raw)
        } else {
            return Err(err("id must have 3 or 8 hex digits"));
        }
        .map_err(|_| err("id out of range"))?;
        if let Some(fd) = rest.strip_prefix('#') {
            let flags = fd
                .get(..1)
                .and_then(|f| u8::from_str_radix(f, 16).ok())
                .ok_or_else(|| err("FD flags digit missing"))?;
            let n = hex_bytes(&fd[1..], &mut data).map_err(err)?;
            CanFrame::fd(id, &data[..n], flags & 1 != 0, flags & 2 != 0)
                .map_err(|_| err("not a CAN FD length"))?
        } else if let Some(r) = rest.strip_prefix('R') {
            let dlc = if r.is_empty() {
                0
            } else {
                r.parse().map_err(|_| err("RTR DLC is not a digit"))?
            };
            CanFrame::remote(id, dlc).map_err(|_| err("RTR DLC above 8"))?
        } else {
            let n = hex_bytes(rest, &mut data).map_err(err)?;
            CanFrame::data(id, &data[..n]).map_err(|_| err("more than 8 bytes"))?
        }
    };
    Ok(LogLine {
        time_s,
        iface,
        frame,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_then_read_back() {
        let frames = [
            CanFrame::data(CanId::Standard(0x181), &[1, 2, 3, 4]).unwrap(),
            CanFrame::remote(CanId::Standard(0x701), 1).unwrap(),
            CanFrame::fd(CanId::Extended(0x12345), &[0xAB; 16], true, false).unwrap(),
            CanFrame::error(0x4, &[0, 0x10, 0, 0, 0, 0, 0, 0]).unwrap(),
        ];
        let mut buf = Vec::new();
        {
            let mut w = CandumpWriter::new(&mut buf, "vcan0");
            for (i, f) in frames.iter().enumerate() {
                w.write(1_700_000_000_000_000 + i as u64 * 1500, f).unwrap();
            }
        }
        let text = String::from_utf8(buf).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "(1700000000.000000) vcan0 181#01020304");
        assert_eq!(lines[1], "(1700000000.001500) vcan0 701#R1");
        for (l, f) in lines.iter().zip(&frames) {
            let p = parse_line(l).unwrap();
            assert_eq!(p.frame, *f);
            assert_eq!(p.iface, "vcan0");
        }
    }

    #[test]
    fn bad_lines_are_errors() {
        for (l, reason) in [
            ("", "empty line"),
            ("(x) vcan0 123#00", "timestamp is not `(seconds.micros)`"),
            ("(1.0) vcan0 123", "no `#` in the frame"),
            ("(1.0) vcan0 12#00", "id must have 3 or 8 hex digits"),
            ("(1.0) vcan0 123#0", "odd number of data digits"),
            ("(1.0) vcan0 123#000000000000000000", "more than 8 bytes"),
            (
                "(1.0) vcan0 123##0000000000000000000",
                "not a CAN FD length",
            ),
        ] {
            assert_eq!(parse_line(l).unwrap_err().reason, reason, "{l}");
        }
    }
}
