//! PCD (Point Cloud Library) files: the binary layout `record` writes, and a reader for
//! any PCD with x, y, z (binary or ascii).
//!
//! The fields are `x y z intensity time_ns ring return label cluster`, one record per point, little
//! endian, as PCL, Open3D and CloudCompare read them. The frame's sequence number and
//! sensor times go in a `#` comment line of the header (PCD readers skip comments).

use std::io::Write;

use crate::{FrameHeader, Point};

/// The header's `FIELDS`, `SIZE`, `TYPE` and `COUNT` lines for [`Point`].
const FIELD_LINES: &str = "FIELDS x y z intensity time_ns ring return label cluster\n\
SIZE 4 4 4 2 4 1 1 1 2\n\
TYPE F F F U U U U U U\n\
COUNT 1 1 1 1 1 1 1 1 1\n";

/// Bytes of one point record in a binary file.
pub const RECORD_BYTES: usize = 4 + 4 + 4 + 2 + 4 + 1 + 1 + 1 + 2;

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
    /// The data is neither `binary` nor `ascii` (e.g. `binary_compressed`).
    #[error(
        "PCD data encoding `{0}` is not supported (binary or ascii; re-save the file with \
         pcl_convert_pcd_ascii_binary or Open3D)"
    )]
    Encoding(String),
    /// The data section is shorter than `POINTS` records.
    #[error("PCD data is truncated: {points} points need {needed} bytes, {found} present")]
    Truncated {
        /// Points the header declares.
        points: usize,
        /// Bytes those points need.
        needed: usize,
        /// Bytes present after the header.
        found: usize,
    },
}

/// Header metadata and points read back from a PCD file.
#[derive(Debug, Clone, PartialEq)]
pub struct PcdCloud {
    /// Frame sequence number, when the file carries lidarflow's comment line.
    pub sequence: Option<u64>,
    /// Sensor time of the first point (ns since the epoch), from the comment line.
    pub first_point_ns: Option<u64>,
    /// The points (every field but `reserved`).
    pub points: Vec<Point>,
}

/// Encodes a frame as a binary PCD file into `out`, clearing it first (callers reuse
/// one buffer for every frame, so recording allocates nothing in steady state).
pub fn encode_binary(header: &FrameHeader, points: &[Point], out: &mut Vec<u8>) {
    out.clear();
    out.reserve(256 + points.len() * RECORD_BYTES);
    // Writing to a Vec cannot fail.
    let _ = write!(
        out,
        "# .PCD v0.7 - Point Cloud Data file format\n\
         # lidarflow sequence={} first_point_ns={} last_point_ns={}\n\
         VERSION 0.7\n{FIELD_LINES}WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n",
        header.sequence,
        header.first_point_ns,
        header.last_point_ns,
        n = points.len(),
    );
    for p in points {
        out.extend_from_slice(&p.x.to_le_bytes());
        out.extend_from_slice(&p.y.to_le_bytes());
        out.extend_from_slice(&p.z.to_le_bytes());
        out.extend_from_slice(&p.intensity.to_le_bytes());
        out.extend_from_slice(&p.time_offset_ns.to_le_bytes());
        out.push(p.ring);
        out.push(p.return_index);
        out.push(p.label);
        out.extend_from_slice(&p.cluster.to_le_bytes());
    }
}

/// One field of a PCD file: where it sits in a record and how to read it.
#[derive(Debug, Clone, Copy)]
struct Field {
    offset: usize,
    size: usize,
    kind: u8,
}

impl Field {
    /// The field's first value in a binary record, as f64.
    fn read(&self, record: &[u8]) -> f64 {
        let b = &record[self.offset..self.offset + self.size];
        match (self.kind, self.size) {
            (b'F', 4) => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            (b'F', 8) => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
            (b'U', 1) => f64::from(b[0]),
            (b'U', 2) => f64::from(u16::from_le_bytes([b[0], b[1]])),
            (b'U', 4) => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            (b'I', 1) => f64::from(b[0] as i8),
            (b'I', 2) => f64::from(i16::from_le_bytes([b[0], b[1]])),
            (b'I', 4) => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            (b'U', 8) => {
                u64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f64
            }
            (b'I', 8) => {
                i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f64
            }
            _ => f64::NAN,
        }
    }
}

