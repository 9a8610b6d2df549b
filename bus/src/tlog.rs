//! `.tlog` recordings, the format MAVProxy writes and pymavlink's `mavlogfile` reads: for
//! every frame, an 8-byte big-endian timestamp in microseconds since the Unix epoch,
//! followed by the raw MAVLink frame exactly as sent or received.
//!
//! The writer buffers (one `write_all` per frame into a `BufWriter`); the binaries flush
//! it on exit, including after SIGINT/SIGTERM. The reader is for tests and tools.

use std::io::{self, Write};

/// Appends frames to a tlog.
#[derive(Debug)]
pub struct TlogWriter<W: Write> {
    out: W,
    /// Frames written.
    pub frames: u64,
}

impl<W: Write> TlogWriter<W> {
    /// A tlog on `out` (wrap files in a `BufWriter`).
    pub fn new(out: W) -> Self {
        TlogWriter { out, frames: 0 }
    }

    /// Record one frame at `unix_us`.
    pub fn write_frame(&mut self, unix_us: u64, frame: &[u8]) -> io::Result<()> {
        self.out.write_all(&unix_us.to_be_bytes())?;
        self.out.write_all(frame)?;
        self.frames += 1;
        Ok(())
    }

    /// Flush to the OS.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// The underlying writer.
    pub fn into_inner(self) -> W {
        self.out
    }
}

/// Microseconds since the Unix epoch (the tlog timestamp; wall clock, edge only).
pub fn unix_us_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

/// Split a tlog into (timestamp, frame) records, trusting each frame's length byte.
/// Errors name the byte offset where the file stops making sense.
pub fn read_tlog(bytes: &[u8]) -> Result<Vec<(u64, &[u8])>, String> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        if bytes.len() - i < 8 + 3 {
            return Err(format!("truncated record at byte {i}"));
        }
        let ts = u64::from_be_bytes(bytes[i..i + 8].try_into().unwrap_or([0; 8]));
        let f = &bytes[i + 8..];
        let len = match f[0] {
            0xFD => 12 + f[1] as usize + if f[2] & 1 != 0 { 13 } else { 0 },
            0xFE => 8 + f[1] as usize,
            b => return Err(format!("byte {}: 0x{b:02x} is not a frame start", i + 8)),
        };
        if f.len() < len {
            return Err(format!("truncated frame at byte {}", i + 8));
        }
        out.push((ts, &f[..len]));
        i += 8 + len;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{Encoder, MAX_FRAME};
    use crate::common::*;

    #[test]
    fn records_are_timestamp_then_frame() {
        let mut enc = Encoder::new(1, 1, None);
        let mut b = [0u8; MAX_FRAME];
        let n = enc.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()), 0, &mut b);
        let mut w = TlogWriter::new(Vec::new());
        w.write_frame(0x0102030405060708, &b[..n]).unwrap();
        w.write_frame(9, &b[..n]).unwrap();
        let bytes = w.into_inner();
        assert_eq!(&bytes[..8], &[1, 2, 3, 4, 5, 6, 7, 8]);
        let recs = read_tlog(&bytes).unwrap();
        assert_eq!(recs.len(), 2);
        assert_eq!(recs[1], (9, &b[..n]));
        assert!(read_tlog(&bytes[..bytes.len() - 1]).is_err());
    }
}
