//! PCD (Point Cloud Library) files: the layout `record` writes (binary, ascii or
//! binary_compressed), and a reader for any PCD with x, y, z in any of the three.
//!
//! The fields are `x y z intensity time_ns ring return label cluster sensor`, one record per point, little
//! endian, as PCL, Open3D and CloudCompare read them. The frame's sequence number and
//! sensor times go in a `#` comment line of the header (PCD readers skip comments).
//! `binary_compressed` is PCL's: two little-endian u32 (compressed and uncompressed
//! size), then the data LZF-compressed with each field's values stored together
//! (all x, then all y, ...), which is what makes it compress.

use std::io::Write;

use crate::fields::{is_finite, push_row, set, slot_of, Slot};
use crate::files::Capacity;
use crate::lzf;
use crate::{FrameHeader, Point};

/// The header's `FIELDS`, `SIZE`, `TYPE` and `COUNT` lines for [`Point`].
const FIELD_LINES: &str = "FIELDS x y z intensity time_ns ring return label cluster sensor\n\
SIZE 4 4 4 2 4 1 1 1 2 1\n\
TYPE F F F U U U U U U U\n\
COUNT 1 1 1 1 1 1 1 1 1 1\n";

/// Bytes of each field lidarflow writes, in `FIELD_LINES` order.
const FIELD_BYTES: [usize; 10] = [4, 4, 4, 2, 4, 1, 1, 1, 2, 1];

/// Bytes of one point record in a binary file.
pub const RECORD_BYTES: usize = 4 + 4 + 4 + 2 + 4 + 1 + 1 + 1 + 2 + 1;

/// How a PCD file's data section is stored (its `DATA` line).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PcdEncoding {
    /// One text row per point.
    Ascii,
    /// Little-endian records, one per point.
    Binary,
    /// PCL's LZF-compressed, field-by-field layout.
    BinaryCompressed,
}

impl PcdEncoding {
    /// The word on the `DATA` line.
    pub fn as_str(self) -> &'static str {
        match self {
            PcdEncoding::Ascii => "ascii",
            PcdEncoding::Binary => "binary",
            PcdEncoding::BinaryCompressed => "binary_compressed",
        }
    }
}

/// Why a PCD file could not be read.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum PcdError {
    /// The header ended before `DATA`, or a header line could not be parsed.
    #[error("PCD header is malformed at line {line}: {reason}")]
    Header {
        /// 1-based header line.
        line: usize,
        /// What was wrong.
        reason: String,
    },
    /// The fields lack a readable `x`, `y` or `z` (float, or integer of 1-8 bytes).
    #[error("PCD fields are `{found}`: a point cloud needs x, y and z")]
    Fields {
        /// The `FIELDS` line as found.
        found: String,
    },
    /// A field's `TYPE`/`SIZE` pair is not one PCD defines (F 4/8, U or I 1/2/4/8).
    #[error("PCD field `{field}` has TYPE {kind} SIZE {size}: expected F with 4 or 8, U or I with 1, 2, 4 or 8")]
    FieldType {
        /// The field's name.
        field: String,
        /// Its `TYPE` letter.
        kind: char,
        /// Its `SIZE`.
        size: usize,
    },
    /// The data is neither `ascii`, `binary` nor `binary_compressed`.
    #[error("PCD data encoding `{0}` is not supported (ascii, binary or binary_compressed)")]
    Encoding(String),
    /// The data section is shorter than `POINTS` records.
    #[error("PCD data is truncated: {points} points need {needed} bytes, {found} present")]
    Truncated {
        /// Points the header declares.
        points: usize,
        /// Bytes (ascii: rows) those points need.
        needed: usize,
        /// Bytes (ascii: rows) present after the header.
        found: usize,
    },
    /// An ascii row lacks a value or holds one that is not a number.
    #[error("PCD ascii data at line {line}: {reason}")]
    Row {
        /// 1-based line of the file.
        line: usize,
        /// What was wrong.
        reason: String,
    },
    /// `binary_compressed` data whose sizes or LZF stream are wrong.
    #[error("PCD binary_compressed data is corrupt: {0}")]
    Compressed(String),
}

