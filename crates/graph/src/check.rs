//! A kind's parameters read with serde: each kind declares its table as a
//! `#[derive(Deserialize)]` struct, [`Check::read`] deserialises the node's table into
//! it, and the kind checks what a type cannot say (ranges, files, keys that only apply
//! together) with [`Check`]'s methods, each problem at its key's line and column.
//!
//! serde stops at a table's first problem; every problem of the file is still reported at
//! once because the table is read again without each key serde refused. A refused key is
//! reported in the kind's own words when the kind checks it (`number`, `integer`, ...:
//! "`rings` in node `lidar` must be an integer from 1 to 128, found \"x\""), and in
//! serde's otherwise, rephrased. Keys the struct does not have are left to the graph,
//! which reports them with the closest valid key suggested.

use std::ops::{Range, RangeInclusive};
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use toml::de::{DeTable, DeValue};
use toml::Spanned;

use crate::kind::{KindParams, NodeTable};
use crate::suggest::hint;
use crate::validate::{Checker, Entries, Key, Value};

/// A kind whose node table is read through [`Check`]: its registry entry is
/// [`crate::KindDef::of`].
pub trait Kind: KindParams + Sized {
    /// `kind = "NAME"`.
    const NAME: &'static str;
    /// The keys of its table besides the common ones (for "did you mean"): the fields of
    /// the structs it reads, [`fields`]`::<Table>()`.
    fn keys() -> Vec<&'static str>;
    /// Reads the node's table (with [`Check::read`]) and checks it; `None` when it is too
    /// broken to describe the node (each problem was reported).
    fn read(check: &mut Check<'_, '_, '_, '_>) -> Option<Self>;
}

/// A key serde refused, waiting for the kind's check of it (or the generic message).
struct Refused {
    /// The key's path: `"rings"`, or `"statistical.k"` inside an inline table.
    path: String,
    /// serde's message.
    message: String,
    /// Where the refused value is.
    at: usize,
}

/// A node's table being read by its kind with serde.
pub struct Check<'r, 's, 'a, 'i> {
    checker: &'r mut Checker<'s>,
    entries: &'r mut Entries<'a, 'i>,
    /// Every entry of the node's table, read or not, in file order.
    all: Vec<(&'a Key<'i>, &'a Value<'i>)>,
    /// The node's name.
    pub name: &'r str,
    /// Where `[nodes.NAME]` is written: problems of a missing key.
    pub name_span: Range<usize>,
    /// The folder relative paths are resolved against.
    pub base_dir: &'r Path,
    /// True when the node has an `input`.
    pub reads: bool,
    refused: Vec<Refused>,
}

impl<'r, 's, 'a, 'i> Check<'r, 's, 'a, 'i> {
    /// The checker and table of node `table`, for its kind to read.
    pub fn new(checker: &'r mut Checker<'s>, table: &'r mut NodeTable<'_, 'a, 'i>) -> Self {
        let all = table.entries.all().collect();
        Check {
            checker,
            all,
            entries: &mut *table.entries,
            name: table.name,
            name_span: table.name_span.clone(),
            base_dir: table.base_dir,
            reads: table.reads,
            refused: Vec::new(),
        }
    }

    /// "in node `NAME`", the place messages name.
    pub fn at(&self) -> String {
        format!("in node `{}`", self.name)
    }

