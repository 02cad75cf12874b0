//! XYZ and CSV text point clouds: one point per line, values split by spaces, tabs,
//! commas or semicolons, an optional header line naming the columns.
//!
//! Without a header the columns are `x y z [intensity]` (further columns are skipped);
//! with one (`x,y,z,intensity,...`, CloudCompare's `//X,Y,Z,...` too) columns are taken
//! by name like the PCD reader does. Lines starting with `#` are comments.

use std::io::Write;

use crate::fields::{is_finite, push_row, push_xyz, set, slot_of, Slot};
use crate::Point;

/// The header [`encode_csv`] writes.
pub const CSV_HEADER: &str = "x,y,z,intensity,time_ns,ring,return,label,cluster,sensor";

/// Why a text point cloud could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TextError {
    /// The header line names no `x`, `y` and `z`, or the first row has fewer than three
    /// values.
    #[error("text point cloud, line {line}: {reason}")]
    Header {
        /// 1-based line.
        line: usize,
        /// What was wrong.
        reason: String,
    },
    /// A row lacks a value or holds one that is not a number.
    #[error("text point cloud, line {line}: {reason}")]
    Row {
        /// 1-based line.
        line: usize,
        /// What was wrong.
        reason: String,
    },
}

/// What separates the values of a line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Separator {
    Comma,
    Semicolon,
    Blank,
}

impl Separator {
    /// The separator of a line: a comma or semicolon if it has one, else blanks.
    fn of(line: &str) -> Self {
        if line.contains(',') {
            Separator::Comma
        } else if line.contains(';') {
            Separator::Semicolon
        } else {
            Separator::Blank
        }
    }

    /// The `n`-th value of `line` (0-based), trimmed.
    fn nth(self, line: &str, n: usize) -> Option<&str> {
        match self {
            Separator::Comma => line.split(',').nth(n).map(str::trim),
            Separator::Semicolon => line.split(';').nth(n).map(str::trim),
            Separator::Blank => line.split_ascii_whitespace().nth(n),
        }
    }

    /// The values of `line`.
    fn count(self, line: &str) -> usize {
        match self {
            Separator::Comma => line.split(',').count(),
            Separator::Semicolon => line.split(';').count(),
            Separator::Blank => line.split_ascii_whitespace().count(),
        }
    }
}

/// Reads an XYZ or CSV point cloud into `out` (cleared first); points with NaN
/// coordinates are skipped.
pub(crate) fn decode_into(bytes: &[u8], out: &mut Vec<Point>) -> Result<(), TextError> {
    out.clear();
    // (slot, column) and the separator, once the first line is seen.
    let mut columns: Vec<(Slot, usize)> = Vec::new();
    let mut separator = None;
    for (i, line) in bytes.split(|&b| b == b'\n').enumerate() {
        let line_no = i + 1;
        let line = std::str::from_utf8(line).map_err(|_| TextError::Row {
            line: line_no,
            reason: "not UTF-8 text".into(),
        })?;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let sep = match separator {
            Some(sep) => sep,
            None => {
                let first = line.trim_start_matches('/');
                let sep = Separator::of(first);
                separator = Some(sep);
                let starts_with_number =
                    sep.nth(first, 0).is_some_and(|w| w.parse::<f64>().is_ok());
                if !starts_with_number {
                    for n in 0..sep.count(first) {
                        if let Some(slot) = sep.nth(first, n).and_then(slot_of) {
                            if !columns.iter().any(|(s, _)| *s == slot) {
                                columns.push((slot, n));
                            }
                        }
                    }
                    let has = |s: Slot| columns.iter().any(|(slot, _)| *slot == s);
                    if !(has(Slot::X) && has(Slot::Y) && has(Slot::Z)) {
                        return Err(TextError::Header {
                            line: line_no,
                            reason: format!(
                                "the header `{line}` names no x, y and z columns (and the line \
                                 does not start with a number)"
                            ),
                        });
                    }
                    continue;
                }
                let values = sep.count(line);
                if values < 3 {
                    return Err(TextError::Header {
                        line: line_no,
                        reason: format!("{values} values: a point needs x, y and z"),
                    });
                }
                columns = [Slot::X, Slot::Y, Slot::Z, Slot::Intensity]
                    .into_iter()
                    .take(values)
                    .enumerate()
                    .map(|(n, slot)| (slot, n))
                    .collect();
                sep
            }
        };
        let mut point = Point::default();
        for &(slot, n) in &columns {
            let Some(word) = sep.nth(line, n).filter(|w| !w.is_empty()) else {
                return Err(TextError::Row {
                    line: line_no,
                    reason: format!("value {} is missing", n + 1),
                });
            };
            let v = word.parse::<f64>().map_err(|_| TextError::Row {
                line: line_no,
                reason: format!("`{word}` is not a number"),
            })?;
            set(&mut point, slot, v);
        }
        if is_finite(&point) {
            out.push(point);
        }
    }
    Ok(())
}

