//! LZF (Marc Lehmann's liblzf), the compression of PCD's `binary_compressed` data.
//!
//! Our own ~100 lines rather than the `lzf` crate: that crate is marked deprecated by its
//! author, sizes its output from the caller's length up front (a file's header could ask
//! for gigabytes), and has no way to reuse buffers. The format is small: a control byte
//! below 32 starts a run of `c + 1` literal bytes; otherwise `c >> 5` (7 meaning "plus the
//! next byte") is the length minus 2 of a copy from `((c & 31) << 8) + next + 1` bytes
//! back in the output. Both directions are checked against the `lzf` crate in the tests.

/// Why LZF data could not be decompressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum LzfError {
    /// The data ends inside a literal run or a back reference.
    #[error("the compressed data ends in the middle of a run (at byte {at})")]
    Truncated {
        /// Offset in the compressed data.
        at: usize,
    },
    /// A back reference points before the start of the output.
    #[error("a back reference at byte {at} points before the start of the data")]
    BadReference {
        /// Offset in the compressed data.
        at: usize,
    },
    /// The data decompresses to a different length than declared.
    #[error("the data decompresses to {found} bytes, not the {expected} declared")]
    Length {
        /// Bytes declared.
        expected: usize,
        /// Bytes the data holds (or more, when it overran).
        found: usize,
    },
}

/// The longest output one input byte can give: a 3-byte back reference copies 264 bytes.
pub const MAX_EXPANSION: usize = 88;

/// Bits of the compressor's hash table (16 K entries, liblzf's default).
const HASH_BITS: u32 = 14;
/// Farthest back a reference reaches (13 bits of offset).
const MAX_OFFSET: usize = 1 << 13;
/// Longest literal run of one control byte.
const MAX_LITERALS: usize = 32;
/// Longest copy of one back reference: 7 + 255 + 2.
const MAX_COPY: usize = 264;

/// Decompresses `data` into `out` (cleared first), which must come to exactly `expected`
/// bytes. Callers bound `expected` by `data.len() * MAX_EXPANSION` before trusting it.
pub fn decompress(data: &[u8], expected: usize, out: &mut Vec<u8>) -> Result<(), LzfError> {
    out.clear();
    out.reserve(expected.min(data.len().saturating_mul(MAX_EXPANSION)));
    let mut i = 0;
    while i < data.len() {
        let ctrl = usize::from(data[i]);
        let at = i;
        i += 1;
        if ctrl < 32 {
            let run = ctrl + 1;
            let Some(literals) = data.get(i..i + run) else {
                return Err(LzfError::Truncated { at });
            };
            out.extend_from_slice(literals);
            i += run;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                len += usize::from(*data.get(i).ok_or(LzfError::Truncated { at })?);
                i += 1;
            }
            let low = usize::from(*data.get(i).ok_or(LzfError::Truncated { at })?);
            i += 1;
            let back = ((ctrl & 0x1f) << 8) + low + 1;
            let Some(start) = out.len().checked_sub(back) else {
                return Err(LzfError::BadReference { at });
            };
            // Overlapping copies repeat the bytes just written, so copy one at a time.
            for k in 0..len + 2 {
                let byte = out[start + k];
                out.push(byte);
            }
        }
        if out.len() > expected {
            return Err(LzfError::Length {
                expected,
                found: out.len(),
            });
        }
    }
    if out.len() != expected {
        return Err(LzfError::Length {
            expected,
            found: out.len(),
        });
    }
    Ok(())
}

