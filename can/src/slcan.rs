//! SLCAN (Lawicel ASCII) as a sans-IO codec: bytes in, frames and commands out; frames in,
//! bytes out. No IO and no clock; [`crate::transport`] owns the serial port, pty or socket.
//!
//! Lines end in `\r` (a stray `\n` is ignored). Frames: `tiiildd…` (11-bit), `Tiiiiiiiildd…`
//! (29-bit), `riiil` / `Riiiiiiiil` (RTR), and the CAN FD extension `d`/`D` (no bit-rate
//! switch) and `b`/`B` (with), whose DLC is one hex digit 0–F. With timestamps on (`Z1`) a
//! frame line carries four more hex digits (ms); they are accepted and dropped. Replies: `\r`
//! is OK, BEL (0x07) an error, `z`/`Z` acknowledge a sent frame. Commands the codec knows:
//! `O`, `L`, `C`, `Sn`, `sxxyy`, `V`, `v`, `N`, `F`, `Zn`, `Yn`, `Mx`/`mx`, `E`, `X`, `W`.
//! A malformed line is an [`SlcanError`] naming the line and what is wrong; the decoder then
//! resynchronises at the next `\r`.

use crate::frame::{CanFrame, CanId, FD_LENGTHS};

/// Longest accepted line (an FD frame with a 29-bit id, 64 bytes and a timestamp is 142).
pub const MAX_LINE: usize = 160;

/// Something that arrived on an SLCAN link.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SlcanEvent {
    /// A received frame.
    Frame(CanFrame),
    /// OK (`\r`), or the adapter's `z`/`Z` acknowledgement of a sent frame.
    Ack,
    /// The adapter reported an error (BEL).
    Nack,
    /// A command (we are the adapter side of the link).
    Command(SlcanCommand),
}

/// A Lawicel command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SlcanCommand {
    /// `O`: open the channel.
    Open,
    /// `L`: open listen-only.
    ListenOnly,
    /// `C`: close the channel.
    Close,
    /// `Sn`: a standard bit rate, in bit/s.
    Bitrate(u32),
    /// `sxxyy`: BTR0/BTR1 register values.
    BitTiming(u8, u8),
    /// `V` or `v`: version query.
    Version,
    /// `N`: serial-number query.
    Serial,
    /// `F`: status-flags query.
    Status,
    /// `Zn`: timestamps off/on.
    Timestamps(bool),
    /// `Yn`: CAN FD data bit rate index.
    DataBitrate(u8),
    /// `Mxxxxxxxx` / `mxxxxxxxx`, `E`, `X`, `W`: accepted, not acted on.
    Other(u8),
}

/// Why an SLCAN line was rejected.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("SLCAN line `{line}`: {reason}")]
pub struct SlcanError {
    /// The offending line (printable, truncated to 48 characters).
    pub line: String,
    /// What is wrong with it.
    pub reason: &'static str,
}

/// The bit rates of `S0`…`S8`.
pub const BITRATES: [u32; 9] = [
    10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 800_000, 1_000_000,
];

/// `Sn` for a bit rate, if it is one of the standard ones.
pub fn bitrate_code(bitrate: u32) -> Option<u8> {
    BITRATES.iter().position(|&b| b == bitrate).map(|i| i as u8)
}

/// Incremental decoder: feed bytes with [`SlcanDecoder::push`].
#[derive(Clone, Debug)]
pub struct SlcanDecoder {
    buf: [u8; MAX_LINE],
    len: usize,
    overflow: bool,
}

impl Default for SlcanDecoder {
    fn default() -> Self {
        SlcanDecoder {
            buf: [0; MAX_LINE],
            len: 0,
            overflow: false,
        }
    }
}

fn hex_val(b: u8) -> Option<u8> {
    match b {
        b'0'..=b'9' => Some(b - b'0'),
        b'a'..=b'f' => Some(b - b'a' + 10),
        b'A'..=b'F' => Some(b - b'A' + 10),
        _ => None,
    }
}

fn hex_u32(s: &[u8]) -> Option<u32> {
    let mut v = 0u32;
    for &b in s {
        v = (v << 4) | hex_val(b)? as u32;
    }
    Some(v)
}

