//! PLY (Stanford polygon format) point clouds: what a mapper writes its map as, frames in
//! binary little-endian or ascii, and a reader for vertex clouds (ascii, binary little-
//! or big-endian) from any tool.

use std::io::Write;

use crate::fields::{is_finite, push_f32, set, slot_of, Slot};
use crate::files::Capacity;
use crate::Point;

/// A vertex property lidarflow writes: its PLY type, name, and the point field.
#[derive(Debug, Clone, Copy)]
enum Prop {
    X,
    Y,
    Z,
    Intensity,
    TimeNs,
    Ring,
    Return,
    Label,
    Cluster,
    Sensor,
}

impl Prop {
    /// The `property TYPE NAME` line's type and name.
    fn declaration(self) -> (&'static str, &'static str) {
        match self {
            Prop::X => ("float", "x"),
            Prop::Y => ("float", "y"),
            Prop::Z => ("float", "z"),
            Prop::Intensity => ("ushort", "intensity"),
            Prop::TimeNs => ("uint", "time_ns"),
            Prop::Ring => ("uchar", "ring"),
            Prop::Return => ("uchar", "return"),
            Prop::Label => ("uchar", "label"),
            Prop::Cluster => ("ushort", "cluster"),
            Prop::Sensor => ("uchar", "sensor"),
        }
    }

    /// Appends the field of `p`, little endian or as ascii text.
    fn push(self, p: &Point, ascii: bool, out: &mut Vec<u8>) {
        if ascii {
            match self {
                Prop::X => push_f32(out, p.x),
                Prop::Y => push_f32(out, p.y),
                Prop::Z => push_f32(out, p.z),
                Prop::Intensity => push_int(out, p.intensity.into()),
                Prop::TimeNs => push_int(out, p.time_offset_ns.into()),
                Prop::Ring => push_int(out, p.ring.into()),
                Prop::Return => push_int(out, p.return_index.into()),
                Prop::Label => push_int(out, p.label.into()),
                Prop::Cluster => push_int(out, p.cluster.into()),
                Prop::Sensor => push_int(out, p.sensor.into()),
            }
            return;
        }
        match self {
            Prop::X => out.extend_from_slice(&p.x.to_le_bytes()),
            Prop::Y => out.extend_from_slice(&p.y.to_le_bytes()),
            Prop::Z => out.extend_from_slice(&p.z.to_le_bytes()),
            Prop::Intensity => out.extend_from_slice(&p.intensity.to_le_bytes()),
            Prop::TimeNs => out.extend_from_slice(&p.time_offset_ns.to_le_bytes()),
            Prop::Ring => out.push(p.ring),
            Prop::Return => out.push(p.return_index),
            Prop::Label => out.push(p.label),
            Prop::Cluster => out.extend_from_slice(&p.cluster.to_le_bytes()),
            Prop::Sensor => out.push(p.sensor),
        }
    }
}

/// Appends an integer as decimal text.
fn push_int(out: &mut Vec<u8>, v: u64) {
    // Writing to a Vec cannot fail.
    let _ = write!(out, "{v}");
}

/// What a map keeps per vertex (a map has no rings or firing times).
const MAP_PROPS: [Prop; 5] = [Prop::X, Prop::Y, Prop::Z, Prop::Intensity, Prop::Label];
/// What a frame keeps per vertex: every field of [`Point`].
const FRAME_PROPS: [Prop; 10] = [
    Prop::X,
    Prop::Y,
    Prop::Z,
    Prop::Intensity,
    Prop::TimeNs,
    Prop::Ring,
    Prop::Return,
    Prop::Label,
    Prop::Cluster,
    Prop::Sensor,
];

/// Bytes of one vertex record of a map ([`encode_binary`]).
pub const RECORD_BYTES: usize = 4 + 4 + 4 + 2 + 1;
/// Bytes of one vertex record of a binary frame ([`encode`]).
pub const FRAME_RECORD_BYTES: usize = 4 + 4 + 4 + 2 + 4 + 1 + 1 + 1 + 2 + 1;

/// How a PLY file's vertices are stored (its `format` line).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyEncoding {
    /// One text row per vertex.
    Ascii,
    /// Little-endian records.
    BinaryLittleEndian,
}

