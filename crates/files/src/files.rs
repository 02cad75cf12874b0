//! One API over every point cloud file format: [`Format`], [`read_points`],
//! [`write_points`], and the buffer-reusing [`Decoder`] and [`Encoder`] that nodes use.

use std::fmt;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::str::FromStr;

use crate::pcd::{PcdEncoding, PcdError};
use crate::ply::{PlyEncoding, PlyError};
use crate::{kitti, las_io, pcd, ply, text, FrameHeader, Point};

pub use crate::kitti::KittiError;
pub use crate::text::TextError;

/// A point cloud file format (and, for writing, its encoding).
///
/// | format | extension | keeps |
/// | --- | --- | --- |
/// | `pcd`, `pcd-ascii`, `pcd-compressed` | `.pcd` | every field |
/// | `ply`, `ply-ascii` | `.ply` | every field |
/// | `csv` | `.csv` | every field (header line `x,y,z,intensity,...`) |
/// | `xyz` | `.xyz`, `.txt` | x y z intensity |
/// | `las`, `laz` | `.las`, `.laz` | every field (see the LAS mapping in the README) |
/// | `kitti` | `.bin` | x y z, intensity 0..255 as reflectance 0..1 |
///
/// Reading a PCD or PLY file takes whichever encoding its header says; the variant only
/// chooses how a file is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Format {
    /// PCD, binary records (what `record` writes by default).
    Pcd,
    /// PCD, one text row per point.
    PcdAscii,
    /// PCD, PCL's LZF-compressed `binary_compressed`.
    PcdCompressed,
    /// PLY, binary little-endian.
    Ply,
    /// PLY, ascii.
    PlyAscii,
    /// Text, `x y z intensity` per line, no header.
    Xyz,
    /// Text, comma-separated, with a header line naming every field.
    Csv,
    /// ASPRS LAS 1.4.
    Las,
    /// LAS compressed with LASzip.
    Laz,
    /// KITTI Velodyne `.bin`: f32 x y z reflectance.
    Kitti,
}

impl Format {
    /// Every format, in the order the docs list them.
    pub const ALL: [Format; 10] = [
        Format::Pcd,
        Format::PcdAscii,
        Format::PcdCompressed,
        Format::Ply,
        Format::PlyAscii,
        Format::Xyz,
        Format::Csv,
        Format::Las,
        Format::Laz,
        Format::Kitti,
    ];

    /// The format's name in graph files and on the command line (`pcd-compressed`).
    pub fn name(self) -> &'static str {
        match self {
            Format::Pcd => "pcd",
            Format::PcdAscii => "pcd-ascii",
            Format::PcdCompressed => "pcd-compressed",
            Format::Ply => "ply",
            Format::PlyAscii => "ply-ascii",
            Format::Xyz => "xyz",
            Format::Csv => "csv",
            Format::Las => "las",
            Format::Laz => "laz",
            Format::Kitti => "kitti",
        }
    }

    /// The names of every format, for messages and suggestions.
    pub fn names() -> [&'static str; 10] {
        Format::ALL.map(Format::name)
    }

    /// The format called `name` (see [`Format::name`]).
    pub fn from_name(name: &str) -> Option<Format> {
        Format::ALL.into_iter().find(|f| f.name() == name)
    }

    /// The file extension written files get (without the dot).
    pub fn extension(self) -> &'static str {
        match self {
            Format::Pcd | Format::PcdAscii | Format::PcdCompressed => "pcd",
            Format::Ply | Format::PlyAscii => "ply",
            Format::Xyz => "xyz",
            Format::Csv => "csv",
            Format::Las => "las",
            Format::Laz => "laz",
            Format::Kitti => "bin",
        }
    }

    /// The format a file extension (without the dot, any case) stands for: `pcd`, `ply`,
    /// `xyz`, `txt`, `csv`, `las`, `laz`, `bin` (KITTI).
    pub fn from_extension(extension: &str) -> Option<Format> {
        let e = extension.to_ascii_lowercase();
        Some(match e.as_str() {
            "pcd" => Format::Pcd,
            "ply" => Format::Ply,
            "xyz" | "txt" => Format::Xyz,
            "csv" => Format::Csv,
            "las" => Format::Las,
            "laz" => Format::Laz,
            "bin" => Format::Kitti,
            _ => return None,
        })
    }

    /// The format of `path` by its extension.
    pub fn from_path(path: &Path) -> Option<Format> {
        path.extension()
            .and_then(|e| e.to_str())
            .and_then(Format::from_extension)
    }

    /// Reads only the header when the format has one that counts the points (PCD, PLY,
    /// LAS, KITTI's length); text is read whole.
    fn counts_from_header(self) -> bool {
        !matches!(self, Format::Xyz | Format::Csv)
    }
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Format {
    type Err = FileError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Format::from_name(s).ok_or_else(|| FileError::UnknownFormat(s.to_string()))
    }
}

