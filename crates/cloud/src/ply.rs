//! PLY (Stanford polygon format) point clouds: what a mapper writes its map as, and a
//! reader for vertex clouds (binary little-endian or ascii) from any tool.

use crate::Point;

/// The header [`encode_binary`] writes before `POINTS` vertex records.
const HEADER_HEAD: &str = "ply\nformat binary_little_endian 1.0\ncomment lidarflow map\n";
/// Vertex properties lidarflow writes, after `element vertex N`.
const PROPERTIES: &str = "property float x\nproperty float y\nproperty float z\n\
property ushort intensity\nproperty uchar label\nend_header\n";
/// Bytes of one vertex record lidarflow writes.
pub const RECORD_BYTES: usize = 4 + 4 + 4 + 2 + 1;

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
    /// Big-endian data.
    #[error("PLY format `{0}` is not supported (binary_little_endian or ascii)")]
    Format(String),
    /// The data ends before the declared vertices.
    #[error("PLY data is truncated: {vertices} vertices declared, {found} present")]
    Truncated {
        /// Vertices the header declares.
        vertices: usize,
        /// Complete vertices present.
        found: usize,
    },
}

/// Encodes `points` as a binary little-endian PLY vertex cloud (x, y, z, intensity,
/// label) into `out`, clearing it first.
pub fn encode_binary(points: &[Point], out: &mut Vec<u8>) {
    out.clear();
    out.reserve(160 + points.len() * RECORD_BYTES);
    out.extend_from_slice(HEADER_HEAD.as_bytes());
    out.extend_from_slice(format!("element vertex {}\n", points.len()).as_bytes());
    out.extend_from_slice(PROPERTIES.as_bytes());
    for p in points {
        out.extend_from_slice(&p.x.to_le_bytes());
        out.extend_from_slice(&p.y.to_le_bytes());
        out.extend_from_slice(&p.z.to_le_bytes());
        out.extend_from_slice(&p.intensity.to_le_bytes());
        out.push(p.label);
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

/// A little-endian scalar of PLY type `name` at the start of `b`, as f64.
fn read_scalar(name: &str, b: &[u8]) -> f64 {
    let a4 = |b: &[u8]| [b[0], b[1], b[2], b[3]];
    match name {
        "char" | "int8" => f64::from(b[0] as i8),
        "uchar" | "uint8" => f64::from(b[0]),
        "short" | "int16" => f64::from(i16::from_le_bytes([b[0], b[1]])),
        "ushort" | "uint16" => f64::from(u16::from_le_bytes([b[0], b[1]])),
        "int" | "int32" => f64::from(i32::from_le_bytes(a4(b))),
        "uint" | "uint32" => f64::from(u32::from_le_bytes(a4(b))),
        "float" | "float32" => f64::from(f32::from_le_bytes(a4(b))),
        _ => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
    }
}

/// Reads the vertices of a PLY file as points: x, y, z, and `intensity` and `label`
/// when present (other properties and elements after the vertices are skipped).
pub fn decode(bytes: &[u8]) -> Result<Vec<Point>, PlyError> {
    let mut offset = 0;
    let mut line_no = 0;
    let mut ascii = false;
    let mut vertices = None;
    let mut in_vertex = false;
    // (name, type) of each vertex property, in record order.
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
            ["format", "ascii", ..] => ascii = true,
            ["format", "binary_little_endian", ..] => ascii = false,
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
                    return Err(bad(format!("unknown property type `{ty}`")));
                }
                props.push(((*name).to_string(), (*ty).to_string()));
            }
            ["property", ..] => {}
            ["end_header"] => break,
            _ => return Err(bad(format!("cannot read `{line}`"))),
        }
    }
    let vertices = vertices.unwrap_or(0);
    let find = |n: &str| props.iter().position(|(name, _)| name == n);
    let (Some(ix), Some(iy), Some(iz)) = (find("x"), find("y"), find("z")) else {
        return Err(PlyError::NoXyz);
    };
    let (ii, il) = (find("intensity"), find("label"));
    let make = |v: &dyn Fn(usize) -> f64| {
        let sat = |x: f64, max: f64| {
            if x.is_finite() {
                x.clamp(0.0, max)
            } else {
                0.0
            }
        };
        Point {
            intensity: ii.map_or(0, |i| sat(v(i), 65535.0) as u16),
            label: il.map_or(0, |i| sat(v(i), 255.0) as u8),
            ..Point::at(v(ix) as f32, v(iy) as f32, v(iz) as f32)
        }
    };
    let data = &bytes[offset..];
    let mut out = Vec::with_capacity(vertices.min(data.len()));
    if ascii {
        let text = String::from_utf8_lossy(data);
        let mut rows = text.lines().filter(|l| !l.trim().is_empty());
        for found in 0..vertices {
            let Some(row) = rows.next() else {
                return Err(PlyError::Truncated { vertices, found });
            };
            let values: Vec<f64> = row
                .split_whitespace()
                .map(|w| w.parse().unwrap_or(f64::NAN))
                .collect();
            out.push(make(&|i| values.get(i).copied().unwrap_or(f64::NAN)));
        }
    } else {
        let mut offsets = Vec::with_capacity(props.len());
        let mut record = 0;
        for (_, ty) in &props {
            offsets.push(record);
            record += type_bytes(ty).unwrap_or(0);
        }
        let found = data.len() / record.max(1);
        if found < vertices {
            return Err(PlyError::Truncated { vertices, found });
        }
        for r in data.chunks_exact(record.max(1)).take(vertices) {
            out.push(make(&|i| read_scalar(&props[i].1, &r[offsets[i]..])));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn binary_round_trip_keeps_xyz_intensity_and_label() {
        let points: Vec<Point> = (0..4u8)
            .map(|i| Point {
                intensity: u16::from(i) * 1000,
                label: i % 4,
                ..Point::at(f32::from(i) * 0.5, -1.25, 3.0 + f32::from(i))
            })
            .collect();
        let mut buf = Vec::new();
        encode_binary(&points, &mut buf);
        assert_eq!(decode(&buf).unwrap(), points);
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

    #[test]
    fn bad_files_say_what_is_wrong() {
        assert!(matches!(
            decode(b"PCD\n"),
            Err(PlyError::Header { line: 1, .. })
        ));
        assert_eq!(
            decode(b"ply\nformat binary_big_endian 1.0\nend_header\n"),
            Err(PlyError::Format("binary_big_endian".into()))
        );
        assert_eq!(
            decode(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n"),
            Err(PlyError::NoXyz)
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
}