impl SlcanDecoder {
    /// A decoder with an empty line buffer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feed one byte; returns an event or error when a line completes.
    pub fn push(&mut self, b: u8) -> Option<Result<SlcanEvent, SlcanError>> {
        match b {
            b'\r' => {
                if self.overflow {
                    self.overflow = false;
                    let line = self.printable();
                    self.len = 0;
                    return Some(Err(SlcanError {
                        line,
                        reason: "line too long (over 160 characters)",
                    }));
                }
                let r = parse_line(&self.buf[..self.len]);
                self.len = 0;
                Some(r)
            }
            0x07 => {
                self.len = 0;
                self.overflow = false;
                Some(Ok(SlcanEvent::Nack))
            }
            b'\n' => None,
            _ => {
                if self.len < MAX_LINE {
                    self.buf[self.len] = b;
                    self.len += 1;
                } else {
                    self.overflow = true;
                }
                None
            }
        }
    }

    fn printable(&self) -> String {
        printable(&self.buf[..self.len])
    }
}

fn printable(line: &[u8]) -> String {
    line.iter()
        .take(48)
        .map(|&c| {
            if c.is_ascii_graphic() || c == b' ' {
                c as char
            } else {
                '?'
            }
        })
        .collect()
}

/// Parse one line (without its `\r`).
pub fn parse_line(line: &[u8]) -> Result<SlcanEvent, SlcanError> {
    let err = |reason: &'static str| SlcanError {
        line: printable(line),
        reason,
    };
    let Some(&c) = line.first() else {
        return Ok(SlcanEvent::Ack);
    };
    let rest = &line[1..];
    match c {
        b't' | b'T' | b'r' | b'R' | b'd' | b'D' | b'b' | b'B' => {
            parse_frame(c, rest).map(SlcanEvent::Frame).map_err(err)
        }
        b'z' | b'Z' if rest.is_empty() => Ok(SlcanEvent::Ack),
        b'Z' => match rest {
            b"0" => Ok(SlcanEvent::Command(SlcanCommand::Timestamps(false))),
            b"1" => Ok(SlcanEvent::Command(SlcanCommand::Timestamps(true))),
            _ => Err(err("`Z` takes 0 or 1")),
        },
        b'O' if rest.is_empty() => Ok(SlcanEvent::Command(SlcanCommand::Open)),
        b'L' if rest.is_empty() => Ok(SlcanEvent::Command(SlcanCommand::ListenOnly)),
        b'C' if rest.is_empty() => Ok(SlcanEvent::Command(SlcanCommand::Close)),
        b'V' | b'v' => Ok(SlcanEvent::Command(SlcanCommand::Version)),
        b'N' if rest.is_empty() => Ok(SlcanEvent::Command(SlcanCommand::Serial)),
        b'F' if rest.is_empty() => Ok(SlcanEvent::Command(SlcanCommand::Status)),
        b'S' => match rest {
            [d @ b'0'..=b'8'] => Ok(SlcanEvent::Command(SlcanCommand::Bitrate(
                BITRATES[(d - b'0') as usize],
            ))),
            _ => Err(err("`S` takes one digit 0–8")),
        },
        b's' if rest.len() == 4 => match (hex_u32(&rest[..2]), hex_u32(&rest[2..])) {
            (Some(a), Some(b)) => Ok(SlcanEvent::Command(SlcanCommand::BitTiming(
                a as u8, b as u8,
            ))),
            _ => Err(err("`s` takes four hex digits")),
        },
        b'Y' => match rest {
            [d @ b'0'..=b'9'] => Ok(SlcanEvent::Command(SlcanCommand::DataBitrate(d - b'0'))),
            _ => Err(err("`Y` takes one digit")),
        },
        b'M' | b'm' if rest.len() == 8 && hex_u32(rest).is_some() => {
            Ok(SlcanEvent::Command(SlcanCommand::Other(c)))
        }
        b'E' | b'X' | b'W' => Ok(SlcanEvent::Command(SlcanCommand::Other(c))),
        _ => Err(err("unknown command")),
    }
}