/// Header metadata and points read back from a PCD file.
#[derive(Debug, Clone, PartialEq)]
pub struct PcdCloud {
    /// Frame sequence number, when the file carries lidarflow's comment line.
    pub sequence: Option<u64>,
    /// Sensor time of the first point (ns since the epoch), from the comment line.
    pub first_point_ns: Option<u64>,
    /// The points (every field).
    pub points: Vec<Point>,
}

/// Encodes a frame as a binary PCD file into `out`, clearing it first (callers reuse
/// one buffer for every frame, so recording allocates nothing in steady state).
pub fn encode_binary(header: &FrameHeader, points: &[Point], out: &mut Vec<u8>) {
    encode_with(
        header,
        points,
        PcdEncoding::Binary,
        out,
        &mut Vec::new(),
        &mut Vec::new(),
    );
}

/// Encodes a frame as a PCD file of any encoding into `out`, clearing it first.
pub fn encode(header: &FrameHeader, points: &[Point], encoding: PcdEncoding, out: &mut Vec<u8>) {
    encode_with(
        header,
        points,
        encoding,
        out,
        &mut Vec::new(),
        &mut Vec::new(),
    );
}

/// [`encode`] with the compressed encoding's buffers (field-major data, LZF hash table)
/// passed in, so a caller that keeps them allocates nothing per frame.
pub(crate) fn encode_with(
    header: &FrameHeader,
    points: &[Point],
    encoding: PcdEncoding,
    out: &mut Vec<u8>,
    soa: &mut Vec<u8>,
    table: &mut Vec<u32>,
) {
    out.clear();
    out.reserve(256 + points.len() * RECORD_BYTES);
    // Writing to a Vec cannot fail.
    let _ = write!(
        out,
        "# .PCD v0.7 - Point Cloud Data file format\n\
         # lidarflow sequence={} first_point_ns={} last_point_ns={}\n\
         VERSION 0.7\n{FIELD_LINES}WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {}\n",
        header.sequence,
        header.first_point_ns,
        header.last_point_ns,
        encoding.as_str(),
        n = points.len(),
    );
    match encoding {
        PcdEncoding::Binary => {
            for p in points {
                for field in 0..FIELD_BYTES.len() {
                    push_field(out, p, field);
                }
            }
        }
        PcdEncoding::Ascii => {
            for p in points {
                push_row(out, p, b' ');
            }
        }
        PcdEncoding::BinaryCompressed => {
            soa.clear();
            soa.reserve(points.len() * RECORD_BYTES);
            for field in 0..FIELD_BYTES.len() {
                for p in points {
                    push_field(soa, p, field);
                }
            }
            let sizes_at = out.len();
            out.extend_from_slice(&[0; 8]);
            lzf::compress(soa, out, table);
            let compressed = (out.len() - sizes_at - 8) as u32;
            out[sizes_at..sizes_at + 4].copy_from_slice(&compressed.to_le_bytes());
            out[sizes_at + 4..sizes_at + 8].copy_from_slice(&(soa.len() as u32).to_le_bytes());
        }
    }
}

/// Appends field number `field` (in `FIELD_LINES` order) of `p`, little endian.
fn push_field(out: &mut Vec<u8>, p: &Point, field: usize) {
    match field {
        0 => out.extend_from_slice(&p.x.to_le_bytes()),
        1 => out.extend_from_slice(&p.y.to_le_bytes()),
        2 => out.extend_from_slice(&p.z.to_le_bytes()),
        3 => out.extend_from_slice(&p.intensity.to_le_bytes()),
        4 => out.extend_from_slice(&p.time_offset_ns.to_le_bytes()),
        5 => out.push(p.ring),
        6 => out.push(p.return_index),
        7 => out.push(p.label),
        8 => out.extend_from_slice(&p.cluster.to_le_bytes()),
        _ => out.push(p.sensor),
    }
}

/// One declared field of a PCD file.
#[derive(Debug, Clone)]
struct Declared {
    name: String,
    size: usize,
    kind: u8,
    count: usize,
}

/// A field lidarflow reads: where its first value sits and how to read it.
#[derive(Debug, Clone, Copy)]
struct Field {
    /// Byte of point 0's value in the data.
    base: usize,
    /// Bytes from one point's value to the next.
    stride: usize,
    size: usize,
    kind: u8,
    /// Index of the value in an ascii row.
    column: usize,
}