/// Why a point cloud file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The file could not be opened, read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// Reading from or writing to a stream failed.
    #[error(transparent)]
    Stream(#[from] std::io::Error),
    /// No format was given and the extension names none.
    #[error(
        "{}: cannot tell the point cloud format from the extension (known: .pcd .ply .xyz .txt .csv .las .laz .bin); name the format",
        path.display()
    )]
    UnknownExtension {
        /// The file.
        path: PathBuf,
    },
    /// A format name that is not one of [`Format::names`].
    #[error("unknown point cloud format `{0}` (known: pcd, pcd-ascii, pcd-compressed, ply, ply-ascii, xyz, csv, las, laz, kitti)")]
    UnknownFormat(String),
    /// A malformed PCD file.
    #[error(transparent)]
    Pcd(#[from] PcdError),
    /// A malformed PLY file.
    #[error(transparent)]
    Ply(#[from] PlyError),
    /// A malformed XYZ or CSV file.
    #[error(transparent)]
    Text(#[from] TextError),
    /// A malformed KITTI scan.
    #[error(transparent)]
    Kitti(#[from] KittiError),
    /// A malformed LAS/LAZ file, or one the `las` crate could not write.
    #[error("LAS/LAZ: {0}")]
    Las(#[from] las::Error),
    /// A LAS file whose point records end before the header's point count.
    #[error(
        "LAS data is truncated: the header declares {points} points of {record_bytes} bytes \
         from byte {data_at}, but the file ends at byte {file_bytes}, inside point {present} \
         (0-based)"
    )]
    LasTruncated {
        /// Points the header declares.
        points: u64,
        /// Bytes of one point record.
        record_bytes: u64,
        /// Byte offset of the first point record.
        data_at: u64,
        /// Bytes in the file.
        file_bytes: u64,
        /// Complete point records present.
        present: u64,
    },
    /// A header that claims more points than the file's size can hold.
    #[error(
        "{}: the header claims {claimed} points, but its {body_bytes} bytes of point data hold \
         at most {possible} ({rule}); the header is wrong or the file is truncated",
        path.display()
    )]
    TooManyPoints {
        /// The file.
        path: PathBuf,
        /// Points the header claims.
        claimed: u64,
        /// Points the file's size can hold at most.
        possible: u64,
        /// Bytes after the header.
        body_bytes: u64,
        /// The bound applied, e.g. "13 bytes per point".
        rule: String,
    },
}

/// Points per byte of point data a LAZ file is taken to hold at most, to bound its
/// header's count: LASzip stores 1 000 000 identical points (its best case) in about
/// 7 100 bytes (~140 per byte), so 1024 leaves a 7x margin for any real file.
pub(crate) const LAZ_MAX_POINTS_PER_BYTE: u64 = 1024;

/// Bytes an ascii PCD or PLY row takes at least: x, y and z of one character each,
/// with their separators (`0 0 0\n`).
pub(crate) const MIN_ASCII_ROW_BYTES: u64 = 6;

/// What a header claims against what the file's size allows (see [`count_points`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Capacity {
    /// Points the header claims.
    pub(crate) claimed: u64,
    /// Points the body can hold at most.
    pub(crate) possible: u64,
    /// Bytes after the header.
    pub(crate) body_bytes: u64,
    /// The bound applied, for messages.
    pub(crate) rule: String,
}

