//! The transport-neutral CAN frame: classic data, remote (RTR) and error frames, and CAN FD
//! data frames, as one `Copy` value with an inline 64-byte payload (no allocation).
//!
//! Identifiers are 11-bit (standard) or 29-bit (extended). Classic frames carry 0–8 bytes
//! (an RTR frame carries only a DLC); FD frames carry one of the FD lengths 0–8, 12, 16,
//! 20, 24, 32, 48, 64. Constructors validate and return [`FrameError`]; nothing panics on
//! bad input.

use std::fmt;

/// Largest standard (11-bit) identifier.
pub const MAX_STANDARD_ID: u32 = 0x7FF;
/// Largest extended (29-bit) identifier.
pub const MAX_EXTENDED_ID: u32 = 0x1FFF_FFFF;
/// The payload lengths a CAN FD frame can have, indexed by DLC.
pub const FD_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// A CAN identifier.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum CanId {
    /// 11-bit identifier.
    Standard(u16),
    /// 29-bit identifier.
    Extended(u32),
}

impl CanId {
    /// A standard id, if it fits in 11 bits.
    pub fn standard(id: u32) -> Result<CanId, FrameError> {
        if id <= MAX_STANDARD_ID {
            Ok(CanId::Standard(id as u16))
        } else {
            Err(FrameError::IdOutOfRange {
                id,
                extended: false,
            })
        }
    }

    /// An extended id, if it fits in 29 bits.
    pub fn extended(id: u32) -> Result<CanId, FrameError> {
        if id <= MAX_EXTENDED_ID {
            Ok(CanId::Extended(id))
        } else {
            Err(FrameError::IdOutOfRange { id, extended: true })
        }
    }

    /// The numeric identifier (without any flag bits).
    pub fn raw(self) -> u32 {
        match self {
            CanId::Standard(id) => id as u32,
            CanId::Extended(id) => id,
        }
    }

    /// Whether this is a 29-bit identifier.
    pub fn is_extended(self) -> bool {
        matches!(self, CanId::Extended(_))
    }
}

impl fmt::Display for CanId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CanId::Standard(id) => write!(f, "{id:03X}"),
            CanId::Extended(id) => write!(f, "{id:08X}"),
        }
    }
}

/// What kind of frame this is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FrameKind {
    /// Classic data frame (0–8 bytes).
    Data,
    /// Classic remote-transmission-request frame: a DLC, no data.
    Remote,
    /// Error frame as SocketCAN reports it (error class in the id, details in the data).
    Error,
    /// CAN FD data frame.
    Fd {
        /// Bit-rate switch for the data phase.
        brs: bool,
        /// Error-state indicator of the transmitter.
        esi: bool,
    },
}

/// Why a frame could not be built.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    /// The identifier does not fit.
    #[error("CAN id 0x{id:X} does not fit in {} bits", if *extended { 29 } else { 11 })]
    IdOutOfRange {
        /// Identifier.
        id: u32,
        /// Whether a 29-bit id was asked for.
        extended: bool,
    },
    /// Too many bytes for the frame kind.
    #[error("{len} data bytes do not fit in a {kind} frame (max {max})")]
    TooLong {
        /// Bytes given.
        len: usize,
        /// Maximum for the kind.
        max: usize,
        /// "classic" or "CAN FD".
        kind: &'static str,
    },
    /// An FD payload length that no DLC encodes.
    #[error("{len} bytes is not a CAN FD length (0–8, 12, 16, 20, 24, 32, 48, 64)")]
    BadFdLength {
        /// Bytes given.
        len: usize,
    },
}

/// One CAN frame.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: CanId,
    kind: FrameKind,
    len: u8,
    data: [u8; 64],
}

impl CanFrame {
    /// A classic data frame.
    pub fn data(id: CanId, data: &[u8]) -> Result<CanFrame, FrameError> {
        if data.len() > 8 {
            return Err(FrameError::TooLong {
                len: data.len(),
                max: 8,
                kind: "classic",
            });
        }
        Ok(Self::raw(id, FrameKind::Data, data))
    }

    /// A classic remote frame asking for `dlc` bytes.
    pub fn remote(id: CanId, dlc: u8) -> Result<CanFrame, FrameError> {
        if dlc > 8 {
            return Err(FrameError::TooLong {
                len: dlc as usize,
                max: 8,
                kind: "classic",
            });
        }
        let mut f = Self::raw(id, FrameKind::Remote, &[]);
        f.len = dlc;
        Ok(f)
    }

    /// An error frame (SocketCAN's `CAN_ERR_FLAG`): `class` is the error-class mask of
    /// the id word, `data` the 8 detail bytes.
    pub fn error(class: u32, data: &[u8]) -> Result<CanFrame, FrameError> {
        if data.len() > 8 {
            return Err(FrameError::TooLong {
                len: data.len(),
                max: 8,
                kind: "classic",
            });
        }
        let id = CanId::extended(class & MAX_EXTENDED_ID)?;
        Ok(Self::raw(id, FrameKind::Error, data))
    }

