//! `kind = "file"`: point cloud files (one file, a folder, or a glob) played as frames.
//!
//! The file list is resolved, and each file's point count read from its header, when the
//! graph is loaded (as an `ouster` node reads its metadata then): the topic must be sized
//! before the first frame, and a missing folder or an unreadable file is a graph error
//! with its line and column rather than a node that dies later.

use std::path::{Path, PathBuf};

use lidarflow_files::Format;
use lidarflow_graph::read::{fields, Check, DataKind, Kind, KindDef, KindParams};
use serde::Deserialize;

use crate::read::NumberOrWord;
use crate::sources::{speed, Speed, DEFAULT_RATE_HZ, MAX_RATE_HZ, MIN_FILE_RATE_HZ};

/// Parameters of a `file` source.
#[derive(Debug, Clone, PartialEq)]
pub struct FileParams {
    /// `path` as written, resolved against the graph file's folder: a file, a folder, or
    /// a glob (`*` and `?` in the last component).
    pub path: PathBuf,
    /// The files played, in order (sorted by name), as found when the graph was loaded.
    pub files: Vec<PathBuf>,
    /// The format of every file; `None` takes each file's from its extension.
    pub format: Option<Format>,
    /// Frames per second of sensor time: file `i` is stamped `i / rate_hz` seconds.
    pub rate_hz: f64,
    /// Playback pace: a factor of `rate_hz`, or `max` (a batch run: as fast as the graph
    /// takes the frames, none dropped).
    pub speed: Speed,
    /// Start again after the last file.
    pub looping: bool,
    /// Stop after publishing this many frames; `None` plays the files (once, or forever
    /// with `loop`).
    pub frames: Option<u64>,
    /// Points one frame can hold: `max_points`, or the biggest file's point count.
    pub max_points: usize,
}

/// A `file` node's table as written: every key optional, checked and turned into
/// [`FileParams`] by [`Kind::read`].
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct FileTable {
    /// `path`: a file, a folder, or a glob.
    path: Option<String>,
    /// `format`: a point cloud format's name.
    format: Option<String>,
    /// `rate_hz`.
    rate_hz: Option<f64>,
    /// `speed`: a factor or `"max"`.
    speed: Option<NumberOrWord>,
    /// `loop`.
    #[serde(rename = "loop")]
    looping: Option<bool>,
    /// `frames`.
    frames: Option<i64>,
    /// `max_points`.
    max_points: Option<i64>,
}

/// The most points `max_points` may ask for (a topic preallocates them per sample).
const MAX_POINTS_LIMIT: i128 = 100_000_000;

/// The `file` kind, for the registry.
pub const KIND: KindDef = KindDef::of::<FileParams>();

impl Kind for FileParams {
    const NAME: &'static str = "file";
    fn keys() -> Vec<&'static str> {
        fields::<FileTable>()
    }
    /// Checks a `file` node's keys, then lists its files and reads their headers.
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        let f: FileTable = t.read()?;
        let at = t.at();
        // `None`: written wrong (reported); `Some(None)`: by each file's extension.
        let format = match t.has("format") {
            true => crate::read::format(t, "format", f.format.as_deref()).map(Some),
            false => Some(None),
        };
        let expect =
            format!("a number of frames per second from {MIN_FILE_RATE_HZ} to {MAX_RATE_HZ}");
        let ok = |hz| (MIN_FILE_RATE_HZ..=MAX_RATE_HZ).contains(&hz);
        let rate_hz = t
            .number("rate_hz", f.rate_hz, &expect, ok)
            .then_some(f.rate_hz.unwrap_or(DEFAULT_RATE_HZ));
        let speed = match t.has("speed") {
            true => speed(t, "speed", f.speed.as_ref()),
            false => Some(Speed::Factor(1.0)),
        };
        let looping = t
            .expect("loop", "true or false", true)
            .then_some(f.looping.unwrap_or(false));
        let frames_ok = t.integer("frames", f.frames, 1..=i128::from(i64::MAX), "frames");
        let frames = f.frames.filter(|_| frames_ok).map(|n| n as u64);
        // `None`: written wrong (reported); `Some(None)`: the biggest file's count.
        let max_points = t
            .integer(
                "max_points",
                f.max_points,
                1..=MAX_POINTS_LIMIT,
                "points per frame",
            )
            .then_some(f.max_points.map(|n| n as usize));
        if !t.has("path") {
            let name = t.name;
            t.missing(format!(
                "node `{name}` (kind file) has no `path`; add `path = \"...\"`: a point \
                 cloud file, a folder of them, or a glob such as \"scans/*.pcd\""
            ));
            return None;
        }
        let path = t.file_path("path", f.path.as_deref().unwrap_or(""), "a file path")?;
        let (format, max_points) = (format?, max_points?);
        let files = match list_files(&path, format) {
            Ok(files) => files,
            Err(problem) => {
                t.error_at("path", format!("`path` {at}: {problem}"));
                return None;
            }
        };
        let max_points = match max_points {
            Some(max) => max,
            None => most_points(t, &files, format)?,
        };
        Some(FileParams {
            path,
            files,
            format,
            rate_hz: rate_hz?,
            speed: speed?,
            looping: looping?,
            frames,
            max_points,
        })
    }
}