impl Field {
    /// Point `n`'s value, as f64 (`data` holds every point, checked by the caller).
    fn read(&self, data: &[u8], n: usize) -> f64 {
        let at = self.base + n * self.stride;
        let Some(b) = data.get(at..at + self.size) else {
            return f64::NAN;
        };
        let a4 = || [b[0], b[1], b[2], b[3]];
        let a8 = || [b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]];
        match (self.kind, self.size) {
            (b'F', 4) => f64::from(f32::from_le_bytes(a4())),
            (b'F', 8) => f64::from_le_bytes(a8()),
            (b'U', 1) => f64::from(b[0]),
            (b'U', 2) => f64::from(u16::from_le_bytes([b[0], b[1]])),
            (b'U', 4) => f64::from(u32::from_le_bytes(a4())),
            (b'U', 8) => u64::from_le_bytes(a8()) as f64,
            (b'I', 1) => f64::from(b[0] as i8),
            (b'I', 2) => f64::from(i16::from_le_bytes([b[0], b[1]])),
            (b'I', 4) => f64::from(i32::from_le_bytes(a4())),
            (b'I', 8) => i64::from_le_bytes(a8()) as f64,
            _ => f64::NAN,
        }
    }
}

/// What a PCD header says.
struct Header {
    fields: Vec<Declared>,
    points: usize,
    encoding: PcdEncoding,
    /// Byte where the data starts.
    data_at: usize,
    /// Lines in the header (the data's first line is `lines + 1`).
    lines: usize,
    sequence: Option<u64>,
    first_point_ns: Option<u64>,
}

/// Parses the header, up to and including its `DATA` line.
fn parse_header(bytes: &[u8]) -> Result<Header, PcdError> {
    let mut offset = 0;
    let mut line_no = 0;
    let mut points_declared = None;
    let mut sequence = None;
    let mut first_point_ns = None;
    let (mut names, mut sizes, mut kinds, mut counts): (Vec<String>, Vec<usize>, Vec<u8>, _) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let encoding = loop {
        line_no += 1;
        let rest = &bytes[offset..];
        let Some(end) = rest.iter().position(|&b| b == b'\n') else {
            return Err(PcdError::Header {
                line: line_no,
                reason: "the header ends before a DATA line".into(),
            });
        };
        let line = String::from_utf8_lossy(&rest[..end]);
        let line = line.trim();
        offset += end + 1;
        if let Some(comment) = line.strip_prefix('#') {
            for word in comment.split_whitespace() {
                if let Some(v) = word.strip_prefix("sequence=") {
                    sequence = v.parse().ok();
                } else if let Some(v) = word.strip_prefix("first_point_ns=") {
                    first_point_ns = v.parse().ok();
                }
            }
            continue;
        }
        let (key, value) = line.split_once(' ').unwrap_or((line, ""));
        let value = value.trim();
        let words = || value.split_whitespace();
        let numbers = |what: &str| -> Result<Vec<usize>, PcdError> {
            words()
                .map(|w| w.parse::<usize>())
                .collect::<Result<_, _>>()
                .map_err(|_| PcdError::Header {
                    line: line_no,
                    reason: format!("{what} `{value}` is not a list of counts"),
                })
        };
        match key {
            "FIELDS" => names = words().map(str::to_string).collect(),
            "SIZE" => sizes = numbers("SIZE")?,
            "COUNT" => counts = numbers("COUNT")?,
            "TYPE" => kinds = words().map(|w| w.bytes().next().unwrap_or(b'?')).collect(),
            "POINTS" => {
                points_declared = Some(value.parse::<usize>().map_err(|_| PcdError::Header {
                    line: line_no,
                    reason: format!("POINTS `{value}` is not a count"),
                })?);
            }
            "DATA" => match value {
                "binary" => break PcdEncoding::Binary,
                "ascii" => break PcdEncoding::Ascii,
                "binary_compressed" => break PcdEncoding::BinaryCompressed,
                other => return Err(PcdError::Encoding(other.to_string())),
            },
            _ => {}
        }
    };
    let points = points_declared.ok_or(PcdError::Header {
        line: line_no,
        reason: "no POINTS line before DATA".into(),
    })?;
    if counts.is_empty() {
        counts = vec![1; names.len()];
    }
    if sizes.len() != names.len() || kinds.len() != names.len() || counts.len() != names.len() {
        return Err(PcdError::Header {
            line: line_no,
            reason: format!(
                "FIELDS has {} names but SIZE {}, TYPE {} and COUNT {} entries",
                names.len(),
                sizes.len(),
                kinds.len(),
                counts.len()
            ),
        });
    }
    let mut fields = Vec::with_capacity(names.len());
    for (((name, size), kind), count) in names.into_iter().zip(sizes).zip(kinds).zip(counts) {
        let known = matches!((kind, size), (b'F', 4 | 8) | (b'U' | b'I', 1 | 2 | 4 | 8));
        if !known {
            return Err(PcdError::FieldType {
                field: name,
                kind: char::from(kind),
                size,
            });
        }
        fields.push(Declared {
            name,
            size,
            kind,
            count,
        });
    }
    Ok(Header {
        fields,
        points,
        encoding,
        data_at: offset,
        lines: line_no,
        sequence,
        first_point_ns,
    })
}