fn parse_frame(kind: u8, rest: &[u8]) -> Result<CanFrame, &'static str> {
    let extended = kind.is_ascii_uppercase();
    let id_len = if extended { 8 } else { 3 };
    if rest.len() < id_len + 1 {
        return Err("too short for an id and a DLC");
    }
    let raw_id = hex_u32(&rest[..id_len]).ok_or("id is not hex")?;
    let id = if extended {
        CanId::extended(raw_id).map_err(|_| "29-bit id above 0x1FFFFFFF")?
    } else {
        CanId::standard(raw_id).map_err(|_| "11-bit id above 0x7FF")?
    };
    let dlc_char = rest[id_len];
    let body = &rest[id_len + 1..];
    let fd = matches!(kind, b'd' | b'D' | b'b' | b'B');
    let len = if fd {
        FD_LENGTHS[hex_val(dlc_char).ok_or("DLC is not a hex digit")? as usize]
    } else {
        match dlc_char {
            b'0'..=b'8' => (dlc_char - b'0') as usize,
            _ => return Err("DLC is not 0–8"),
        }
    };
    if matches!(kind, b'r' | b'R') {
        // an optional 4-digit timestamp only
        if !(body.is_empty() || (body.len() == 4 && hex_u32(body).is_some())) {
            return Err("characters after the DLC of a remote frame");
        }
        return CanFrame::remote(id, len as u8).map_err(|_| "bad remote DLC");
    }
    let hex_len = 2 * len;
    if body.len() != hex_len && body.len() != hex_len + 4 {
        return Err(if body.len() < hex_len {
            "fewer data bytes than the DLC says"
        } else {
            "more data than the DLC says"
        });
    }
    if body.len() == hex_len + 4 && hex_u32(&body[hex_len..]).is_none() {
        return Err("timestamp is not hex");
    }
    let mut data = [0u8; 64];
    for i in 0..len {
        let hi = hex_val(body[2 * i]).ok_or("data is not hex")?;
        let lo = hex_val(body[2 * i + 1]).ok_or("data is not hex")?;
        data[i] = (hi << 4) | lo;
    }
    let frame = if fd {
        CanFrame::fd(id, &data[..len], matches!(kind, b'b' | b'B'), false)
    } else {
        CanFrame::data(id, &data[..len])
    };
    frame.map_err(|_| "bad frame")
}

const HEX: &[u8; 16] = b"0123456789ABCDEF";

