//! MAVLink 2 message signing (mavlink.io "Message Signing"): a 13-byte trailer of link id,
//! 48-bit timestamp (10 µs units since 2015-01-01 00:00 UTC) and the first 6 bytes of
//! SHA-256(key ‖ header ‖ payload ‖ CRC ‖ link id ‖ timestamp).
//!
//! Unlike `mavlink::SigningData`, the timestamp is passed in (`timestamp_10us`), so the
//! codec stays deterministic and testable; [`signing_timestamp_now`] is the wall-clock
//! source for the binaries. Replay protection follows the spec: per (link id, system,
//! component) stream the timestamp must strictly increase, and a new stream more than
//! one minute older than the newest timestamp seen is rejected. Streams live in a fixed
//! table (no allocation per frame); when it is full the oldest stream is forgotten.

use mavlink::MAVLinkV2MessageRaw;

/// A 32-byte secret key.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey(pub [u8; 32]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningKey(<redacted>)")
    }
}

/// Why a key could not be read.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[non_exhaustive]
pub enum KeyError {
    /// Not 64 hex digits.
    #[error("a signing key must be 64 hex digits (32 bytes), got {0} characters")]
    Length(usize),
    /// A character that is not a hex digit.
    #[error("a signing key must be hex digits only, found {0:?}")]
    NotHex(char),
}

impl SigningKey {
    /// From 64 hex digits (whitespace around is ignored).
    pub fn from_hex(s: &str) -> Result<SigningKey, KeyError> {
        let s = s.trim();
        if s.len() != 64 {
            return Err(KeyError::Length(s.chars().count()));
        }
        let mut k = [0u8; 32];
        let b = s.as_bytes();
        for i in 0..32 {
            let hex = |c: u8| -> Result<u8, KeyError> {
                (c as char)
                    .to_digit(16)
                    .map(|d| d as u8)
                    .ok_or(KeyError::NotHex(c as char))
            };
            k[i] = hex(b[2 * i])? << 4 | hex(b[2 * i + 1])?;
        }
        Ok(SigningKey(k))
    }
}

/// The signing timestamp for the current wall-clock time (10 µs since 2015-01-01).
pub fn signing_timestamp_now() -> u64 {
    let us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros())
        .unwrap_or(0);
    (us.saturating_sub(1_420_070_400_000_000) / 10) as u64
}

const STREAMS: usize = 32;
const MINUTE_10US: u64 = 60 * 100_000;

/// Why a signed frame was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejection {
    /// The frame is not signed and unsigned frames are not accepted.
    Unsigned,
    /// The signature does not match the key.
    BadSignature,
    /// The timestamp does not increase on its stream (replay) or is too old.
    Replay,
}

/// Signing state of one link: our outgoing timestamp and the incoming streams.
#[derive(Clone, Debug)]
pub struct Signer {
    key: SigningKey,
    link_id: u8,
    allow_unsigned: bool,
    last_out: u64,
    newest_in: u64,
    streams: [(u8, u32, u8, u64); STREAMS],
    used: usize,
}

impl Signer {
    /// Sign outgoing frames on `link_id`; accept unsigned incoming frames only if
    /// `allow_unsigned`.
    pub fn new(key: SigningKey, link_id: u8, allow_unsigned: bool) -> Self {
        Signer {
            key,
            link_id,
            allow_unsigned,
            last_out: 0,
            newest_in: 0,
            streams: [(0, 0, 0, 0); STREAMS],
            used: 0,
        }
    }

    /// Fill the signature trailer of a frame serialised with the signed flag set.
    /// The timestamp is `max(timestamp_10us, last + 1)`, so it strictly increases.
    pub fn sign(&mut self, raw: &mut MAVLinkV2MessageRaw, timestamp_10us: u64) {
        let ts = timestamp_10us.max(self.last_out + 1) & 0xFFFF_FFFF_FFFF;
        self.last_out = ts;
        *raw.signature_link_id_mut() = self.link_id;
        raw.signature_timestamp_bytes_mut()
            .copy_from_slice(&ts.to_le_bytes()[..6]);
        let mut sig = [0u8; 6];
        raw.calculate_signature(&self.key.0, &mut sig);
        raw.signature_value_mut().copy_from_slice(&sig);
    }

    /// Check an incoming frame (signed or not) against the key and the replay rules.
    pub fn verify(&mut self, raw: &MAVLinkV2MessageRaw) -> Result<(), Rejection> {
        if raw.incompatibility_flags() & mavlink::consts::v2::IFLAG_SIGNED == 0 {
            return if self.allow_unsigned {
                Ok(())
            } else {
                Err(Rejection::Unsigned)
            };
        }
        let mut sig = [0u8; 6];
        raw.calculate_signature(&self.key.0, &mut sig);
        if sig != raw.signature_value() {
            return Err(Rejection::BadSignature);
        }
        let ts = raw.signature_timestamp();
        let key = (raw.signature_link_id(), raw.system_id(), raw.component_id());
        match self.streams[..self.used]
            .iter_mut()
            .find(|s| (s.0, s.1, s.2) == key)
        {
            Some(s) => {
                if ts <= s.3 {
                    return Err(Rejection::Replay);
                }
                s.3 = ts;
            }
            None => {
                if ts + MINUTE_10US < self.newest_in {
                    return Err(Rejection::Replay);
                }
                let entry = (key.0, key.1, key.2, ts);
                if self.used < STREAMS {
                    self.streams[self.used] = entry;
                    self.used += 1;
                } else {
                    // Forget the stream with the oldest timestamp.
                    let (i, _) = self
                        .streams
                        .iter()
                        .enumerate()
                        .min_by_key(|(_, s)| s.3)
                        .unwrap_or((0, &self.streams[0]));
                    self.streams[i] = entry;
                }
            }
        }
        self.newest_in = self.newest_in.max(ts);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_parse_from_hex_and_errors_say_why() {
        let k = SigningKey::from_hex(&"0f".repeat(32)).unwrap();
        assert_eq!(k.0, [0x0f; 32]);
        assert_eq!(SigningKey::from_hex("abc"), Err(KeyError::Length(3)));
        assert_eq!(
            SigningKey::from_hex(&format!("{}zz", "00".repeat(31))),
            Err(KeyError::NotHex('z'))
        );
        assert!(!format!("{k:?}").contains("0f"), "keys are not printed");
    }

    #[test]
    fn the_timestamp_source_is_after_2015() {
        // 2026 is about 3.5e10 ten-µs units after 2015.
        assert!(signing_timestamp_now() > 30_000_000_000);
    }
}