    /// Deserialises the keys of the node's table that `T` has into `T`, marking them read.
    /// Each key serde refuses is noted (see [`Check::number`]) and the table read again
    /// without it, so `T` takes its default there; `None` when a key without a default
    /// was refused or is missing (reported).
    pub fn read<T: DeserializeOwned>(&mut self) -> Option<T> {
        let fields = fields::<T>();
        let mut table: Vec<(Key<'i>, Value<'i>)> = Vec::new();
        for field in &fields {
            if let Some((k, v)) = self.entries.take(field) {
                table.push((k.clone(), v.clone()));
            }
        }
        if is_map::<T>() {
            // A map, not a struct (a Python stage's `toml::Table`): every key is the
            // program's, which checks them itself (see [`Self::unknown_key`]).
            let rest: Vec<String> = self
                .entries
                .unread()
                .map(|(k, _)| k.get_ref().to_string())
                .collect();
            for key in rest {
                if let Some((k, v)) = self.entries.take(&key) {
                    table.push((k.clone(), v.clone()));
                }
            }
        }
        // Each round drops one refused key; a table has few keys.
        let rounds = table.len() + self.all.len() + 1;
        for _ in 0..rounds {
            let de_table: DeTable<'i> = table.iter().cloned().collect();
            let span = self.name_span.clone();
            let de = toml::de::Deserializer::from(Spanned::new(span.clone(), de_table));
            let error = match T::deserialize(de) {
                Ok(params) => return Some(params),
                Err(error) => error,
            };
            let message = error.message().to_string();
            let at = error.span().unwrap_or(span.clone());
            let hit = table
                .iter()
                .position(|(k, v)| overlaps(&k.span(), &at) || overlaps(&v.span(), &at));
            let Some(index) = hit else {
                if let Some(field) = missing_field(&message) {
                    // Dropped above, or misspelt and reported with its suggestion.
                    let dropped = self.refused.iter().any(|r| r.path == field);
                    let misspelt = self
                        .entries
                        .unread()
                        .any(|(k, _)| crate::suggest::closest(k.get_ref(), &fields) == Some(field));
                    if !dropped && !misspelt {
                        let name = self.name;
                        self.checker.error(
                            self.name_span.start,
                            format!("node `{name}` has no `{field}`; add it to its table"),
                        );
                    }
                } else {
                    let at = self.at();
                    self.checker
                        .error(self.name_span.start, format!("node {at}: {message}"));
                }
                return None;
            };
            let key: &str = table[index].0.get_ref();
            let key = key.to_string();
            let value = &table[index].1;
            let place = if at.start > value.span().start && at.start < value.span().end {
                at.start
            } else {
                value.span().start
            };
            // A problem inside an inline table drops only the key it is at.
            let path = match without(value, &at) {
                Some((rest, inner)) => {
                    table[index].1 = rest;
                    format!("{key}.{inner}")
                }
                None => {
                    table.remove(index);
                    key
                }
            };
            self.refused.push(Refused {
                path,
                message,
                at: place,
            });
        }
        None
    }

    /// The value written at `path` (`"key"` or `"table.key"`), if the node has it.
    pub fn value(&self, path: &str) -> Option<&'a Value<'i>> {
        let mut parts = path.split('.');
        let first = parts.next()?;
        let mut value = self
            .all
            .iter()
            .find(|(k, _)| k.get_ref().as_ref() == first)
            .map(|(_, v)| *v)?;
        for part in parts {
            let DeValue::Table(t) = value.get_ref() else {
                return None;
            };
            value = t.iter().find(|(k, _)| k.get_ref().as_ref() == part)?.1;
        }
        Some(value)
    }

    /// The key written at `path`, if the node has it.
    pub fn key(&self, path: &str) -> Option<&'a Key<'i>> {
        let (parent, last) = match path.rsplit_once('.') {
            Some((parent, last)) => (Some(parent), last),
            None => (None, path),
        };
        match parent {
            None => self
                .all
                .iter()
                .find(|(k, _)| k.get_ref().as_ref() == last)
                .map(|(k, _)| *k),
            Some(parent) => {
                let DeValue::Table(t) = self.value(parent)?.get_ref() else {
                    return None;
                };
                t.iter()
                    .find(|(k, _)| k.get_ref().as_ref() == last)
                    .map(|(k, _)| k)
            }
        }
    }

    /// True when the node's table writes `path`.
    pub fn has(&self, path: &str) -> bool {
        self.value(path).is_some()
    }

    /// "`key` in node `NAME`", or "`k` of `table` in node `NAME`": what a message is about.
    pub fn what(&self, path: &str) -> String {
        let at = self.at();
        match path.rsplit_once('.') {
            Some((parent, last)) => format!("`{last}` of `{parent}` {at}"),
            None => format!("`{path}` {at}"),
        }
    }

    /// Reports `message` at byte offset `at`.
    pub fn error(&mut self, at: usize, message: String) {
        self.checker.error(at, message);
    }