/// Why a PLY file could not be read.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum PlyError {
    /// Not a PLY file, or a header line lidarflow cannot read.
    #[error("PLY header is malformed at line {line}: {reason}")]
    Header {
        /// 1-based header line.
        line: usize,
        /// What was wrong.
        reason: String,
    },
    /// The vertex element lacks a numeric `x`, `y` or `z` property.
    #[error("PLY vertices have no x, y and z properties")]
    NoXyz,
    /// A `format` other than ascii, binary_little_endian and binary_big_endian.
    #[error(
        "PLY format `{0}` is not supported (ascii, binary_little_endian or binary_big_endian)"
    )]
    Format(String),
    /// The data ends before the declared vertices.
    #[error("PLY data is truncated: {vertices} vertices declared, {found} present")]
    Truncated {
        /// Vertices the header declares.
        vertices: usize,
        /// Complete vertices present.
        found: usize,
    },
    /// An ascii row lacks a value or holds one that is not a number.
    #[error("PLY ascii data at line {line}: {reason}")]
    Row {
        /// 1-based line of the file.
        line: usize,
        /// What was wrong.
        reason: String,
    },
}

/// Encodes `points` as a binary little-endian PLY map (x, y, z, intensity, label) into
/// `out`, clearing it first.
pub fn encode_binary(points: &[Point], out: &mut Vec<u8>) {
    write_ply(
        points,
        PlyEncoding::BinaryLittleEndian,
        &MAP_PROPS,
        "lidarflow map",
        out,
    );
}

/// Encodes a frame's `points` with every field (x y z intensity time_ns ring return
/// label cluster) into `out`, clearing it first.
pub fn encode(points: &[Point], encoding: PlyEncoding, out: &mut Vec<u8>) {
    write_ply(points, encoding, &FRAME_PROPS, "lidarflow frame", out);
}

/// The one PLY writer: a header declaring `props`, then one record per point.
fn write_ply(
    points: &[Point],
    encoding: PlyEncoding,
    props: &[Prop],
    comment: &str,
    out: &mut Vec<u8>,
) {
    out.clear();
    out.reserve(256 + points.len() * FRAME_RECORD_BYTES);
    let ascii = encoding == PlyEncoding::Ascii;
    let format = if ascii {
        "ascii"
    } else {
        "binary_little_endian"
    };
    let _ = write!(
        out,
        "ply\nformat {format} 1.0\ncomment {comment}\nelement vertex {}\n",
        points.len()
    );
    for prop in props {
        let (ty, name) = prop.declaration();
        let _ = writeln!(out, "property {ty} {name}");
    }
    out.extend_from_slice(b"end_header\n");
    for p in points {
        for (i, prop) in props.iter().enumerate() {
            if ascii && i > 0 {
                out.push(b' ');
            }
            prop.push(p, ascii, out);
        }
        if ascii {
            out.push(b'\n');
        }
    }
}

/// Bytes of a PLY scalar type, by its names in the format (`float`/`float32` ...).
fn type_bytes(name: &str) -> Option<usize> {
    Some(match name {
        "char" | "uchar" | "int8" | "uint8" => 1,
        "short" | "ushort" | "int16" | "uint16" => 2,
        "int" | "uint" | "float" | "int32" | "uint32" | "float32" => 4,
        "double" | "float64" => 8,
        _ => return None,
    })
}

/// A scalar of PLY type `name` at the start of `b` (at least its size long), as f64.
fn read_scalar(name: &str, b: &[u8], big_endian: bool) -> f64 {
    let bytes = |n: usize| {
        let mut a = [0u8; 8];
        a[..n].copy_from_slice(&b[..n]);
        if big_endian {
            a[..n].reverse();
        }
        a
    };
    let a2 = || {
        let a = bytes(2);
        [a[0], a[1]]
    };
    let a4 = || {
        let a = bytes(4);
        [a[0], a[1], a[2], a[3]]
    };
    match name {
        "char" | "int8" => f64::from(b[0] as i8),
        "uchar" | "uint8" => f64::from(b[0]),
        "short" | "int16" => f64::from(i16::from_le_bytes(a2())),
        "ushort" | "uint16" => f64::from(u16::from_le_bytes(a2())),
        "int" | "int32" => f64::from(i32::from_le_bytes(a4())),
        "uint" | "uint32" => f64::from(u32::from_le_bytes(a4())),
        "float" | "float32" => f64::from(f32::from_le_bytes(a4())),
        _ => f64::from_le_bytes(bytes(8)),
    }
}

