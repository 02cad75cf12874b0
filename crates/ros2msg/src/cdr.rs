//! The little-endian CDR (OMG XCDR1, what ROS 2's Fast-CDR writes) that ROS 2 messages
//! travel in: a 4-byte encapsulation header, then each primitive aligned to its size
//! counted from the end of that header, strings as a `u32` length (NUL included), the
//! bytes and a NUL, sequences as a `u32` count and the elements.

/// The encapsulation header of little-endian plain CDR (`CDR_LE`): representation id
/// 0x0001 big-endian, then two option bytes of 0.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why a CDR payload could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    /// The payload ends before the field at `offset` (bytes from the payload start).
    #[error("CDR payload truncated at byte {offset} (reading {what})")]
    Truncated {
        /// Where the missing field starts.
        offset: usize,
        /// Which field.
        what: &'static str,
    },
    /// The encapsulation header is not little-endian plain CDR.
    #[error("not little-endian CDR: encapsulation header {0:02x?}")]
    Encapsulation([u8; 4]),
    /// A string is not NUL-terminated UTF-8.
    #[error("CDR string at byte {offset} is not NUL-terminated UTF-8")]
    BadString {
        /// Where the string's length starts.
        offset: usize,
    },
    /// A field holds a value the message does not allow.
    #[error("CDR field {what} has an invalid value")]
    BadValue {
        /// Which field.
        what: &'static str,
    },
}

/// Appends CDR to a buffer that starts with the encapsulation header.
pub(crate) struct Writer<'a> {
    out: &'a mut Vec<u8>,
}

impl<'a> Writer<'a> {
    /// Clears `out` and writes the encapsulation header.
    pub(crate) fn new(out: &'a mut Vec<u8>) -> Self {
        out.clear();
        out.extend_from_slice(&CDR_LE_HEADER);
        Self { out }
    }

    /// Pads with zeros to a multiple of `n` bytes after the encapsulation header.
    fn align(&mut self, n: usize) {
        while !(self.out.len() - CDR_LE_HEADER.len()).is_multiple_of(n) {
            self.out.push(0);
        }
    }

    pub(crate) fn u8(&mut self, v: u8) {
        self.out.push(v);
    }

    pub(crate) fn u32(&mut self, v: u32) {
        self.align(4);
        self.out.extend_from_slice(&v.to_le_bytes());
    }

    pub(crate) fn i32(&mut self, v: i32) {
        self.align(4);
        self.out.extend_from_slice(&v.to_le_bytes());
    }

    pub(crate) fn f64(&mut self, v: f64) {
        self.align(8);
        self.out.extend_from_slice(&v.to_le_bytes());
    }

    /// A string: length with the NUL, bytes, NUL. A string longer than `u32::MAX` bytes
    /// (never a frame id) is cut there.
    pub(crate) fn string(&mut self, s: &str) {
        let bytes = &s.as_bytes()[..s.len().min(u32::MAX as usize - 1)];
        self.u32(bytes.len() as u32 + 1);
        self.out.extend_from_slice(bytes);
        self.out.push(0);
    }

    /// A `uint8[]` header of `len` elements; the caller appends them with [`Self::raw`].
    pub(crate) fn byte_sequence_len(&mut self, len: u32) {
        self.u32(len);
    }

    /// Room for `n` more bytes, so a large sequence grows the buffer once.
    pub(crate) fn reserve(&mut self, n: usize) {
        self.out.reserve(n);
    }

    /// Appends bytes unaligned (the elements of a `uint8[]`).
    pub(crate) fn raw(&mut self, bytes: &[u8]) {
        self.out.extend_from_slice(bytes);
    }
}