    /// Reports `message` at the value of `path` (at the node's name if it is not written).
    pub fn error_at(&mut self, path: &str, message: String) {
        let at = self
            .value(path)
            .map_or(self.name_span.start, |v| v.span().start);
        self.checker.error(at, message);
    }

    /// Reports `message` at the key `path` (at the node's name if it is not written).
    pub fn error_at_key(&mut self, path: &str, message: String) {
        let at = self
            .key(path)
            .map_or(self.name_span.start, |k| k.span().start);
        self.checker.error(at, message);
    }

    /// Reports `key` as unknown, at its line and column, with the closest of `valid`
    /// suggested: what the framework says of a key no field reads, for a table read as
    /// a map (a Python stage's declared keys).
    pub fn unknown_key(&mut self, key: &str, valid: &[&str]) {
        let name = self.name;
        let hint = hint(key, valid, "valid keys are");
        self.error_at_key(key, format!("unknown key `{key}` in node `{name}`{hint}"));
    }

    /// Reports a problem of a missing key at the node's name.
    pub fn missing(&mut self, message: String) {
        self.checker.error(self.name_span.start, message);
    }

    /// "found ..." wording for `value`, a value of the node's table (an array's item).
    pub fn found_value(&self, value: &Value<'_>) -> String {
        self.checker.found(value)
    }

    /// "found ..." wording for the value at `path`.
    pub fn found(&self, path: &str) -> String {
        self.value(path)
            .map_or_else(|| "nothing".to_string(), |v| self.checker.found(v))
    }

    /// True when serde refused `path`, taking the note: the caller reports it.
    pub fn refused(&mut self, path: &str) -> bool {
        match self.refused.iter().position(|r| r.path == path) {
            Some(i) => {
                self.refused.remove(i);
                true
            }
            None => false,
        }
    }

    /// Checks `path` as `expect` (refused by serde, or `ok` false of its value):
    /// "WHAT must be EXPECT, found FOUND" at its value. True when it is fine.
    pub fn expect(&mut self, path: &str, expect: &str, ok: bool) -> bool {
        let refused = self.refused(path);
        if ok && !refused {
            return true;
        }
        if !refused && !self.has(path) {
            // A default out of its own range: the kind's bug, said where the node is.
            let what = self.what(path);
            self.missing(format!("{what}: its default is not {expect}"));
            return false;
        }
        let what = self.what(path);
        let found = self.found(path);
        self.error_at(path, format!("{what} must be {expect}, found {found}"));
        false
    }

    /// A finite number at `path` for which `ok` holds (`None`: not written, fine), or a
    /// value serde refused there.
    pub fn number(
        &mut self,
        path: &str,
        value: impl Number,
        expect: &str,
        ok: impl Fn(f64) -> bool,
    ) -> bool {
        let fine = value.number().is_none_or(|x| x.is_finite() && ok(x));
        self.expect(path, expect, fine)
    }

    /// An integer at `path` within `range`; `unit` (may be empty) is named in the message.
    pub fn integer(
        &mut self,
        path: &str,
        value: impl Integer,
        range: RangeInclusive<i128>,
        unit: &str,
    ) -> bool {
        let expect = crate::validate::integer_expectation(&range, unit);
        let ok = value.integer().is_none_or(|v| range.contains(&v));
        self.expect(path, &expect, ok)
    }

    /// A path string at `path`, resolved against the graph's folder; `None` (reported)
    /// when it is empty or beyond Linux's limits.
    pub fn file_path(&mut self, path: &str, value: &str, expect: &str) -> Option<PathBuf> {
        if !self.expect(path, expect, !value.is_empty()) {
            return None;
        }
        let resolved = self.base_dir.join(value);
        let what = self.what(path);
        let fits = match self.value(path) {
            Some(v) => self.checker.path_fits(v, &what, &resolved),
            None => true,
        };
        fits.then_some(resolved)
    }