impl Capacity {
    /// The capacity of `body_bytes` of fixed records of `record_bytes` each.
    pub(crate) fn records(claimed: u64, body_bytes: u64, record_bytes: u64) -> Capacity {
        let record_bytes = record_bytes.max(1);
        Capacity {
            claimed,
            possible: body_bytes / record_bytes,
            body_bytes,
            rule: format!("{record_bytes} bytes per point"),
        }
    }

    /// The capacity of `body_bytes` of ascii rows.
    pub(crate) fn ascii(claimed: u64, body_bytes: u64) -> Capacity {
        Capacity {
            claimed,
            // The last row may lack its newline.
            possible: (body_bytes + 1) / MIN_ASCII_ROW_BYTES,
            body_bytes,
            rule: format!("an ascii row takes at least {MIN_ASCII_ROW_BYTES} bytes"),
        }
    }
}

/// Decodes point cloud files, keeping its scratch buffer (decompressed PCD data) from
/// one file to the next.
#[derive(Debug, Default)]
pub struct Decoder {
    scratch: Vec<u8>,
    bytes: Vec<u8>,
}

impl Decoder {
    /// Decodes `bytes` of format `format` into `out` (cleared first).
    pub fn decode(
        &mut self,
        bytes: &[u8],
        format: Format,
        out: &mut Vec<Point>,
    ) -> Result<(), FileError> {
        match format {
            Format::Pcd | Format::PcdAscii | Format::PcdCompressed => {
                pcd::decode_into(bytes, out, &mut self.scratch)?;
            }
            Format::Ply | Format::PlyAscii => ply::decode_into(bytes, out)?,
            Format::Xyz | Format::Csv => text::decode_into(bytes, out)?,
            Format::Las | Format::Laz => las_io::decode_into(bytes, out)?,
            Format::Kitti => kitti::decode_into(bytes, out)?,
        }
        Ok(())
    }

    /// Reads the file at `path` into `out` (cleared first), reusing the decoder's file
    /// buffer; `format` `None` means by extension.
    pub fn read_file(
        &mut self,
        path: &Path,
        format: Option<Format>,
        out: &mut Vec<Point>,
    ) -> Result<(), FileError> {
        let format = format_of(path, format)?;
        let mut bytes = std::mem::take(&mut self.bytes);
        bytes.clear();
        let read = std::fs::File::open(path).and_then(|mut f| f.read_to_end(&mut bytes));
        let result = match read {
            Ok(_) => self.decode(&bytes, format, out),
            Err(source) => Err(FileError::Io {
                path: path.to_path_buf(),
                source,
            }),
        };
        self.bytes = bytes;
        result
    }
}

/// Encodes point cloud files, keeping the buffers of PCD compression from one frame to
/// the next (so a recorder allocates nothing per frame, LAS/LAZ aside).
#[derive(Debug, Default)]
pub struct Encoder {
    soa: Vec<u8>,
    table: Vec<u32>,
}

impl Encoder {
    /// Encodes a frame as a file of format `format` into `out` (replacing its content).
    /// The frame's sequence number and sensor times go in a comment where the format has
    /// one (PCD).
    pub fn encode(
        &mut self,
        format: Format,
        header: &FrameHeader,
        points: &[Point],
        out: &mut Vec<u8>,
    ) -> Result<(), FileError> {
        let pcd = |encoding, out: &mut Vec<u8>, soa: &mut Vec<u8>, table: &mut Vec<u32>| {
            pcd::encode_with(header, points, encoding, out, soa, table);
        };
        match format {
            Format::Pcd => pcd(PcdEncoding::Binary, out, &mut self.soa, &mut self.table),
            Format::PcdAscii => pcd(PcdEncoding::Ascii, out, &mut self.soa, &mut self.table),
            Format::PcdCompressed => pcd(
                PcdEncoding::BinaryCompressed,
                out,
                &mut self.soa,
                &mut self.table,
            ),
            Format::Ply => ply::encode(points, PlyEncoding::BinaryLittleEndian, out),
            Format::PlyAscii => ply::encode(points, PlyEncoding::Ascii, out),
            Format::Xyz => text::encode_xyz(points, out),
            Format::Csv => text::encode_csv(points, out),
            Format::Las => las_io::encode(points, false, out)?,
            Format::Laz => las_io::encode(points, true, out)?,
            Format::Kitti => kitti::encode(points, out),
        }
        Ok(())
    }
}

