//! Values several kinds' tables share: keys of two types, and point cloud formats.

use lidarflow_files::Format;
use lidarflow_graph::read::{hint, Check};

/// A key that takes a number or a word, such as `speed = 2` or `speed = "max"`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(untagged)]
pub enum NumberOrWord {
    /// A number.
    Number(f64),
    /// A word.
    Word(String),
}

/// A key that takes an integer or a word, such as `fsync = 10` or `fsync = "frame"`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(untagged)]
pub enum IntegerOrWord {
    /// An integer.
    Integer(i64),
    /// A word.
    Word(String),
}

/// `max_points` (not written: `default`): 1 to `limit` points; `None` when wrong
/// (reported).
pub(crate) fn max_points(
    t: &mut Check<'_, '_, '_, '_>,
    value: Option<i64>,
    default: usize,
    limit: i128,
) -> Option<usize> {
    t.integer("max_points", value, 1..=limit, "points")
        .then(|| value.map_or(Some(default), |n| usize::try_from(n).ok()))
        .flatten()
}

/// A `format` value (`None`: not written): one of the point cloud format names; `None`
/// also when it names none (reported).
pub(crate) fn format(
    t: &mut Check<'_, '_, '_, '_>,
    path: &str,
    value: Option<&str>,
) -> Option<Format> {
    let names = Format::names();
    let expect = format!(
        "a string naming a point cloud format ({})",
        names.join(", ")
    );
    if !t.expect(path, &expect, true) {
        return None;
    }
    let name = value?;
    if let Some(format) = Format::from_name(name) {
        return Some(format);
    }
    let hint = hint(name, &names, "the formats are");
    let at = t.at();
    t.error_at(
        path,
        format!("unknown point cloud format `{name}` {at}{hint}"),
    );
    None
}

/// A finite f32 at `path` (`None`: not written), written into `slot` when it is one.
pub(crate) fn set_f32(
    t: &mut Check<'_, '_, '_, '_>,
    path: &str,
    value: Option<f32>,
    slot: &mut f32,
) {
    let fine = t.number(path, value, "a finite number", |x| {
        x.abs() <= f64::from(f32::MAX)
    });
    if let (true, Some(x)) = (fine, value) {
        *slot = x;
    }
}