/// The number of points a PCD header declares (reads only the header).
pub fn header_points(bytes: &[u8]) -> Result<usize, PcdError> {
    parse_header(bytes).map(|h| h.points)
}

/// What the header of a PCD file of `file_bytes` bytes claims, and how many points its
/// data can hold: binary records, ascii rows, or LZF at its most (the decoder refuses
/// the same claims before it allocates).
pub(crate) fn header_capacity(bytes: &[u8], file_bytes: u64) -> Result<Capacity, PcdError> {
    let header = parse_header(bytes)?;
    let claimed = header.points as u64;
    let body_bytes = file_bytes.saturating_sub(header.data_at as u64);
    let record_bytes: u64 = header
        .fields
        .iter()
        .map(|f| (f.size as u64).saturating_mul(f.count as u64))
        .fold(0, u64::saturating_add);
    Ok(match header.encoding {
        PcdEncoding::Binary => Capacity::records(claimed, body_bytes, record_bytes),
        PcdEncoding::Ascii => Capacity::ascii(claimed, body_bytes),
        PcdEncoding::BinaryCompressed => {
            // Two u32 sizes, then the stream; the uncompressed size is a u32 too.
            let stream = body_bytes.saturating_sub(8);
            let expanded = stream
                .saturating_mul(lzf::MAX_EXPANSION as u64)
                .min(u64::from(u32::MAX));
            Capacity {
                claimed,
                possible: expanded / record_bytes.max(1),
                body_bytes,
                rule: format!(
                    "{record_bytes} bytes per point, LZF expanding at most {}x",
                    lzf::MAX_EXPANSION
                ),
            }
        }
    })
}

/// Reads a PCD file: lidarflow's own, or any other with `x y z` fields (PCL, Open3D,
/// CloudCompare), ascii, binary or binary_compressed. Fields lidarflow knows by name
/// (`intensity`, `time_ns` or `t`, `time` in seconds, `ring`, `return`, `label`,
/// `cluster`) are kept, the rest skipped; points with NaN coordinates are skipped.
pub fn decode(bytes: &[u8]) -> Result<PcdCloud, PcdError> {
    let mut points = Vec::new();
    let (sequence, first_point_ns) = decode_into(bytes, &mut points, &mut Vec::new())?;
    Ok(PcdCloud {
        sequence,
        first_point_ns,
        points,
    })
}