/// `format`, or the one `path`'s extension names.
fn format_of(path: &Path, format: Option<Format>) -> Result<Format, FileError> {
    format
        .or_else(|| Format::from_path(path))
        .ok_or_else(|| FileError::UnknownExtension {
            path: path.to_path_buf(),
        })
}

/// Reads every point of a file of format `format` from `reader`.
pub fn read_points(mut reader: impl Read, format: Format) -> Result<Vec<Point>, FileError> {
    let mut bytes = Vec::new();
    reader.read_to_end(&mut bytes)?;
    let mut points = Vec::new();
    Decoder::default().decode(&bytes, format, &mut points)?;
    Ok(points)
}

/// Writes `points` as a file of format `format` to `writer`.
pub fn write_points(
    mut writer: impl Write,
    format: Format,
    points: &[Point],
) -> Result<(), FileError> {
    let mut bytes = Vec::new();
    Encoder::default().encode(format, &FrameHeader::default(), points, &mut bytes)?;
    writer.write_all(&bytes)?;
    writer.flush()?;
    Ok(())
}

/// Reads the file at `path`; `format` `None` means by extension.
pub fn read_file(path: &Path, format: Option<Format>) -> Result<Vec<Point>, FileError> {
    let mut points = Vec::new();
    Decoder::default().read_file(path, format, &mut points)?;
    Ok(points)
}

/// Writes `points` to the file at `path`; `format` `None` means by extension.
pub fn write_file(path: &Path, format: Option<Format>, points: &[Point]) -> Result<(), FileError> {
    let format = format_of(path, format)?;
    let io = |source| FileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::create(path).map_err(io)?;
    match write_points(std::io::BufWriter::new(file), format, points) {
        Err(FileError::Stream(source)) => Err(io(source)),
        other => other,
    }
}

/// Bytes read from the start of a file for its header: PCD, PLY and LAS headers are far
/// shorter (LAS 1.4's is 375 bytes); a longer PCD/PLY header makes the whole file read.
const HEADER_PREFIX_BYTES: u64 = 64 * 1024;