/// The most points one of `files` holds, read from their headers (at least 1: an empty
/// cloud still needs a topic of one point); `None` when a header is unreadable or a file
/// holds more than a topic may (reported at `path`).
fn most_points(
    t: &mut Check<'_, '_, '_, '_>,
    files: &[PathBuf],
    format: Option<Format>,
) -> Option<usize> {
    let at = t.at();
    let mut most = 0;
    for file in files {
        match lidarflow_files::count_points(file, format) {
            Ok(n) if n as i128 > MAX_POINTS_LIMIT => {
                t.error_at(
                    "path",
                    format!(
                        "`path` {at}: {} holds {n} points, more than a topic may \
                         (at most {MAX_POINTS_LIMIT} per frame)",
                        file.display()
                    ),
                );
                return None;
            }
            Ok(n) => most = most.max(n),
            Err(e @ lidarflow_files::FileError::TooManyPoints { .. }) => {
                t.error_at("path", format!("`path` {at}: {e}"));
                return None;
            }
            Err(e) => {
                t.error_at(
                    "path",
                    format!(
                        "`path` {at}: {e} (while sizing the topic; set `max_points` \
                         to skip reading the headers)"
                    ),
                );
                return None;
            }
        }
    }
    Some(most.max(1))
}

/// True when `name` matches `pattern` (`*` any run of characters, `?` any one).
fn glob_match(pattern: &[char], name: &[char]) -> bool {
    match (pattern.first(), name.first()) {
        (None, None) => true,
        (Some('*'), _) => {
            glob_match(&pattern[1..], name) || (!name.is_empty() && glob_match(pattern, &name[1..]))
        }
        (Some('?'), Some(_)) => glob_match(&pattern[1..], &name[1..]),
        (Some(p), Some(n)) if p == n => glob_match(&pattern[1..], &name[1..]),
        _ => false,
    }
}

/// The files `path` names, sorted by name: itself, the point cloud files of a folder
/// (those of `format`'s extension, else any known extension; hidden files skipped), or
/// the files a glob in the last component matches.
fn list_files(path: &Path, format: Option<Format>) -> Result<Vec<PathBuf>, String> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let is_glob = name.contains(['*', '?']);
    if !is_glob && path.is_file() {
        return Ok(vec![path.to_path_buf()]);
    }
    let (dir, pattern) = if is_glob {
        let dir = path.parent().unwrap_or(Path::new("."));
        (dir, Some(name.chars().collect::<Vec<char>>()))
    } else if path.is_dir() {
        (path, None)
    } else {
        return Err(format!(
            "{} is not a file, a folder, or a glob (`*`, `?` in the file name)",
            path.display()
        ));
    };
    let entries =
        std::fs::read_dir(dir).map_err(|e| format!("cannot list {}: {e}", dir.display()))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.is_file())
        .filter(|p| {
            let file_name = p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            if file_name.starts_with('.') {
                return false;
            }
            match &pattern {
                Some(pattern) => glob_match(pattern, &file_name.chars().collect::<Vec<_>>()),
                None => match (format, Format::from_path(p)) {
                    (Some(format), Some(found)) => found.extension() == format.extension(),
                    (None, found) => found.is_some(),
                    (Some(_), None) => false,
                },
            }
        })
        .collect();
    files.sort();
    if files.is_empty() {
        let what = match (&pattern, format) {
            (Some(_), _) => format!("no files match {}", path.display()),
            (None, Some(format)) => format!(
                "the folder {} holds no .{} files",
                path.display(),
                format.extension()
            ),
            (None, None) => format!(
                "the folder {} holds no point cloud files (.pcd .ply .xyz .txt .csv .las .laz .bin)",
                path.display()
            ),
        };
        return Err(what);
    }
    Ok(files)
}

/// `key = value` pairs of a file node for `lidarflow check`.
pub fn describe(p: &FileParams) -> Vec<(&'static str, String)> {
    let mut out = vec![
        ("path", p.path.display().to_string()),
        ("files", p.files.len().to_string()),
        (
            "format",
            p.format
                .map_or_else(|| "by extension".to_string(), |f| f.name().to_string()),
        ),
        ("rate_hz", p.rate_hz.to_string()),
        (
            "speed",
            match p.speed {
                Speed::Max => "max".to_string(),
                Speed::Factor(f) => f.to_string(),
            },
        ),
        ("loop", p.looping.to_string()),
    ];
    if let Some(f) = p.frames {
        out.push(("frames", f.to_string()));
    }
    out.push(("max_points", p.max_points.to_string()));
    out
}

impl KindParams for FileParams {
    fn consumes(&self) -> Option<DataKind> {
        None
    }
    fn produces(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn frame_capacity(&self) -> Option<usize> {
        Some(self.max_points)
    }
    fn replays_at_max(&self) -> bool {
        self.speed == Speed::Max
    }
    fn rate_hz(&self) -> Option<f64> {
        Some(self.rate_hz)
    }
    fn describe(&self) -> Vec<(&'static str, String)> {
        describe(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn globs_match_names() {
        let m = |p: &str, n: &str| {
            glob_match(
                &p.chars().collect::<Vec<_>>(),
                &n.chars().collect::<Vec<_>>(),
            )
        };
        assert!(m("*.pcd", "frame_1.pcd"));
        assert!(!m("*.pcd", "frame_1.pcd.tmp"));
        assert!(m("scan_??.bin", "scan_07.bin"));
        assert!(!m("scan_??.bin", "scan_7.bin"));
        assert!(m("*", ""));
        assert!(m("a*b*c", "aXXbYc"));
    }
}