/// [`decode`] into `out` (cleared first), with `scratch` for decompressed data; returns
/// the comment line's sequence and first point time.
pub(crate) fn decode_into(
    bytes: &[u8],
    out: &mut Vec<Point>,
    scratch: &mut Vec<u8>,
) -> Result<(Option<u64>, Option<u64>), PcdError> {
    out.clear();
    let header = parse_header(bytes)?;
    let points = header.points;
    let compressed = header.encoding == PcdEncoding::BinaryCompressed;
    let record_bytes: usize = header.fields.iter().map(|f| f.size * f.count).sum();
    // slot -> field
    let mut slots: Vec<(Slot, Field)> = Vec::with_capacity(header.fields.len());
    let (mut offset, mut column) = (0usize, 0usize);
    for f in &header.fields {
        let field_bytes = f.size * f.count;
        let field = Field {
            base: if compressed {
                offset.saturating_mul(points)
            } else {
                offset
            },
            stride: if compressed {
                field_bytes
            } else {
                record_bytes
            },
            size: f.size,
            kind: f.kind,
            column,
        };
        if let Some(slot) = slot_of(&f.name) {
            if f.count >= 1 && !slots.iter().any(|(s, _)| *s == slot) {
                slots.push((slot, field));
            }
        }
        offset += field_bytes;
        column += f.count;
    }
    let has = |s: Slot| slots.iter().any(|(slot, _)| *slot == s);
    if !(has(Slot::X) && has(Slot::Y) && has(Slot::Z)) {
        let names: Vec<&str> = header.fields.iter().map(|f| f.name.as_str()).collect();
        return Err(PcdError::Fields {
            found: names.join(" "),
        });
    }
    let data = &bytes[header.data_at..];
    let needed = points.saturating_mul(record_bytes);
    match header.encoding {
        PcdEncoding::Ascii => {
            let mut rows = data
                .split(|&b| b == b'\n')
                .enumerate()
                .map(|(i, row)| (header.lines + 1 + i, row))
                .filter(|(_, row)| !row.trim_ascii().is_empty());
            out.reserve(points.min(Capacity::ascii(0, data.len() as u64).possible as usize));
            for n in 0..points {
                let Some((line, row)) = rows.next() else {
                    return Err(PcdError::Truncated {
                        points,
                        needed: points,
                        found: n,
                    });
                };
                let row = std::str::from_utf8(row).map_err(|_| PcdError::Row {
                    line,
                    reason: "not text".into(),
                })?;
                let mut point = Point::default();
                for (slot, field) in &slots {
                    let word = row.split_ascii_whitespace().nth(field.column);
                    let Some(word) = word else {
                        return Err(PcdError::Row {
                            line,
                            reason: format!(
                                "{column} values expected, value {} missing",
                                field.column + 1
                            ),
                        });
                    };
                    let v = word.parse::<f64>().map_err(|_| PcdError::Row {
                        line,
                        reason: format!("`{word}` is not a number"),
                    })?;
                    set(&mut point, *slot, v);
                }
                if is_finite(&point) {
                    out.push(point);
                }
            }
        }
        PcdEncoding::Binary => {
            if data.len() < needed {
                return Err(PcdError::Truncated {
                    points,
                    needed,
                    found: data.len(),
                });
            }
            decode_records(&data[..needed], points, &slots, out);
        }
        PcdEncoding::BinaryCompressed => {
            let word = |at: usize| {
                data.get(at..at + 4)
                    .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
            };
            let (Some(compressed_bytes), Some(uncompressed_bytes)) = (word(0), word(4)) else {
                return Err(PcdError::Truncated {
                    points,
                    needed: 8,
                    found: data.len(),
                });
            };
            if uncompressed_bytes != needed {
                return Err(PcdError::Compressed(format!(
                    "the data decompresses to {uncompressed_bytes} bytes, but {points} points \
                     of {record_bytes} bytes need {needed}"
                )));
            }
            let Some(stream) = data.get(8..8 + compressed_bytes) else {
                return Err(PcdError::Truncated {
                    points,
                    needed: 8 + compressed_bytes,
                    found: data.len(),
                });
            };
            if needed > stream.len().saturating_mul(lzf::MAX_EXPANSION) {
                return Err(PcdError::Compressed(format!(
                    "{compressed_bytes} compressed bytes cannot hold {needed}"
                )));
            }
            if needed > 0 {
                lzf::decompress(stream, needed, scratch)
                    .map_err(|e| PcdError::Compressed(e.to_string()))?;
            } else {
                scratch.clear();
            }
            decode_records(scratch, points, &slots, out);
        }
    }
    Ok((header.sequence, header.first_point_ns))
}