/// How many points the file at `path` holds at most, from its header where the format
/// has one (PCD, PLY, LAS/LAZ, KITTI's length); text files are read whole. Used to size
/// a topic before any file is played.
pub fn count_points(path: &Path, format: Option<Format>) -> Result<usize, FileError> {
    let format = format_of(path, format)?;
    let io = |source| FileError::Io {
        path: path.to_path_buf(),
        source,
    };
    if format == Format::Kitti {
        let bytes = std::fs::metadata(path).map_err(io)?.len();
        let bytes = usize::try_from(bytes).unwrap_or(usize::MAX);
        let extra = bytes % kitti::RECORD_BYTES;
        if extra != 0 {
            return Err(KittiError::Truncated { bytes, extra }.into());
        }
        return Ok(bytes / kitti::RECORD_BYTES);
    }
    if !format.counts_from_header() {
        return read_file(path, Some(format)).map(|points| points.len());
    }
    let mut prefix = Vec::new();
    let file = std::fs::File::open(path).map_err(io)?;
    let file_bytes = file.metadata().map_err(io)?.len();
    file.take(HEADER_PREFIX_BYTES)
        .read_to_end(&mut prefix)
        .map_err(io)?;
    let count = |bytes: &[u8]| -> Result<Capacity, FileError> {
        Ok(match format {
            Format::Pcd | Format::PcdAscii | Format::PcdCompressed => {
                pcd::header_capacity(bytes, file_bytes)?
            }
            Format::Ply | Format::PlyAscii => ply::header_capacity(bytes, file_bytes)?,
            _ => las_io::header_capacity(bytes, file_bytes)?,
        })
    };
    let capacity = match count(&prefix) {
        Err(_) if prefix.len() as u64 == HEADER_PREFIX_BYTES => {
            let whole = std::fs::read(path).map_err(io)?;
            count(&whole)?
        }
        result => result?,
    };
    if capacity.claimed > capacity.possible {
        return Err(FileError::TooManyPoints {
            path: path.to_path_buf(),
            claimed: capacity.claimed,
            possible: capacity.possible,
            body_bytes: capacity.body_bytes,
            rule: capacity.rule,
        });
    }
    // The claim is at most the file's size (or 1024x a LAZ file's), so it fits a usize.
    Ok(usize::try_from(capacity.claimed).unwrap_or(usize::MAX))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// Points with every field set, in ranges every format can hold exactly except
    /// where noted in [`expected`].
    fn points() -> Vec<Point> {
        (0..300u32)
            .map(|i| Point {
                intensity: (i % 256) as u16,
                ring: (i % 64) as u8,
                return_index: (i % 2) as u8,
                time_offset_ns: i * 333_333,
                label: (i % 4) as u8,
                cluster: (i % 17) as u16,
                sensor: (i % 3) as u8,
                ..Point::at(
                    (i as f32 * 0.37).sin() * 40.0,
                    (i as f32 * 0.11).cos() * -25.0,
                    i as f32 * 0.013 - 1.5,
                )
            })
            .collect()
    }

    /// What a format gives back of `p`.
    fn expected(format: Format, p: &Point) -> Point {
        match format {
            Format::Xyz | Format::Kitti => Point {
                intensity: p.intensity,
                ..Point::at(p.x, p.y, p.z)
            },
            // LAS's point record has no place left for it (ring, cluster and label fill
            // user data, point source id and classification).
            Format::Las | Format::Laz => Point { sensor: 0, ..*p },
            _ => *p,
        }
    }

    /// Largest coordinate error a format has: LAS stores 0.1 mm steps (half a step of
    /// rounding, plus the f32 rounding of the value read back).
    fn tolerance_m(format: Format) -> f32 {
        match format {
            Format::Las | Format::Laz => 0.6e-4,
            _ => 0.0,
        }
    }

    #[test]
    fn every_format_round_trips_within_its_precision() {
        let points = points();
        for format in Format::ALL {
            let mut bytes = Vec::new();
            write_points(&mut bytes, format, &points).unwrap();
            let back = read_points(&bytes[..], format).unwrap();
            assert_eq!(back.len(), points.len(), "{format}");
            for (got, want) in back.iter().zip(&points) {
                let want = expected(format, want);
                let tol = tolerance_m(format);
                assert!(
                    (got.x - want.x).abs() <= tol
                        && (got.y - want.y).abs() <= tol
                        && (got.z - want.z).abs() <= tol,
                    "{format}: {got:?} vs {want:?}"
                );
                let fields = |p: &Point| {
                    (
                        p.intensity,
                        p.ring,
                        p.return_index,
                        p.time_offset_ns,
                        p.label,
                        p.cluster,
                        p.sensor,
                    )
                };
                assert_eq!(fields(got), fields(&want), "{format}");
            }
        }
    }

    #[test]
    fn laz_is_smaller_than_las_and_compressed_pcd_than_binary() {
        let points = points();
        let size = |format| {
            let mut bytes = Vec::new();
            write_points(&mut bytes, format, &points).unwrap();
            bytes.len()
        };
        assert!(size(Format::Laz) < size(Format::Las));
        assert!(size(Format::PcdCompressed) < size(Format::Pcd));
    }

    #[test]
    fn names_and_extensions_resolve() {
        for format in Format::ALL {
            assert_eq!(format.name().parse::<Format>().unwrap(), format);
            let by_extension = Format::from_extension(format.extension()).unwrap();
            assert_eq!(by_extension.extension(), format.extension());
        }
        assert_eq!(
            Format::from_path(Path::new("/data/000042.BIN")),
            Some(Format::Kitti)
        );
        assert_eq!(Format::from_path(Path::new("scan.e57")), None);
        assert!(matches!(
            "pcd_binary".parse::<Format>(),
            Err(FileError::UnknownFormat(_))
        ));
    }

    /// A LAS file from another writer configuration than ours (LAS 1.2, point format 1,
    /// centimetre steps with an offset, absolute GPS times, ASPRS classes).
    #[test]
    fn las_files_of_other_layouts_are_read() {
        let mut builder = las::Builder::from((1, 2));
        builder.point_format = las::point::Format::new(1).unwrap();
        builder.transforms = las::Vector {
            x: las::Transform {
                scale: 0.01,
                offset: 500_000.0,
            },
            y: las::Transform {
                scale: 0.01,
                offset: -100.0,
            },
            z: las::Transform {
                scale: 0.01,
                offset: 0.0,
            },
        };
        let header = builder.into_header().unwrap();
        let mut writer = las::Writer::new(std::io::Cursor::new(Vec::new()), header).unwrap();
        for (i, class) in [(0u8, 2u8), (1, 6), (2, 1)] {
            writer
                .write_point(las::Point {
                    x: 500_001.25 + f64::from(i),
                    y: -101.5,
                    z: 3.0,
                    intensity: 900,
                    return_number: 1,
                    number_of_returns: 1,
                    classification: las::point::Classification::new(class).unwrap(),
                    gps_time: Some(400_000.0 + f64::from(i) * 0.05),
                    ..las::Point::default()
                })
                .unwrap();
        }
        let bytes = writer.into_inner().unwrap().into_inner();
        let points = read_points(&bytes[..], Format::Las).unwrap();
        assert_eq!(points.len(), 3);
        assert!((points[1].x - 500_002.25).abs() < 0.05);
        assert_eq!(points[0].y, -101.5);
        let labels: Vec<u8> = points.iter().map(|p| p.label).collect();
        assert_eq!(
            labels,
            [1, 2, 2],
            "ground, building -> not ground, unclassified"
        );
        let times: Vec<u32> = points.iter().map(|p| p.time_offset_ns).collect();
        assert_eq!(times, [0, 50_000_000, 100_000_000]);
        assert_eq!(points[2].intensity, 900);
    }

    #[test]
    fn truncated_and_corrupted_files_of_every_format_are_errors_not_panics() {
        let points = points();
        for format in Format::ALL {
            let mut bytes = Vec::new();
            write_points(&mut bytes, format, &points).unwrap();
            // Cut in the middle of the data, and in the middle of the header. A text
            // file cut inside its header or a number still reads, so it is cut after a
            // separator, where a value must follow.
            let text = matches!(format, Format::Xyz | Format::Csv);
            let cuts = if text {
                let after = bytes.len() / 2
                    + bytes[bytes.len() / 2..]
                        .iter()
                        .position(|&b| b == b' ' || b == b',')
                        .unwrap()
                    + 1;
                vec![after]
            } else {
                vec![bytes.len() / 2 + 1, 10]
            };
            for cut in cuts {
                let result = read_points(&bytes[..cut], format);
                assert!(result.is_err(), "{format} cut at {cut} of {}", bytes.len());
            }
            // Garbage where the header is: an error, never a panic.
            let mut garbage = bytes.clone();
            for b in garbage.iter_mut().take(200) {
                *b = 0xff;
            }
            if format != Format::Kitti {
                assert!(read_points(&garbage[..], format).is_err(), "{format}");
            }
            // Flipped bytes all over: whatever comes back, no panic.
            for at in (0..bytes.len()).step_by(bytes.len() / 97 + 1) {
                let mut bad = bytes.clone();
                bad[at] ^= 0x3c;
                let _ = read_points(&bad[..], format);
            }
        }
    }

    /// Regression: a header claiming 2e9 points over a 10-byte body made the file node
    /// allocate 48 GB and abort; counting now refuses it and reading never allocates it.
    #[test]
    fn abort_from_a_file_header_claiming_more_points_than_the_file_holds() {
        let dir = std::env::temp_dir().join(format!("lidarflow-cloud-lie-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let pcd = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n\
WIDTH 2000000000\nHEIGHT 1\nPOINTS 2000000000\nDATA binary\n0123456789"
            .to_vec();
        let ply = b"ply\nformat binary_little_endian 1.0\nelement vertex 4294967295\n\
property float x\nproperty float y\nproperty float z\nend_header\n0123456789"
            .to_vec();
        let ascii = b"ply\nformat ascii 1.0\nelement vertex 4294967295\nproperty float x\n\
property float y\nproperty float z\nend_header\n1 2 3\n"
            .to_vec();
        let mut las = Vec::new();
        write_points(&mut las, Format::Las, &points()[..3]).unwrap();
        // LAS 1.4: the legacy u32 count at byte 107, the u64 count at byte 247.
        las[107..111].copy_from_slice(&0u32.to_le_bytes());
        las[247..255].copy_from_slice(&(1u64 << 40).to_le_bytes());
        let mut laz = Vec::new();
        write_points(&mut laz, Format::Laz, &points()[..3]).unwrap();
        laz[107..111].copy_from_slice(&0u32.to_le_bytes());
        laz[247..255].copy_from_slice(&(1u64 << 40).to_le_bytes());
        let cases = [
            ("big.pcd", pcd, 2_000_000_000u64, 0u64),
            ("big.ply", ply, 4_294_967_295, 0),
            ("ascii.ply", ascii, 4_294_967_295, 1),
            ("big.las", las, 1 << 40, 3),
        ];
        for (name, bytes, claim, holds) in cases {
            let path = dir.join(name);
            std::fs::write(&path, &bytes).unwrap();
            match count_points(&path, None) {
                Err(FileError::TooManyPoints {
                    claimed, possible, ..
                }) => {
                    assert_eq!((claimed, possible), (claim, holds), "{name}");
                }
                other => panic!("{name}: {other:?}"),
            }
            let message = count_points(&path, None).unwrap_err().to_string();
            assert!(
                message.contains(name) && message.contains(&claim.to_string()),
                "{message}"
            );
            let format = Format::from_path(&path).unwrap();
            assert!(read_points(&bytes[..], format).is_err(), "{name}");
        }
        let laz_path = dir.join("big.laz");
        std::fs::write(&laz_path, &laz).unwrap();
        assert!(matches!(
            count_points(&laz_path, None),
            Err(FileError::TooManyPoints { .. })
        ));
        // Read in batches: the 3 real points, then LASzip's error, no 2^40 allocation.
        assert!(read_points(&laz[..], Format::Laz).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Regression: a truncated LAS file said only "failed to fill whole buffer".
    #[test]
    fn truncated_las_says_where_the_points_end() {
        let mut las = Vec::new();
        write_points(&mut las, Format::Las, &points()).unwrap();
        las.truncate(las.len() - 40);
        let e = read_points(&las[..], Format::Las).unwrap_err();
        assert!(
            matches!(
                e,
                FileError::LasTruncated {
                    points: 300,
                    present: 298,
                    ..
                }
            ),
            "{e:?}"
        );
        let message = e.to_string();
        assert!(
            message.contains("truncated") && message.contains("inside point 298"),
            "{message}"
        );
    }

    #[test]
    fn counting_reads_headers_and_agrees_with_reading() {
        let dir =
            std::env::temp_dir().join(format!("lidarflow-cloud-count-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let points = points();
        for format in Format::ALL {
            let path = dir.join(format!("cloud-{}.{}", format.name(), format.extension()));
            write_file(&path, Some(format), &points).unwrap();
            assert_eq!(
                count_points(&path, Some(format)).unwrap(),
                points.len(),
                "{format}"
            );
            assert_eq!(read_file(&path, Some(format)).unwrap().len(), points.len());
        }
        let missing = dir.join("missing.pcd");
        assert!(matches!(
            count_points(&missing, None),
            Err(FileError::Io { .. })
        ));
        assert!(matches!(
            count_points(&dir.join("x.e57"), None),
            Err(FileError::UnknownExtension { .. })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