    /// A word at `path` (`None`: not written, fine) that must be one of `values`: an
    /// unknown one is reported with the closest suggested. True when it is fine.
    pub fn choice(&mut self, path: &str, value: Option<&str>, values: &[&str]) -> bool {
        let choices: Vec<String> = values.iter().map(|c| format!("\"{c}\"")).collect();
        if !self.expect(path, &format!("one of {}", choices.join(", ")), true) {
            return false;
        }
        match value {
            Some(word) if !values.contains(&word) => {
                let hint = hint(word, values, "the choices are");
                let key = path.rsplit('.').next().unwrap_or(path);
                let at = self.at();
                self.error_at(path, format!("unknown `{key}` `{word}` {at}{hint}"));
                false
            }
            _ => true,
        }
    }

    /// Each of `keys` written: an error, as it does not apply to `chosen`.
    pub fn foreign(&mut self, keys: &[&str], chosen: &str) {
        let at = self.at();
        for key in keys {
            if self.has(key) {
                self.refused(key);
                self.error_at_key(
                    key,
                    format!(
                        "`{key}` {at} does not apply to {chosen}; remove it or change `method`"
                    ),
                );
            }
        }
    }

    /// Reports what serde refused and no check claimed, in serde's words rephrased.
    pub(crate) fn finish(mut self) {
        for refused in std::mem::take(&mut self.refused) {
            let message = self.rephrase(&refused);
            self.checker.error(refused.at, message);
        }
    }

    fn rephrase(&self, refused: &Refused) -> String {
        let what = self.what(&refused.path);
        let message = refused.message.as_str();
        let at = self.at();
        if let Some(rest) = message.strip_prefix("unknown field `") {
            let word = rest.split('`').next().unwrap_or("");
            let known = backticked(rest.split_once("expected").map_or("", |(_, e)| e));
            let hint = hint(word, &known, "its keys are");
            let parent = refused
                .path
                .rsplit_once('.')
                .map_or(refused.path.as_str(), |p| p.0);
            let parent = format!("`{parent}` {at}");
            return format!("unknown key `{word}` in {parent}{hint}");
        }
        if let Some(rest) = message.strip_prefix("unknown variant `") {
            let word = rest.split('`').next().unwrap_or("");
            let known = backticked(rest.split_once("expected").map_or("", |(_, e)| e));
            let hint = hint(word, &known, "the choices are");
            let key = refused.path.rsplit('.').next().unwrap_or("");
            return format!("unknown `{key}` `{word}` {at}{hint}");
        }
        if let Some(field) = missing_field(message) {
            return format!("{what} needs `{field}`");
        }
        let found = self.found(&refused.path);
        let expected = message
            .split_once(", expected ")
            .map(|(_, e)| plain_expectation(e));
        match expected {
            Some(expected) => format!("{what} must be {expected}, found {found}"),
            None => format!("{what}: {message}"),
        }
    }
}

/// A number field's value, or `None` when it is not written.
pub trait Number {
    /// The value as an f64.
    fn number(self) -> Option<f64>;
}

/// An integer field's value, or `None` when it is not written.
pub trait Integer {
    /// The value as an i128.
    fn integer(self) -> Option<i128>;
}

macro_rules! numbers {
    ($($t:ty),*) => {$(
        impl Number for $t {
            fn number(self) -> Option<f64> {
                Some(f64::from(self))
            }
        }
        impl Number for Option<$t> {
            fn number(self) -> Option<f64> {
                self.map(f64::from)
            }
        }
    )*};
}
numbers!(f32, f64);

macro_rules! integers {
    ($($t:ty),*) => {$(
        impl Integer for $t {
            fn integer(self) -> Option<i128> {
                i128::try_from(self).ok()
            }
        }
        impl Integer for Option<$t> {
            fn integer(self) -> Option<i128> {
                self.and_then(|v| i128::try_from(v).ok())
            }
        }
    )*};
}
integers!(u8, u16, u32, u64, usize, i32, i64, i128);

/// serde's name of an expected type, in the words of the graph's other messages.
fn plain_expectation(expected: &str) -> String {
    match expected {
        "f32" | "f64" => "a number".to_string(),
        "u8" | "u16" | "u32" | "u64" | "usize" => "an integer of at least 0".to_string(),
        "i8" | "i16" | "i32" | "i64" | "isize" => "an integer".to_string(),
        "a boolean" => "true or false".to_string(),
        "a sequence" => "an array".to_string(),
        "a map" => "a table".to_string(),
        other if other.starts_with("struct ") => "a table".to_string(),
        other => match other.strip_prefix("an array of length ") {
            Some(n) => format!("an array of {n} values"),
            None => other.to_string(),
        },
    }
}