/// Compresses `input`, appending to `out`; `table` is the reusable hash table (resized
/// and cleared here). The output is never more than `input.len() / 32 + 1` bytes longer
/// than the input.
pub fn compress(input: &[u8], out: &mut Vec<u8>, table: &mut Vec<u32>) {
    table.clear();
    table.resize(1 << HASH_BITS, 0);
    let hash = |i: usize| {
        let v = u32::from(input[i]) << 16 | u32::from(input[i + 1]) << 8 | u32::from(input[i + 2]);
        (v.wrapping_mul(2_654_435_761) >> (32 - HASH_BITS)) as usize
    };
    // The control byte of the literal run being collected, and the run's length.
    let mut run_at = out.len();
    out.push(0);
    let mut run = 0usize;
    let mut i = 0;
    while i < input.len() {
        if i + 2 < input.len() {
            let h = hash(i);
            // Positions are stored plus one, so 0 means empty.
            let candidate = table[h] as usize;
            table[h] = u32::try_from(i + 1).unwrap_or(0);
            if let Some(r) = candidate.checked_sub(1) {
                let back = i - r;
                if back <= MAX_OFFSET && input[r..r + 3] == input[i..i + 3] {
                    let max = MAX_COPY.min(input.len() - i);
                    let mut len = 3;
                    while len < max && input[r + len] == input[i + len] {
                        len += 1;
                    }
                    if run == 0 {
                        out.pop();
                    } else {
                        out[run_at] = (run - 1) as u8;
                    }
                    let (code, offset) = (len - 2, back - 1);
                    if code < 7 {
                        out.push((code << 5 | offset >> 8) as u8);
                    } else {
                        out.push((7 << 5 | offset >> 8) as u8);
                        out.push((code - 7) as u8);
                    }
                    out.push(offset as u8);
                    i += len;
                    run_at = out.len();
                    out.push(0);
                    run = 0;
                    continue;
                }
            }
        }
        out.push(input[i]);
        run += 1;
        i += 1;
        if run == MAX_LITERALS {
            out[run_at] = (MAX_LITERALS - 1) as u8;
            run_at = out.len();
            out.push(0);
            run = 0;
        }
    }
    if run == 0 {
        out.pop();
    } else {
        out[run_at] = (run - 1) as u8;
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn samples() -> Vec<Vec<u8>> {
        let mut floats = Vec::new();
        for i in 0..5000u32 {
            floats.extend_from_slice(&((i / 7) as f32 * 0.01).to_le_bytes());
        }
        let noise: Vec<u8> = (0..4000u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        vec![
            Vec::new(),
            b"a".to_vec(),
            b"ab".to_vec(),
            b"aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa"
                .to_vec(),
            vec![0u8; 100_000],
            floats,
            noise,
        ]
    }

    #[test]
    fn round_trip_and_the_reference_implementation_agree() {
        let mut table = Vec::new();
        for input in samples() {
            let mut ours = Vec::new();
            compress(&input, &mut ours, &mut table);
            assert!(ours.len() <= input.len() + input.len() / 32 + 1);
            let mut back = Vec::new();
            decompress(&ours, input.len(), &mut back).unwrap();
            assert_eq!(back, input);
            if input.is_empty() {
                continue; // the lzf crate refuses empty input both ways
            }
            // Our stream decoded by the reference, and the reference's by us.
            assert_eq!(lzf::decompress(&ours, input.len()).unwrap(), input);
            if let Ok(theirs) = lzf::compress(&input) {
                decompress(&theirs, input.len(), &mut back).unwrap();
                assert_eq!(back, input);
            }
        }
    }

    #[test]
    fn a_hand_written_stream_decodes() {
        // "abc" as 3 literals, then a copy of 6 bytes from 3 back: "abcabcabc".
        let stream = [2, b'a', b'b', b'c', (4 << 5), 2];
        let mut out = Vec::new();
        decompress(&stream, 9, &mut out).unwrap();
        assert_eq!(out, b"abcabcabc");
    }

    #[test]
    fn corrupt_streams_are_errors() {
        let mut out = Vec::new();
        assert_eq!(
            decompress(&[5, 1, 2], 6, &mut out),
            Err(LzfError::Truncated { at: 0 })
        );
        assert_eq!(
            decompress(&[0, 1, 1 << 5, 9], 4, &mut out),
            Err(LzfError::BadReference { at: 2 })
        );
        assert_eq!(
            decompress(&[1, 1, 2], 3, &mut out),
            Err(LzfError::Length {
                expected: 3,
                found: 2
            })
        );
        assert!(matches!(
            decompress(&[0, 1, 7 << 5, 200, 0], 4, &mut out),
            Err(LzfError::Length { .. })
        ));
        assert_eq!(
            decompress(&[7 << 5], 4, &mut out),
            Err(LzfError::Truncated { at: 0 })
        );
    }
}