    /// A CAN FD data frame; `data.len()` must be one of [`FD_LENGTHS`].
    pub fn fd(id: CanId, data: &[u8], brs: bool, esi: bool) -> Result<CanFrame, FrameError> {
        if data.len() > 64 {
            return Err(FrameError::TooLong {
                len: data.len(),
                max: 64,
                kind: "CAN FD",
            });
        }
        if !FD_LENGTHS.contains(&data.len()) {
            return Err(FrameError::BadFdLength { len: data.len() });
        }
        Ok(Self::raw(id, FrameKind::Fd { brs, esi }, data))
    }

    fn raw(id: CanId, kind: FrameKind, data: &[u8]) -> CanFrame {
        let mut buf = [0u8; 64];
        buf[..data.len()].copy_from_slice(data);
        CanFrame {
            id,
            kind,
            len: data.len() as u8,
            data: buf,
        }
    }

    /// Identifier.
    pub fn id(&self) -> CanId {
        self.id
    }

    /// Frame kind.
    pub fn kind(&self) -> FrameKind {
        self.kind
    }

    /// Whether this is a CAN FD frame.
    pub fn is_fd(&self) -> bool {
        matches!(self.kind, FrameKind::Fd { .. })
    }

    /// Payload (empty for remote frames).
    pub fn payload(&self) -> &[u8] {
        match self.kind {
            FrameKind::Remote => &[],
            _ => &self.data[..self.len as usize],
        }
    }

    /// Payload length in bytes (for a remote frame: the requested DLC).
    pub fn len(&self) -> usize {
        self.len as usize
    }

    /// Whether the payload is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The data length code: the length for classic frames, the FD DLC for FD frames.
    pub fn dlc(&self) -> u8 {
        if self.is_fd() {
            FD_LENGTHS
                .iter()
                .position(|&l| l == self.len as usize)
                .unwrap_or(15) as u8
        } else {
            self.len
        }
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{self}")
    }
}

impl fmt::Display for CanFrame {
    /// candump's compact form: `123#DEADBEEF`, `123#R2`, `123##1AABB`, error `20000004#…`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.kind {
            FrameKind::Error => write!(f, "{:08X}#", self.id.raw() | 0x2000_0000)?,
            _ => write!(f, "{}#", self.id)?,
        }
        match self.kind {
            FrameKind::Remote => {
                write!(f, "R")?;
                if self.len > 0 {
                    write!(f, "{}", self.len)?;
                }
            }
            FrameKind::Fd { brs, esi } => {
                let flags = (brs as u8) | ((esi as u8) << 1);
                write!(f, "#{flags:X}")?;
                for b in self.payload() {
                    write!(f, "{b:02X}")?;
                }
            }
            _ => {
                for b in self.payload() {
                    write!(f, "{b:02X}")?;
                }
            }
        }
        Ok(())
    }
}

/// The smallest FD length that holds `n` bytes (for padding), or `None` above 64.
pub fn fd_length_for(n: usize) -> Option<usize> {
    FD_LENGTHS.iter().copied().find(|&l| l >= n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_range_checked() {
        assert!(CanId::standard(0x7FF).is_ok());
        assert_eq!(
            CanId::standard(0x800),
            Err(FrameError::IdOutOfRange {
                id: 0x800,
                extended: false
            })
        );
        assert!(CanId::extended(0x1FFF_FFFF).is_ok());
        assert!(CanId::extended(0x2000_0000).is_err());
    }

    #[test]
    fn lengths_are_checked() {
        let id = CanId::Standard(0x123);
        assert!(CanFrame::data(id, &[0; 9]).is_err());
        assert!(CanFrame::remote(id, 9).is_err());
        assert_eq!(
            CanFrame::fd(id, &[0; 9], false, false),
            Err(FrameError::BadFdLength { len: 9 })
        );
        let f = CanFrame::fd(id, &[1; 12], true, false).unwrap();
        assert_eq!(f.dlc(), 9);
        assert_eq!(fd_length_for(13), Some(16));
        assert_eq!(fd_length_for(65), None);
    }

    #[test]
    fn display_is_candump_compact() {
        let f = CanFrame::data(CanId::Standard(0x123), &[0xDE, 0xAD]).unwrap();
        assert_eq!(f.to_string(), "123#DEAD");
        let r = CanFrame::remote(CanId::Extended(0x1ABCDE), 3).unwrap();
        assert_eq!(r.to_string(), "001ABCDE#R3");
        let d = CanFrame::fd(CanId::Standard(0x7FF), &[1, 2], true, false).unwrap();
        assert_eq!(d.to_string(), "7FF##10102");
        let e = CanFrame::error(0x4, &[0, 4, 0, 0, 0, 0, 0, 0]).unwrap();
        assert_eq!(e.to_string(), "20000004#0004000000000000");
        assert!(r.payload().is_empty());
        assert_eq!(r.len(), 3);
    }
}