/// Why a frame cannot go out on SLCAN.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("SLCAN cannot carry {0}")]
pub struct UnsupportedFrame(pub &'static str);

/// Append the SLCAN line of `frame` (with its `\r`) to `out`.
pub fn encode_frame(frame: &CanFrame, out: &mut Vec<u8>) -> Result<(), UnsupportedFrame> {
    use crate::frame::FrameKind;
    let ext = frame.id().is_extended();
    let c = match frame.kind() {
        FrameKind::Data => b't',
        FrameKind::Remote => b'r',
        FrameKind::Fd { brs: false, .. } => b'd',
        FrameKind::Fd { brs: true, .. } => b'b',
        FrameKind::Error => return Err(UnsupportedFrame("error frames")),
    };
    out.push(if ext { c.to_ascii_uppercase() } else { c });
    let id = frame.id().raw();
    let digits = if ext { 8 } else { 3 };
    for i in (0..digits).rev() {
        out.push(HEX[((id >> (4 * i)) & 0xF) as usize]);
    }
    out.push(HEX[frame.dlc() as usize & 0xF]);
    for &b in frame.payload() {
        out.push(HEX[(b >> 4) as usize]);
        out.push(HEX[(b & 0xF) as usize]);
    }
    out.push(b'\r');
    Ok(())
}

/// The reply an adapter gives to `cmd` (appended to `out`): `\r` for OK, or the answer of
/// a query.
pub fn encode_reply(cmd: &SlcanCommand, out: &mut Vec<u8>) {
    match cmd {
        SlcanCommand::Version => out.extend_from_slice(b"V1013\r"),
        SlcanCommand::Serial => out.extend_from_slice(b"NFTC0\r"),
        SlcanCommand::Status => out.extend_from_slice(b"F00\r"),
        _ => out.push(b'\r'),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::FrameKind;

    fn decode_all(bytes: &[u8]) -> Vec<Result<SlcanEvent, SlcanError>> {
        let mut d = SlcanDecoder::new();
        bytes.iter().filter_map(|&b| d.push(b)).collect()
    }

    #[test]
    fn frames_round_trip() {
        let frames = [
            CanFrame::data(CanId::Standard(0x123), &[1, 2, 3]).unwrap(),
            CanFrame::data(CanId::Extended(0x1ABCDEF0), &[0xFF; 8]).unwrap(),
            CanFrame::data(CanId::Standard(0x080), &[]).unwrap(),
            CanFrame::remote(CanId::Standard(0x7FF), 4).unwrap(),
            CanFrame::remote(CanId::Extended(5), 0).unwrap(),
            CanFrame::fd(CanId::Standard(0x10), &[7; 12], false, false).unwrap(),
            CanFrame::fd(CanId::Extended(0x10), &[9; 64], true, false).unwrap(),
        ];
        let mut out = Vec::new();
        for f in &frames {
            encode_frame(f, &mut out).unwrap();
        }
        let back: Vec<_> = decode_all(&out).into_iter().map(|r| r.unwrap()).collect();
        assert_eq!(back.len(), frames.len());
        for (f, e) in frames.iter().zip(back) {
            assert_eq!(e, SlcanEvent::Frame(*f));
        }
        assert!(out.starts_with(b"t1233010203\rT1ABCDEF08FFFF"));
    }

    #[test]
    fn python_can_open_sequence_is_understood() {
        // what python-can writes on open at 500 kbit/s
        let ev = decode_all(b"C\rS6\r\rO\r");
        assert_eq!(
            ev,
            vec![
                Ok(SlcanEvent::Command(SlcanCommand::Close)),
                Ok(SlcanEvent::Command(SlcanCommand::Bitrate(500_000))),
                Ok(SlcanEvent::Ack),
                Ok(SlcanEvent::Command(SlcanCommand::Open)),
            ]
        );
    }

    #[test]
    fn timestamps_are_accepted_and_dropped() {
        let ev = decode_all(b"t12320A0B1F3C\r");
        let SlcanEvent::Frame(f) = ev[0].clone().unwrap() else {
            panic!("{ev:?}")
        };
        assert_eq!(f.payload(), &[0x0A, 0x0B]);
        assert_eq!(f.kind(), FrameKind::Data);
    }

    #[test]
    fn malformed_lines_are_errors_and_the_decoder_resyncs() {
        let bad: &[(&[u8], &str)] = &[
            (b"t12", "too short for an id and a DLC"),
            (b"t8001", "11-bit id above 0x7FF"),
            (b"tXYZ0", "id is not hex"),
            (b"t1239", "DLC is not 0–8"),
            (b"t1232AA", "fewer data bytes than the DLC says"),
            (b"t1231AABB", "more data than the DLC says"),
            (b"t1231ZZ", "data is not hex"),
            (b"r1232AA", "characters after the DLC of a remote frame"),
            (b"T200000000", "29-bit id above 0x1FFFFFFF"),
            (b"S9", "`S` takes one digit 0–8"),
            (b"Q", "unknown command"),
        ];
        for (line, reason) in bad {
            let mut bytes = line.to_vec();
            bytes.extend_from_slice(b"\rt0010\r");
            let ev = decode_all(&bytes);
            assert_eq!(ev.len(), 2, "{}", String::from_utf8_lossy(line));
            let e = ev[0].clone().unwrap_err();
            assert_eq!(e.reason, *reason, "{e}");
            assert!(matches!(ev[1], Ok(SlcanEvent::Frame(_))));
        }
        // an overlong line
        let mut bytes = vec![b't'; 400];
        bytes.extend_from_slice(b"\rt0010\r");
        let ev = decode_all(&bytes);
        assert!(ev[0].as_ref().unwrap_err().reason.contains("too long"));
        assert!(matches!(ev[1], Ok(SlcanEvent::Frame(_))));
    }

    #[test]
    fn bel_is_a_nack_and_error_frames_do_not_encode() {
        assert_eq!(decode_all(b"\x07"), vec![Ok(SlcanEvent::Nack)]);
        let e = CanFrame::error(0x40, &[0; 8]).unwrap();
        assert!(encode_frame(&e, &mut Vec::new()).is_err());
        assert_eq!(bitrate_code(1_000_000), Some(8));
    }
}