/// The point fields a PCD file may carry, by name, and the slot each fills.
const KNOWN: [&str; 9] = [
    "x",
    "y",
    "z",
    "intensity",
    "time_ns",
    "ring",
    "return",
    "label",
    "cluster",
];

/// Sets point field `slot` (an index into [`KNOWN`]) from `v`, saturating integers.
fn set(point: &mut Point, slot: usize, v: f64) {
    let sat = |max: f64| {
        if v.is_finite() {
            v.clamp(0.0, max)
        } else {
            0.0
        }
    };
    match slot {
        0 => point.x = v as f32,
        1 => point.y = v as f32,
        2 => point.z = v as f32,
        3 => point.intensity = sat(f64::from(u16::MAX)) as u16,
        4 => point.time_offset_ns = sat(f64::from(u32::MAX)) as u32,
        5 => point.ring = sat(255.0) as u8,
        6 => point.return_index = sat(255.0) as u8,
        7 => point.label = sat(255.0) as u8,
        _ => point.cluster = sat(f64::from(u16::MAX)) as u16,
    }
}

/// Reads a PCD file: lidarflow's own, or any other with `x y z` fields (PCL, Open3D,
/// CloudCompare), binary or ascii. Fields lidarflow knows by name (`intensity`,
/// `time_ns`, `ring`, `return`, `label`, `cluster`) are kept, the rest skipped.
pub fn decode(bytes: &[u8]) -> Result<PcdCloud, PcdError> {
    let mut offset = 0;
    let mut line_no = 0;
    let mut points_declared = None;
    let mut sequence = None;
    let mut first_point_ns = None;
    let (mut names, mut sizes, mut kinds, mut counts) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let ascii = loop {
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
                "binary" => break false,
                "ascii" => break true,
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
    // slot -> (field, value index in an ascii row)
    let mut slots: [Option<(Field, usize)>; KNOWN.len()] = [None; KNOWN.len()];
    let (mut record_bytes, mut column) = (0, 0);
    for i in 0..names.len() {
        let field = Field {
            offset: record_bytes,
            size: sizes[i],
            kind: kinds[i],
        };
        let readable = matches!(
            (field.kind, field.size),
            (b'F', 4 | 8) | (b'U' | b'I', 1 | 2 | 4 | 8)
        );
        if let Some(slot) = KNOWN.iter().position(|k| *k == names[i]) {
            if readable && counts[i] >= 1 {
                slots[slot] = Some((field, column));
            }
        }
        record_bytes += sizes[i] * counts[i];
        column += counts[i];
    }
    if slots[..3].iter().any(Option::is_none) {
        return Err(PcdError::Fields {
            found: names.join(" "),
        });
    }
    let data = &bytes[offset..];
    let mut out = Vec::with_capacity(points.min(data.len() / record_bytes.max(1) + 1));
    if ascii {
        let text = String::from_utf8_lossy(data);
        let mut rows = text.lines().filter(|l| !l.trim().is_empty());
        for n in 0..points {
            let Some(row) = rows.next() else {
                return Err(PcdError::Truncated {
                    points,
                    needed: points,
                    found: n,
                });
            };
            let values: Vec<&str> = row.split_whitespace().collect();
            let mut point = Point::default();
            for (slot, entry) in slots.iter().enumerate() {
                if let Some((_, col)) = entry {
                    let v = values
                        .get(*col)
                        .and_then(|w| w.parse::<f64>().ok())
                        .unwrap_or(f64::NAN);
                    set(&mut point, slot, v);
                }
            }
            out.push(point);
        }
    } else {
        let needed = points * record_bytes;
        if data.len() < needed {
            return Err(PcdError::Truncated {
                points,
                needed,
                found: data.len(),
            });
        }
        for record in data[..needed].chunks_exact(record_bytes.max(1)) {
            let mut point = Point::default();
            for (slot, entry) in slots.iter().enumerate() {
                if let Some((field, _)) = entry {
                    set(&mut point, slot, field.read(record));
                }
            }
            out.push(point);
        }
    }
    Ok(PcdCloud {
        sequence,
        first_point_ns,
        points: out,
    })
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
                ..Point::at(f32::from(i) + 0.25, -f32::from(i), 0.5 * f32::from(i))
            })
            .collect()
    }

    #[test]
    fn binary_round_trip_keeps_every_written_field() {
        let header = FrameHeader {
            sequence: 42,
            first_point_ns: 1_700_000_000_123_456_789,
            ..FrameHeader::default()
        };
        let points = sample_points();
        let mut buf = Vec::new();
        encode_binary(&header, &points, &mut buf);
        let cloud = decode(&buf).unwrap();
        assert_eq!(cloud.sequence, Some(42));
        assert_eq!(cloud.first_point_ns, Some(1_700_000_000_123_456_789));
        assert_eq!(cloud.points, points);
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
                needed: 115,
                found: 112
            })
        );
    }

    #[test]
    fn foreign_files_are_read_by_field_name() {
        // Open3D-style: x y z as doubles plus rgb we do not keep, ascii.
        let ascii = b"VERSION 0.7\nFIELDS x y z rgb\nSIZE 8 8 8 4\nTYPE F F F F\nCOUNT 1 1 1 1\n\
WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n1.5 -2 3 0\n4 5 6.25 0\n";
        let cloud = decode(ascii).unwrap();
        assert_eq!(cloud.points.len(), 2);
        assert_eq!(
            (cloud.points[1].x, cloud.points[1].y, cloud.points[1].z),
            (4.0, 5.0, 6.25)
        );
        assert_eq!(cloud.points[0].x, 1.5);
        // PCL-style binary: x y z intensity(float) with padding field `_` (count 4).
        let mut binary =
            b"FIELDS x y z _ intensity\nSIZE 4 4 4 1 4\nTYPE F F F U F\nCOUNT 1 1 1 4 1\n\
POINTS 1\nDATA binary\n"
                .to_vec();
        for v in [7.0f32, 8.0, 9.0] {
            binary.extend_from_slice(&v.to_le_bytes());
        }
        binary.extend_from_slice(&[0, 0, 0, 0]);
        binary.extend_from_slice(&70000.0f32.to_le_bytes());
        let p = decode(&binary).unwrap().points[0];
        assert_eq!((p.x, p.y, p.z, p.intensity), (7.0, 8.0, 9.0, u16::MAX));
    }

    #[test]
    fn files_without_xyz_or_with_unknown_encodings_are_refused() {
        let no_z = b"FIELDS x y\nSIZE 4 4\nTYPE F F\nPOINTS 0\nDATA binary\n";
        assert!(matches!(decode(no_z), Err(PcdError::Fields { .. })));
        let compressed =
            b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 0\nDATA binary_compressed\n";
        assert_eq!(
            decode(compressed),
            Err(PcdError::Encoding("binary_compressed".into()))
        );
        let mismatched = b"FIELDS x y z\nSIZE 4 4\nTYPE F F F\nPOINTS 0\nDATA binary\n";
        assert!(matches!(decode(mismatched), Err(PcdError::Header { .. })));
        let short_ascii = b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 2\nDATA ascii\n1 2 3\n";
        assert!(matches!(
            decode(short_ascii),
            Err(PcdError::Truncated { .. })
        ));
        assert!(matches!(
            decode(b"VERSION 0.7\n"),
            Err(PcdError::Header { .. })
        ));
    }
}