/// How the data after `end_header` is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Data {
    Ascii,
    Little,
    Big,
}

/// What a PLY header says about the vertices.
struct Header {
    data: Data,
    vertices: usize,
    /// (name, type) of each vertex property, in record order.
    props: Vec<(String, String)>,
    data_at: usize,
    lines: usize,
}

fn parse_header(bytes: &[u8]) -> Result<Header, PlyError> {
    let mut offset = 0;
    let mut line_no = 0;
    let mut data = Data::Little;
    let mut vertices = None;
    let mut in_vertex = false;
    let mut props: Vec<(String, String)> = Vec::new();
    loop {
        line_no += 1;
        let rest = &bytes[offset..];
        let Some(end) = rest.iter().position(|&b| b == b'\n') else {
            return Err(PlyError::Header {
                line: line_no,
                reason: "the header ends before `end_header`".into(),
            });
        };
        let line = String::from_utf8_lossy(&rest[..end]).trim().to_string();
        offset += end + 1;
        let words: Vec<&str> = line.split_whitespace().collect();
        let bad = |reason: String| PlyError::Header {
            line: line_no,
            reason,
        };
        match words.as_slice() {
            ["ply"] if line_no == 1 => {}
            _ if line_no == 1 => return Err(bad("not a PLY file (no `ply` line)".into())),
            ["format", "ascii", ..] => data = Data::Ascii,
            ["format", "binary_little_endian", ..] => data = Data::Little,
            ["format", "binary_big_endian", ..] => data = Data::Big,
            ["format", other, ..] => return Err(PlyError::Format((*other).to_string())),
            ["comment", ..] | ["obj_info", ..] => {}
            ["element", "vertex", n] => {
                let n = n
                    .parse::<usize>()
                    .map_err(|_| bad(format!("vertex count `{n}` is not a number")))?;
                if vertices.is_some() {
                    return Err(bad("a second vertex element".into()));
                }
                vertices = Some(n);
                in_vertex = true;
            }
            ["element", ..] => {
                if vertices.is_none() {
                    return Err(bad("elements before the vertices are not supported".into()));
                }
                in_vertex = false;
            }
            ["property", "list", ..] if in_vertex => {
                return Err(bad("list properties on vertices are not supported".into()));
            }
            ["property", ty, name] if in_vertex => {
                if type_bytes(ty).is_none() {
                    return Err(bad(format!(
                        "property `{name}` has unknown type `{ty}` (char, uchar, short, ushort, \
                         int, uint, float, double or their int8..float64 names)"
                    )));
                }
                props.push(((*name).to_string(), (*ty).to_string()));
            }
            ["property", ..] => {}
            ["end_header"] => break,
            _ => return Err(bad(format!("cannot read `{line}`"))),
        }
    }
    Ok(Header {
        data,
        vertices: vertices.unwrap_or(0),
        props,
        data_at: offset,
        lines: line_no,
    })
}

/// The number of vertices a PLY header declares (reads only the header).
pub fn header_points(bytes: &[u8]) -> Result<usize, PlyError> {
    parse_header(bytes).map(|h| h.vertices)
}

/// What the header of a PLY file of `file_bytes` bytes claims, and how many vertices
/// its data can hold (binary records or ascii rows; the vertices come first).
pub(crate) fn header_capacity(bytes: &[u8], file_bytes: u64) -> Result<Capacity, PlyError> {
    let header = parse_header(bytes)?;
    let claimed = header.vertices as u64;
    let body_bytes = file_bytes.saturating_sub(header.data_at as u64);
    if header.data == Data::Ascii {
        return Ok(Capacity::ascii(claimed, body_bytes));
    }
    let record_bytes: u64 = header
        .props
        .iter()
        .map(|(_, ty)| type_bytes(ty).unwrap_or(0) as u64)
        .sum();
    Ok(Capacity::records(claimed, body_bytes, record_bytes))
}