/// The `word`s written in backticks in `text`.
fn backticked(text: &str) -> Vec<&str> {
    text.split('`').skip(1).step_by(2).collect()
}

/// `field` of serde's "missing field `field`".
fn missing_field(message: &str) -> Option<&str> {
    message
        .strip_prefix("missing field `")
        .and_then(|rest| rest.split('`').next())
}

/// `value` (an inline table) without the key that the problem at `at` is in, and that
/// key's path within it; `None` when `value` is no table or the problem is not at one of
/// its keys.
fn without<'i>(value: &Value<'i>, at: &Range<usize>) -> Option<(Value<'i>, String)> {
    let DeValue::Table(t) = value.get_ref() else {
        return None;
    };
    let (key, inner) = t
        .iter()
        .find(|(k, v)| overlaps(&k.span(), at) || overlaps(&v.span(), at))?;
    let mut rest = t.clone();
    let name: &str = key.get_ref();
    let path = match without(inner, at) {
        Some((inner_rest, deeper)) => {
            rest.insert(key.clone(), inner_rest);
            format!("{name}.{deeper}")
        }
        None => {
            rest.remove(key);
            name.to_string()
        }
    };
    Some((Spanned::new(value.span(), DeValue::Table(rest)), path))
}

fn overlaps(a: &Range<usize>, b: &Range<usize>) -> bool {
    a.start <= b.start && b.start < a.end.max(a.start + 1)
}

/// The field names a struct deserialises (what `deny_unknown_fields` accepts), read by
/// asking `T` to deserialise from a deserializer that only notes them.
pub fn fields<T: DeserializeOwned>() -> Vec<&'static str> {
    shape::<T>().0
}

/// True when `T` deserialises from a map (a `toml::Table`: a Python stage's whole
/// table), not from a struct of named fields.
fn is_map<T: DeserializeOwned>() -> bool {
    shape::<T>().1
}