/// Writes `x y z intensity` per line, no header (what Open3D's and CloudCompare's XYZ
/// readers take), into `out`, clearing it first.
pub(crate) fn encode_xyz(points: &[Point], out: &mut Vec<u8>) {
    out.clear();
    out.reserve(points.len() * 32);
    for p in points {
        push_xyz(out, p, b' ');
        // Writing to a Vec cannot fail.
        let _ = writeln!(out, " {}", p.intensity);
    }
}

/// Writes a [`CSV_HEADER`] line, then every field of each point, into `out`, clearing it
/// first.
pub(crate) fn encode_csv(points: &[Point], out: &mut Vec<u8>) {
    out.clear();
    out.reserve(64 + points.len() * 48);
    out.extend_from_slice(CSV_HEADER.as_bytes());
    out.push(b'\n');
    for p in points {
        push_row(out, p, b',');
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn decode(bytes: &[u8]) -> Result<Vec<Point>, TextError> {
        let mut out = Vec::new();
        decode_into(bytes, &mut out).map(|()| out)
    }

    #[test]
    fn files_without_a_header_are_x_y_z_intensity() {
        let points = decode(b"# a comment\n1 2 3\n\n4.5\t-5 6e-1 7 99\n").unwrap();
        assert_eq!(
            points,
            [Point::at(1.0, 2.0, 3.0), Point::at(4.5, -5.0, 0.6)]
        );
        let points = decode(b"1,2,3,40\r\n4,5,6,50\r\n").unwrap();
        assert_eq!(points[1].intensity, 50);
        assert_eq!((points[1].x, points[1].z), (4.0, 6.0));
    }

    #[test]
    fn headers_name_the_columns() {
        let cloudcompare = b"//X,Y,Z,Intensity\n1,2,3,4.4\n";
        let p = decode(cloudcompare).unwrap()[0];
        assert_eq!((p.x, p.y, p.z, p.intensity), (1.0, 2.0, 3.0, 4));
        let reordered = b"ring; z; y; x\n7; 3; 2; 1\n";
        let p = decode(reordered).unwrap()[0];
        assert_eq!((p.x, p.y, p.z, p.ring), (1.0, 2.0, 3.0, 7));
    }

    #[test]
    fn round_trips_keep_what_each_format_holds() {
        let points: Vec<Point> = (0..5u8)
            .map(|i| Point {
                intensity: u16::from(i) * 7,
                ring: i,
                time_offset_ns: u32::from(i) * 99_999,
                return_index: i % 2,
                label: i % 3,
                cluster: u16::from(i) * 3,
                ..Point::at(f32::from(i) / 7.0, -1e-3 * f32::from(i), 123.456)
            })
            .collect();
        let mut buf = Vec::new();
        encode_csv(&points, &mut buf);
        assert_eq!(decode(&buf).unwrap(), points);
        encode_xyz(&points, &mut buf);
        let xyzi: Vec<Point> = points
            .iter()
            .map(|p| Point {
                intensity: p.intensity,
                ..Point::at(p.x, p.y, p.z)
            })
            .collect();
        assert_eq!(decode(&buf).unwrap(), xyzi);
    }

    #[test]
    fn bad_rows_name_their_line() {
        assert_eq!(
            decode(b"1 2 3\n4 5\n"),
            Err(TextError::Row {
                line: 2,
                reason: "value 3 is missing".into()
            })
        );
        assert_eq!(
            decode(b"x,y,z\n1,2,3\n1,,3\n"),
            Err(TextError::Row {
                line: 3,
                reason: "value 2 is missing".into()
            })
        );
        assert!(matches!(
            decode(b"a b c\n1 2 3\n"),
            Err(TextError::Header { line: 1, .. })
        ));
        assert!(matches!(
            decode(b"1 2\n"),
            Err(TextError::Header { line: 1, .. })
        ));
        assert!(matches!(
            decode(b"1 2 3\n1 2 \xff\n"),
            Err(TextError::Row { line: 2, .. })
        ));
        assert_eq!(decode(b""), Ok(Vec::new()));
    }
}