/// Reads the vertices of a PLY file as points: x, y, z, and the fields lidarflow knows
/// by name (`intensity`, `time_ns`, `ring`, `return`, `label`, `cluster`, ...); other
/// properties and elements after the vertices are skipped, and so are vertices with
/// NaN coordinates.
pub fn decode(bytes: &[u8]) -> Result<Vec<Point>, PlyError> {
    let mut out = Vec::new();
    decode_into(bytes, &mut out)?;
    Ok(out)
}

/// [`decode`] into `out` (cleared first).
pub(crate) fn decode_into(bytes: &[u8], out: &mut Vec<Point>) -> Result<(), PlyError> {
    out.clear();
    let Header {
        data,
        vertices,
        props,
        data_at,
        lines,
    } = parse_header(bytes)?;
    // (slot, property index)
    let mut slots: Vec<(Slot, usize)> = Vec::new();
    for (i, (name, _)) in props.iter().enumerate() {
        if let Some(slot) = slot_of(name) {
            if !slots.iter().any(|(s, _)| *s == slot) {
                slots.push((slot, i));
            }
        }
    }
    let has = |s: Slot| slots.iter().any(|(slot, _)| *slot == s);
    if !(has(Slot::X) && has(Slot::Y) && has(Slot::Z)) {
        return Err(PlyError::NoXyz);
    }
    let body = &bytes[data_at..];
    if data == Data::Ascii {
        let mut rows = body
            .split(|&b| b == b'\n')
            .enumerate()
            .map(|(i, row)| (lines + 1 + i, row))
            .filter(|(_, row)| !row.trim_ascii().is_empty());
        out.reserve(vertices.min(Capacity::ascii(0, body.len() as u64).possible as usize));
        for found in 0..vertices {
            let Some((line, row)) = rows.next() else {
                return Err(PlyError::Truncated { vertices, found });
            };
            let row = std::str::from_utf8(row).map_err(|_| PlyError::Row {
                line,
                reason: "not text".into(),
            })?;
            let mut point = Point::default();
            for &(slot, i) in &slots {
                let Some(word) = row.split_ascii_whitespace().nth(i) else {
                    return Err(PlyError::Row {
                        line,
                        reason: format!("{} values expected, value {} missing", props.len(), i + 1),
                    });
                };
                let v = word.parse::<f64>().map_err(|_| PlyError::Row {
                    line,
                    reason: format!("`{word}` is not a number"),
                })?;
                set(&mut point, slot, v);
            }
            if is_finite(&point) {
                out.push(point);
            }
        }
        return Ok(());
    }
    let mut offsets = Vec::with_capacity(props.len());
    let mut record = 0;
    for (_, ty) in &props {
        offsets.push(record);
        record += type_bytes(ty).unwrap_or(0);
    }
    let found = body.len() / record.max(1);
    if found < vertices {
        return Err(PlyError::Truncated { vertices, found });
    }
    out.reserve(vertices);
    for r in body.chunks_exact(record.max(1)).take(vertices) {
        let mut point = Point::default();
        for &(slot, i) in &slots {
            set(
                &mut point,
                slot,
                read_scalar(&props[i].1, &r[offsets[i]..], data == Data::Big),
            );
        }
        if is_finite(&point) {
            out.push(point);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn frame_points() -> Vec<Point> {
        (0..6u8)
            .map(|i| Point {
                intensity: u16::from(i) * 1000,
                time_offset_ns: u32::from(i) * 1_234_567,
                ring: i * 3,
                return_index: i % 2,
                label: i % 4,
                cluster: u16::from(i) * 11,
                ..Point::at(
                    f32::from(i) * 0.3,
                    -1.25 / f32::from(i + 1),
                    3.0 + f32::from(i),
                )
            })
            .collect()
    }

    #[test]
    fn map_round_trip_keeps_xyz_intensity_and_label() {
        let points: Vec<Point> = frame_points()
            .into_iter()
            .map(|p| Point {
                time_offset_ns: 0,
                ring: 0,
                return_index: 0,
                cluster: 0,
                ..p
            })
            .collect();
        let mut buf = Vec::new();
        encode_binary(&points, &mut buf);
        assert_eq!(decode(&buf).unwrap(), points);
        assert_eq!(header_points(&buf), Ok(6));
    }

    #[test]
    fn frames_round_trip_every_field_in_both_encodings() {
        let points = frame_points();
        for encoding in [PlyEncoding::Ascii, PlyEncoding::BinaryLittleEndian] {
            let mut buf = Vec::new();
            encode(&points, encoding, &mut buf);
            assert_eq!(decode(&buf).unwrap(), points, "{encoding:?}");
        }
    }

    #[test]
    fn other_tools_files_are_read() {
        let ascii = b"ply\nformat ascii 1.0\nelement vertex 2\nproperty double x\n\
property double y\nproperty double z\nproperty uchar red\nelement face 0\n\
property list uchar int vertex_indices\nend_header\n1 2 3 255\n-4 5.5 6 0\n";
        let points = decode(ascii).unwrap();
        assert_eq!(points.len(), 2);
        assert_eq!((points[1].x, points[1].y, points[1].z), (-4.0, 5.5, 6.0));
        let mut binary =
            b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty uchar flag\n\
property float x\nproperty float y\nproperty float z\nend_header\n"
                .to_vec();
        binary.push(9);
        for v in [1.0f32, 2.0, 3.0] {
            binary.extend_from_slice(&v.to_le_bytes());
        }
        let p = decode(&binary).unwrap()[0];
        assert_eq!((p.x, p.y, p.z), (1.0, 2.0, 3.0));
    }

    /// Big-endian, written byte by byte from the PLY spec: doubles, a CloudCompare
    /// intensity name, a short ring.
    #[test]
    fn big_endian_files_are_read() {
        let mut file = b"ply\nformat binary_big_endian 1.0\ncomment by hand\nelement vertex 2\n\
property double x\nproperty double y\nproperty double z\nproperty float scalar_Intensity\n\
property short ring\nend_header\n"
            .to_vec();
        for (x, y, z, i, ring) in [
            (1.5f64, -2.0f64, 0.25f64, 17.0f32, 5i16),
            (3.0, 4.0, 5.0, 0.0, 15),
        ] {
            file.extend(x.to_be_bytes());
            file.extend(y.to_be_bytes());
            file.extend(z.to_be_bytes());
            file.extend(i.to_be_bytes());
            file.extend(ring.to_be_bytes());
        }
        let points = decode(&file).unwrap();
        let got: Vec<_> = points
            .iter()
            .map(|p| (p.x, p.y, p.z, p.intensity, p.ring))
            .collect();
        assert_eq!(got, [(1.5, -2.0, 0.25, 17, 5), (3.0, 4.0, 5.0, 0, 15)]);
    }

    #[test]
    fn bad_files_say_what_is_wrong() {
        assert!(matches!(
            decode(b"PCD\n"),
            Err(PlyError::Header { line: 1, .. })
        ));
        assert_eq!(
            decode(b"ply\nformat binary_middle_endian 1.0\nend_header\n"),
            Err(PlyError::Format("binary_middle_endian".into()))
        );
        assert_eq!(
            decode(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n"),
            Err(PlyError::NoXyz)
        );
        assert!(matches!(
            decode(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nend_header\n"),
            Err(PlyError::Header { line: 4, .. })
        ));
        assert_eq!(
            decode(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 x\n"),
            Err(PlyError::Row { line: 8, reason: "`x` is not a number".into() })
        );
        let mut buf = Vec::new();
        encode_binary(&[Point::at(1.0, 2.0, 3.0); 3], &mut buf);
        buf.truncate(buf.len() - 1);
        assert_eq!(
            decode(&buf),
            Err(PlyError::Truncated {
                vertices: 3,
                found: 2
            })
        );
    }

    #[test]
    fn every_cut_of_a_file_is_an_error_and_flipped_bytes_never_panic() {
        let points = frame_points();
        for encoding in [PlyEncoding::Ascii, PlyEncoding::BinaryLittleEndian] {
            let mut buf = Vec::new();
            encode(&points, encoding, &mut buf);
            // Up to the last value: a text row cut inside its last number still reads.
            for cut in 0..buf.len() - 3 {
                assert!(decode(&buf[..cut]).is_err(), "{encoding:?} cut at {cut}");
            }
            for at in 0..buf.len() {
                let mut bad = buf.clone();
                bad[at] ^= 0x5a;
                let _ = decode(&bad);
            }
        }
    }
}