/// The field names `T` asks for when it is a struct, and whether it asks for a map.
fn shape<T: DeserializeOwned>() -> (Vec<&'static str>, bool) {
    #[derive(Default)]
    struct Names(Vec<&'static str>, bool);
    #[derive(Debug)]
    struct Stop;
    impl std::fmt::Display for Stop {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("stop")
        }
    }
    impl std::error::Error for Stop {}
    impl serde::de::Error for Stop {
        fn custom<M: std::fmt::Display>(_: M) -> Self {
            Stop
        }
    }
    impl<'de> serde::Deserializer<'de> for &mut Names {
        type Error = Stop;
        fn deserialize_any<V: serde::de::Visitor<'de>>(self, _: V) -> Result<V::Value, Stop> {
            Err(Stop)
        }
        fn deserialize_struct<V: serde::de::Visitor<'de>>(
            self,
            _: &'static str,
            fields: &'static [&'static str],
            _: V,
        ) -> Result<V::Value, Stop> {
            self.0.extend_from_slice(fields);
            Err(Stop)
        }
        fn deserialize_map<V: serde::de::Visitor<'de>>(self, _: V) -> Result<V::Value, Stop> {
            self.1 = true;
            Err(Stop)
        }
        serde::forward_to_deserialize_any! {
            bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes
            byte_buf option unit unit_struct newtype_struct seq tuple tuple_struct
            enum identifier ignored_any
        }
    }
    let mut names = Names::default();
    let _ = T::deserialize(&mut names);
    (names.0, names.1)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use std::path::Path;

    use serde::Deserialize;

    use super::*;
    use crate::{DataKind, KindDef};

    /// A kind with a checked number, a word, and an inline table.
    #[derive(Debug, Default, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct Band {
        min_z_m: Option<f64>,
        label: Option<String>,
        window: Option<Window>,
    }

    #[derive(Debug, Default, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct Window {
        size: Option<u32>,
        step: Option<u32>,
    }

    impl KindParams for Band {
        fn consumes(&self) -> Option<DataKind> {
            Some(DataKind::Points)
        }
        fn produces(&self) -> Option<DataKind> {
            Some(DataKind::Points)
        }
        fn describe(&self) -> Vec<(&'static str, String)> {
            Vec::new()
        }
    }

    impl Kind for Band {
        const NAME: &'static str = "band";
        fn keys() -> Vec<&'static str> {
            fields::<Band>()
        }
        fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
            let b: Band = t.read()?;
            t.number("min_z_m", b.min_z_m, "a height in metres above -10", |z| {
                z > -10.0
            });
            let w = b.window.as_ref();
            t.integer("window.size", w.and_then(|w| w.size), 1..=100, "points");
            t.choice("label", b.label.as_deref(), &["ground", "objects"]);
            Some(b)
        }
    }

    const KINDS: &[KindDef] = &[KindDef::of::<Band>()];

    /// The messages `parse` gives for a `band` node with `keys`, as `line:column: message`.
    fn problems(keys: &str) -> Vec<String> {
        let text = format!("name = \"g\"\n[nodes.src]\nkind = \"band\"\ninput = \"src\"\n{keys}\n");
        match crate::parse_with(&text, Path::new("g.toml"), KINDS) {
            Ok(_) => Vec::new(),
            Err(d) => d
                .items
                .iter()
                .filter(|i| !i.message.contains("cycle"))
                .map(|i| format!("{}:{}: {}", i.line, i.column, i.message))
                .collect(),
        }
    }

    #[test]
    fn the_structs_fields_are_the_kinds_keys() {
        assert_eq!(Band::keys(), ["min_z_m", "label", "window"]);
        let found = problems("min_zm = 1");
        assert!(
            found[0].contains(
                "unknown key `min_zm` in node `src` (kind band); did you mean `min_z_m`?"
            ),
            "{found:?}"
        );
    }

    #[test]
    fn a_value_serde_refuses_is_said_in_the_kinds_words() {
        // A string where a number goes: refused by serde, reported by the kind's check.
        let found = problems("min_z_m = \"low\"");
        assert_eq!(
            found,
            ["5:11: `min_z_m` in node `src` must be a height in metres above -10, found the string \"low\""]
        );
        // The same words for a number out of the range.
        let found = problems("min_z_m = -20");
        assert_eq!(
            found,
            ["5:11: `min_z_m` in node `src` must be a height in metres above -10, found -20"]
        );
    }

    #[test]
    fn every_problem_is_reported_at_once_in_file_order() {
        let found = problems(
            "label = \"grund\"\nmin_z_m = true\nwindow = { size = 0, step = \"x\", stride = 2 }",
        );
        // Inside the inline table, each key at fault is dropped alone, so all are found.
        assert_eq!(
            found,
            [
                "5:9: unknown `label` `grund` in node `src`; did you mean `ground`?",
                "6:11: `min_z_m` in node `src` must be a height in metres above -10, found true",
                "7:19: `size` of `window` in node `src` must be an integer from 1 to 100 (points), found 0",
                "7:29: `step` of `window` in node `src` must be an integer of at least 0, found the string \"x\"",
                "7:34: unknown key `stride` in `window` in node `src`; its keys are `size`, `step`",
            ]
        );
    }

    #[test]
    fn a_wrong_type_no_check_claims_is_said_in_serdes_words_rephrased() {
        let found = problems("window = 3");
        assert_eq!(found.len(), 1, "{found:?}");
        assert!(
            found[0].starts_with("5:10: `window` in node `src` must be a table, found 3"),
            "{found:?}"
        );
    }

    #[test]
    fn a_clean_table_reads() {
        assert!(problems("min_z_m = -1.5\nlabel = \"ground\"\nwindow = { size = 10 }").is_empty());
    }

    #[test]
    fn a_table_type_is_told_from_a_struct_without_fields() {
        #[derive(serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Empty {}
        assert!(super::is_map::<toml::Table>());
        assert!(!super::is_map::<Empty>());
        assert!(super::fields::<Empty>().is_empty());
    }
}
