//! Reading the built-in kinds' tables: the graph's [`Checker`] under a local name, so
//! each kind adds its readers as methods, plus the value readers several kinds share.

use std::ops::{Deref, DerefMut};

use lidarflow_files::Format;
use lidarflow_graph::read::{hint, Check, Checker, Entries, Value};
use toml::de::DeValue;

/// The graph's checker while a built-in kind reads its node's table.
pub(crate) struct Reader<'c, 's>(pub(crate) &'c mut Checker<'s>);

impl<'s> Deref for Reader<'_, 's> {
    type Target = Checker<'s>;
    fn deref(&self) -> &Checker<'s> {
        self.0
    }
}

impl<'s> DerefMut for Reader<'_, 's> {
    fn deref_mut(&mut self) -> &mut Checker<'s> {
        self.0
    }
}

impl Reader<'_, '_> {
    /// A `format` value: one of the point cloud format names.
    pub(crate) fn format(&mut self, value: &Value<'_>, at: &str) -> Option<Format> {
        let names = Format::names();
        match value.get_ref() {
            DeValue::String(s) => {
                if let Some(format) = Format::from_name(s) {
                    return Some(format);
                }
                let hint = hint(s, &names, "the formats are");
                self.error(
                    value.span().start,
                    format!("unknown point cloud format `{s}` {at}{hint}"),
                );
            }
            _ => {
                let found = self.found(value);
                self.error(
                    value.span().start,
                    format!(
                        "`format` {at} must be a string naming a point cloud format ({}), found {found}",
                        names.join(", ")
                    ),
                );
            }
        }
        None
    }
}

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

// Until the file kind reads with serde: its old readers of `speed` and `frames`.
impl Reader<'_, '_> {
    pub(crate) fn frame_limit(&mut self, entries: &mut Entries<'_, '_>, at: &str) -> Option<u64> {
        let (_, v) = entries.take("frames")?;
        self.integer(
            v,
            &format!("`frames` {at}"),
            1..=i128::from(i64::MAX),
            "frames",
        )
        .and_then(|f| u64::try_from(f).ok())
    }

    pub(crate) fn speed(&mut self, value: &Value<'_>, at: &str) -> Option<crate::sources::Speed> {
        use crate::sources::{Speed, MAX_SPEED, MIN_SPEED};
        match value.get_ref() {
            DeValue::String(s) if s.as_ref() == "max" => Some(Speed::Max),
            _ => self
                .number(
                    value,
                    &format!("`speed` {at}"),
                    &format!(
                        "a factor from {MIN_SPEED} to {MAX_SPEED} (1 = recorded pace) or \"max\""
                    ),
                    |f| (MIN_SPEED..=MAX_SPEED).contains(&f),
                )
                .map(Speed::Factor),
        }
    }
}