/// Reads CDR from a payload that starts with the encapsulation header.
pub(crate) struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    /// Checks the encapsulation header.
    pub(crate) fn new(bytes: &'a [u8]) -> Result<Self, CdrError> {
        let header: [u8; 4] =
            bytes
                .get(..4)
                .and_then(|h| h.try_into().ok())
                .ok_or(CdrError::Truncated {
                    offset: 0,
                    what: "encapsulation header",
                })?;
        if header != CDR_LE_HEADER {
            return Err(CdrError::Encapsulation(header));
        }
        Ok(Self { bytes, at: 4 })
    }

    fn align(&mut self, n: usize) {
        let rel = self.at - CDR_LE_HEADER.len();
        self.at += (n - rel % n) % n;
    }

    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], CdrError> {
        let end = self.at.checked_add(n);
        let slice = end.and_then(|end| self.bytes.get(self.at..end));
        match slice {
            Some(slice) => {
                self.at += n;
                Ok(slice)
            }
            None => Err(CdrError::Truncated {
                offset: self.at,
                what,
            }),
        }
    }

    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], CdrError> {
        let slice = self.take(N, what)?;
        let mut out = [0; N];
        out.copy_from_slice(slice);
        Ok(out)
    }

    pub(crate) fn u8(&mut self, what: &'static str) -> Result<u8, CdrError> {
        Ok(self.array::<1>(what)?[0])
    }

    pub(crate) fn bool(&mut self, what: &'static str) -> Result<bool, CdrError> {
        match self.u8(what)? {
            0 => Ok(false),
            1 => Ok(true),
            _ => Err(CdrError::BadValue { what }),
        }
    }

    pub(crate) fn u32(&mut self, what: &'static str) -> Result<u32, CdrError> {
        self.align(4);
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    pub(crate) fn i32(&mut self, what: &'static str) -> Result<i32, CdrError> {
        self.align(4);
        Ok(i32::from_le_bytes(self.array(what)?))
    }

    pub(crate) fn f64(&mut self, what: &'static str) -> Result<f64, CdrError> {
        self.align(8);
        Ok(f64::from_le_bytes(self.array(what)?))
    }

    /// `N` float64s in a row (a vector, a quaternion).
    pub(crate) fn f64s<const N: usize>(
        &mut self,
        what: &'static str,
    ) -> Result<[f64; N], CdrError> {
        let mut values = [0.0; N];
        for v in &mut values {
            *v = self.f64(what)?;
        }
        Ok(values)
    }

    pub(crate) fn string(&mut self, what: &'static str) -> Result<&'a str, CdrError> {
        let start = self.at;
        let len = self.u32(what)? as usize;
        let bytes = self.take(len, what)?;
        match bytes.split_last() {
            Some((0, text)) => {
                std::str::from_utf8(text).map_err(|_| CdrError::BadString { offset: start })
            }
            _ => Err(CdrError::BadString { offset: start }),
        }
    }

    /// A fixed-size `uint8[n]`, borrowed (no length on the wire).
    pub(crate) fn bytes(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], CdrError> {
        self.take(n, what)
    }

    /// A `uint8[]`, borrowed.
    pub(crate) fn byte_sequence(&mut self, what: &'static str) -> Result<&'a [u8], CdrError> {
        let len = self.u32(what)? as usize;
        self.take(len, what)
    }

    /// A sequence's element count, checked against the bytes left (each element takes
    /// at least `min_element_bytes`), so a hostile count cannot make the caller allocate.
    pub(crate) fn sequence_len(
        &mut self,
        min_element_bytes: usize,
        what: &'static str,
    ) -> Result<usize, CdrError> {
        let len = self.u32(what)? as usize;
        let left = self.bytes.len().saturating_sub(self.at);
        if len.saturating_mul(min_element_bytes.max(1)) > left {
            return Err(CdrError::Truncated {
                offset: self.at,
                what,
            });
        }
        Ok(len)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn primitives_align_to_their_size_after_the_header() {
        let mut out = Vec::new();
        let mut w = Writer::new(&mut out);
        w.u8(7);
        w.u32(0x0102_0304);
        w.u8(1);
        w.f64(1.5);
        w.string("ab");
        assert_eq!(&out[..4], &CDR_LE_HEADER);
        // u8 at 0, pad 1..4, u32 at 4, u8 at 8, pad to 16, f64 at 16, string len at 24.
        assert_eq!(out[4], 7);
        assert_eq!(&out[8..12], &[4, 3, 2, 1]);
        assert_eq!(out[12], 1);
        assert_eq!(&out[20..28], &1.5f64.to_le_bytes());
        assert_eq!(&out[28..32], &3u32.to_le_bytes());
        assert_eq!(&out[32..35], b"ab\0");

        let mut r = Reader::new(&out).unwrap();
        assert_eq!(r.u8("a").unwrap(), 7);
        assert_eq!(r.u32("b").unwrap(), 0x0102_0304);
        assert!(r.bool("c").unwrap());
        assert_eq!(r.f64("d").unwrap(), 1.5);
        assert_eq!(r.string("e").unwrap(), "ab");
        assert!(matches!(
            r.u8("f"),
            Err(CdrError::Truncated { offset: 35, .. })
        ));
    }

    #[test]
    fn hostile_lengths_are_refused_without_allocating() {
        let mut out = Vec::new();
        let mut w = Writer::new(&mut out);
        w.u32(u32::MAX);
        let mut r = Reader::new(&out).unwrap();
        assert!(r.sequence_len(1, "s").is_err());
        let mut r = Reader::new(&out).unwrap();
        assert!(r.string("s").is_err());
        assert!(matches!(
            Reader::new(&[0, 0, 0, 0]),
            Err(CdrError::Encapsulation(_))
        ));
        assert!(Reader::new(&[0, 1]).is_err());
    }
}