/// Reads `points` points from binary `data` (all present) through `slots`.
fn decode_records(data: &[u8], points: usize, slots: &[(Slot, Field)], out: &mut Vec<Point>) {
    out.reserve(points);
    for n in 0..points {
        let mut point = Point::default();
        for (slot, field) in slots {
            set(&mut point, *slot, field.read(data, n));
        }
        if is_finite(&point) {
            out.push(point);
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn sample_points() -> Vec<Point> {
        (0..5u8)
            .map(|i| Point {
                intensity: u16::from(i) * 40,
                ring: i,
                return_index: i % 2,
                label: i % 3,
                cluster: u16::from(i) * 300,
                time_offset_ns: u32::from(i) * 55_296,
                ..Point::at(f32::from(i) + 0.25, -f32::from(i) / 3.0, 0.1 * f32::from(i))
            })
            .collect()
    }

    #[test]
    fn every_encoding_round_trips_every_written_field() {
        let header = FrameHeader {
            sequence: 42,
            first_point_ns: 1_700_000_000_123_456_789,
            ..FrameHeader::default()
        };
        let points = sample_points();
        for encoding in [
            PcdEncoding::Binary,
            PcdEncoding::Ascii,
            PcdEncoding::BinaryCompressed,
        ] {
            let mut buf = Vec::new();
            encode(&header, &points, encoding, &mut buf);
            let cloud = decode(&buf).unwrap();
            assert_eq!(cloud.sequence, Some(42), "{encoding:?}");
            assert_eq!(cloud.first_point_ns, Some(1_700_000_000_123_456_789));
            assert_eq!(cloud.points, points, "{encoding:?}");
        }
        let mut buf = Vec::new();
        encode(&header, &[], PcdEncoding::BinaryCompressed, &mut buf);
        assert!(decode(&buf).unwrap().points.is_empty());
    }

    #[test]
    fn header_is_what_pcl_expects() {
        let mut buf = Vec::new();
        encode_binary(&FrameHeader::default(), &sample_points(), &mut buf);
        let text = String::from_utf8_lossy(&buf);
        assert!(text.contains("\nWIDTH 5\nHEIGHT 1\n"));
        assert!(text.contains("\nPOINTS 5\nDATA binary\n"));
        let header_len = text.find("DATA binary\n").unwrap() + "DATA binary\n".len();
        assert_eq!(buf.len() - header_len, 5 * RECORD_BYTES);
        assert_eq!(header_points(&buf), Ok(5));
    }

    /// A binary_compressed file written byte by byte from PCL's layout: sizes, then an
    /// LZF stream (written by hand: literals and one back reference) of x x y y z z i i.
    #[test]
    fn a_hand_made_binary_compressed_file_is_read() {
        let mut file = b"# made by hand\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\n\
TYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\n\
DATA binary_compressed\n"
            .to_vec();
        let f = |v: f32| v.to_le_bytes();
        let mut stream = vec![7u8]; // 8 literals: x0 x1
        stream.extend(f(1.5));
        stream.extend(f(-2.0));
        stream.extend([6 << 5, 7]); // copy 8 bytes from 8 back: y = x
        stream.push(15); // 16 literals: z0 z1 i0 i1
        for v in [3.0f32, 4.0, 12.0, 300.0] {
            stream.extend(f(v));
        }
        file.extend((stream.len() as u32).to_le_bytes());
        file.extend(32u32.to_le_bytes());
        file.extend(&stream);
        let points = decode(&file).unwrap().points;
        let xyzi: Vec<_> = points
            .iter()
            .map(|p| (p.x, p.y, p.z, p.intensity))
            .collect();
        assert_eq!(xyzi, [(1.5, 1.5, 3.0, 12), (-2.0, -2.0, 4.0, 300)]);
    }

    #[test]
    fn truncated_data_is_an_error_naming_the_sizes() {
        let mut buf = Vec::new();
        encode_binary(&FrameHeader::default(), &sample_points(), &mut buf);
        buf.truncate(buf.len() - 3);
        assert_eq!(
            decode(&buf),
            Err(PcdError::Truncated {
                points: 5,
                needed: 120,
                found: 117
            })
        );
    }

    #[test]
    fn truncated_or_corrupt_files_of_every_encoding_are_errors() {
        let points: Vec<Point> = (0..200)
            .map(|i| Point::at(i as f32 * 0.01, 1.0, 2.0))
            .collect();
        for encoding in [
            PcdEncoding::Binary,
            PcdEncoding::Ascii,
            PcdEncoding::BinaryCompressed,
        ] {
            let mut buf = Vec::new();
            encode(&FrameHeader::default(), &points, encoding, &mut buf);
            let data_at = parse_header(&buf).unwrap().data_at;
            // Every cut inside the file is refused, none panics.
            for cut in (0..buf.len() - 1).step_by(7) {
                let partial = &buf[..cut];
                assert!(decode(partial).is_err(), "{encoding:?} cut at {cut}");
            }
            // Flipped bytes in the data: an error or a cloud, never a panic.
            for at in (data_at..buf.len()).step_by(5) {
                let mut bad = buf.clone();
                bad[at] ^= 0xa5;
                let _ = decode(&bad);
            }
        }
        let compressed_lie = b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1000000000\n\
DATA binary_compressed\n\x04\x00\x00\x00\x00\x50\xd6\xdc\x01\x02\x03\x04";
        assert!(matches!(
            decode(compressed_lie),
            Err(PcdError::Compressed(_))
        ));
    }

    #[test]
    fn foreign_files_are_read_by_field_name() {
        // Open3D-style: x y z as doubles plus rgb we do not keep, ascii.
        let ascii = b"VERSION 0.7\nFIELDS x y z rgb\nSIZE 8 8 8 4\nTYPE F F F F\nCOUNT 1 1 1 1\n\
WIDTH 2\nHEIGHT 1\nPOINTS 3\nDATA ascii\n1.5 -2 3 0\nnan nan nan 0\n4 5 6.25 0\n";
        let cloud = decode(ascii).unwrap();
        assert_eq!(cloud.points.len(), 2, "the NaN point is skipped");
        assert_eq!(
            (cloud.points[1].x, cloud.points[1].y, cloud.points[1].z),
            (4.0, 5.0, 6.25)
        );
        assert_eq!(cloud.points[0].x, 1.5);
        // PCL-style binary: x y z intensity(float) with padding field `_` (count 4),
        // and ouster-ros's `t` (u32 ns) and `ring` (u16).
        let mut binary = b"FIELDS x y z _ intensity t ring\nSIZE 4 4 4 1 4 4 2\n\
TYPE F F F U F U U\nCOUNT 1 1 1 4 1 1 1\nPOINTS 1\nDATA binary\n"
            .to_vec();
        for v in [7.0f32, 8.0, 9.0] {
            binary.extend_from_slice(&v.to_le_bytes());
        }
        binary.extend_from_slice(&[0, 0, 0, 0]);
        binary.extend_from_slice(&70000.0f32.to_le_bytes());
        binary.extend_from_slice(&51_200u32.to_le_bytes());
        binary.extend_from_slice(&63u16.to_le_bytes());
        let p = decode(&binary).unwrap().points[0];
        assert_eq!((p.x, p.y, p.z, p.intensity), (7.0, 8.0, 9.0, u16::MAX));
        assert_eq!((p.time_offset_ns, p.ring), (51_200, 63));
    }

    #[test]
    fn files_without_xyz_or_with_unknown_encodings_are_refused() {
        let no_z = b"FIELDS x y\nSIZE 4 4\nTYPE F F\nPOINTS 0\nDATA binary\n";
        assert!(matches!(decode(no_z), Err(PcdError::Fields { .. })));
        let lzma = b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 0\nDATA binary_lzma\n";
        assert_eq!(decode(lzma), Err(PcdError::Encoding("binary_lzma".into())));
        let half = b"FIELDS x y z\nSIZE 4 4 2\nTYPE F F F\nPOINTS 0\nDATA binary\n";
        assert_eq!(
            decode(half),
            Err(PcdError::FieldType {
                field: "z".into(),
                kind: 'F',
                size: 2
            })
        );
        let mismatched = b"FIELDS x y z\nSIZE 4 4\nTYPE F F F\nPOINTS 0\nDATA binary\n";
        assert!(matches!(decode(mismatched), Err(PcdError::Header { .. })));
        let short_ascii = b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 2\nDATA ascii\n1 2 3\n";
        assert!(matches!(
            decode(short_ascii),
            Err(PcdError::Truncated { .. })
        ));
        let bad_row =
            b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 2\nDATA ascii\n1 2 3\n1 two 3\n";
        assert_eq!(
            decode(bad_row),
            Err(PcdError::Row {
                line: 7,
                reason: "`two` is not a number".into()
            })
        );
        assert!(matches!(
            decode(b"VERSION 0.7\n"),
            Err(PcdError::Header { .. })
        ));
    }
}
