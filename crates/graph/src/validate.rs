//! Parse, then validate, once: TOML text -> spanned document -> checked [`Graph`].
//!
//! The document is walked by hand (rather than through serde) so that every key and value
//! keeps its byte span, and so that one pass can report every problem instead of the first.

use std::collections::HashMap;
use std::ops::{Range, RangeInclusive};
use std::path::{Path, PathBuf};
use std::time::Duration;

use toml::de::{DeString, DeTable, DeValue};
use toml::Spanned;

use crate::check::Check;
use crate::diagnostics::{Diagnostic, Diagnostics, LineIndex};
use crate::kind::{KindDef, NodeTable};
use crate::suggest::{closest, hint, list};
use crate::{
    Graph, Node, NodeId, NodeKind, RestartPolicy, COMMON_KEYS, DEFAULT_BUFFER,
    DEFAULT_HANG_TIMEOUT, DEFAULT_RESTART, MAX_BUFFER, MAX_CHAIN_DEPTH, MAX_CONSUMERS, MAX_INPUTS,
    MAX_NAME_LEN, MAX_NODES, MIN_HANG_TIMEOUT_MS,
};

/// A key of a table, with its span.
pub type Key<'i> = Spanned<DeString<'i>>;
/// A value of a table, with its span.
pub type Value<'i> = Spanned<DeValue<'i>>;

/// Keys valid at the top level of a graph file.
const TOP_KEYS: &[&str] = &[
    "name",
    "end_to_end_budget_ms",
    "hang_timeout_ms",
    "base_dir",
    "nodes",
];
const RESTART_VALUES: &[&str] = &["always", "on-failure", "never"];

/// The message the toml crate gives for a key or table defined twice.
const TOML_DUPLICATE_KEY: &str = "duplicate key";

/// The longest budget: an hour. Anything longer is not a latency budget but a typo (and
/// far larger values do not fit a `Duration`).
const MAX_BUDGET_MS: f64 = 3_600_000.0;

/// Linux's PATH_MAX: a path's bytes, with its terminating NUL.
const MAX_PATH_BYTES: usize = 4096;
/// Linux's NAME_MAX: the bytes of one name in a path.
const MAX_PATH_COMPONENT_BYTES: usize = 255;

/// The largest integer a TOML file can hold.
pub const TOML_INT_MAX: i128 = i64::MAX as i128;

pub(crate) fn parse_and_validate<'s>(
    text: &'s str,
    origin: &Path,
    kinds: &'s [KindDef],
) -> Result<Graph, Diagnostics> {
    let mut checker = Checker {
        text,
        kinds,
        lines: LineIndex::new(text),
        found: Vec::new(),
    };
    let (doc, toml_errors) = DeTable::parse_recoverable(text);
    let doc = doc.into_inner();
    let duplicated = checker.toml_errors(&doc, &toml_errors);
    let syntax_ok = toml_errors
        .iter()
        .all(|error| error.message() == TOML_DUPLICATE_KEY);
    if !syntax_ok {
        // After a syntax error the recovered document is incomplete: checking its meaning
        // would report keys that are only missing because the parser skipped them.
        return Err(checker.finish(origin));
    }
    let graph = checker.graph(&doc, &duplicated, origin);
    match graph {
        Some(graph) if checker.found.is_empty() => Ok(graph),
        _ => Err(checker.finish(origin)),
    }
}

/// "an integer from A to B (UNIT)" (or "of at least A" when unbounded): what an integer
/// key must be, in every message that says so.
pub(crate) fn integer_expectation(range: &RangeInclusive<i128>, unit: &str) -> String {
    let unit = if unit.is_empty() {
        String::new()
    } else {
        format!(" ({unit})")
    };
    if *range.end() >= TOML_INT_MAX {
        format!("an integer of at least {}{unit}", range.start())
    } else {
        format!("an integer from {} to {}{unit}", range.start(), range.end())
    }
}

/// Reads node `node`'s own keys of the graph `text` into `T` with serde, as a kind's
/// table is read ([`Check::read`]), leaving out the keys every node has and `kind_keys`;
/// `check` then checks what a type cannot say. Keys `T` lacks are reported with the
/// closest one suggested. For a program's parameters (an `exec` node's).
pub(crate) fn read_node<T: serde::de::DeserializeOwned>(
    text: &str,
    origin: &Path,
    node: &str,
    kind_keys: &[&str],
    check: impl FnOnce(&mut Check<'_, '_, '_, '_>, &T),
) -> Result<T, Diagnostics> {
    let mut checker = Checker {
        text,
        kinds: &[],
        lines: LineIndex::new(text),
        found: Vec::new(),
    };
    let doc = match DeTable::parse(text) {
        Ok(doc) => doc,
        Err(e) => {
            checker.error(e.span().map_or(0, |s| s.start), e.message().to_string());
            return Err(checker.finish(origin));
        }
    };
    let nodes = doc.get_ref().get("nodes").map(|v| v.get_ref());
    let found = match nodes {
        Some(DeValue::Table(nodes)) => nodes.iter().find(|(k, _)| k.get_ref() == node),
        _ => None,
    };
    let Some((key, value)) = found else {
        checker.error(0, format!("the graph has no node `{node}`"));
        return Err(checker.finish(origin));
    };
    let DeValue::Table(table) = value.get_ref() else {
        checker.error(
            value.span().start,
            format!("node `{node}` must be a table (`[nodes.{node}]`)"),
        );
        return Err(checker.finish(origin));
    };
    let mut entries = Entries::new(table);
    for common in COMMON_KEYS.iter().chain(kind_keys) {
        entries.take(common);
    }
    let mut node_table = NodeTable {
        entries: &mut entries,
        name: node,
        name_span: key.span(),
        base_dir: origin.parent().unwrap_or(Path::new(".")),
        reads: table.get("input").is_some() || table.get("inputs").is_some(),
    };
    let mut t = Check::new(&mut checker, &mut node_table);
    let params = t.read::<T>();
    if let Some(params) = &params {
        check(&mut t, params);
    }
    t.finish();
    let fields = crate::check::fields::<T>();
    let unknown: Vec<_> = entries.unread().collect();
    for (key, _) in unknown {
        let word = key.get_ref().as_ref();
        let hint = hint(word, &fields, "valid keys are");
        checker.error(
            key.span().start,
            format!("unknown key `{word}` in node `{node}`{hint}"),
        );
    }
    match params {
        Some(params) if checker.found.is_empty() => Ok(params),
        _ => Err(checker.finish(origin)),
    }
}

/// Collects problems (at byte offsets) while walking one document; a kind's reader
/// reports its own through [`Checker::error`] and reads values with its helpers.
pub struct Checker<'s> {
    text: &'s str,
    kinds: &'s [KindDef],
    lines: LineIndex<'s>,
    found: Vec<(usize, String)>,
}

/// A node as read from its table, before the graph's edges are checked.
struct RawNode {
    name: String,
    /// `None` when missing, unknown, or not checkable (a node defined twice).
    kind: Option<NodeKind>,
    /// The inputs it names (`input`, or each of `inputs`), in file order.
    inputs: Vec<RawInput>,
    budget: Option<Duration>,
    /// The node's own `end_to_end_budget_ms`, and where it is written.
    end_to_end_budget: Option<(Duration, usize)>,
    restart: RestartPolicy,
    /// The node's own `hang_timeout_ms`.
    hang_timeout: Option<Duration>,
    buffer: usize,
}

/// One input a node names.
struct RawInput {
    /// The node it names.
    name: String,
    /// Where the name is written.
    span: Range<usize>,
    /// Its index in the list of raw nodes, once resolved (`None`: no such node, reported).
    index: Option<usize>,
}

impl RawNode {
    /// The resolved inputs' indices.
    fn input_indices(&self) -> impl Iterator<Item = usize> + '_ {
        self.inputs.iter().filter_map(|input| input.index)
    }

    /// Where the node names input `up` (else its first input; 0 for a source).
    fn input_at(&self, up: Option<usize>) -> usize {
        self.inputs
            .iter()
            .find(|input| up.is_some() && input.index == up)
            .or(self.inputs.first())
            .map_or(0, |input| input.span.start)
    }
}

/// A table's entries in file order, each marked once it has been read; whatever a kind
/// leaves unread is reported as an unknown key.
pub struct Entries<'a, 'i> {
    items: Vec<(&'a Key<'i>, &'a Value<'i>, bool)>,
}

impl<'a, 'i> Entries<'a, 'i> {
    /// The entries of `table`, none read yet.
    pub fn new(table: &'a DeTable<'i>) -> Self {
        let mut items: Vec<_> = table.iter().map(|(k, v)| (k, v, false)).collect();
        // The map is ordered by key; messages and node order follow the file.
        items.sort_by_key(|(k, _, _)| k.span().start);
        Entries { items }
    }

    /// The entry `key`, marked as read.
    pub fn take(&mut self, key: &str) -> Option<(&'a Key<'i>, &'a Value<'i>)> {
        let item = self
            .items
            .iter_mut()
            .find(|(k, _, used)| !*used && k.get_ref().as_ref() == key)?;
        item.2 = true;
        Some((item.0, item.1))
    }

    /// The entry `key` if not read yet, without marking it.
    pub fn peek(&self, key: &str) -> Option<(&'a Key<'i>, &'a Value<'i>)> {
        self.items
            .iter()
            .find(|(k, _, used)| !*used && k.get_ref().as_ref() == key)
            .map(|(k, v, _)| (*k, *v))
    }

    /// Every entry, read or not, in file order.
    pub fn all(&self) -> impl Iterator<Item = (&'a Key<'i>, &'a Value<'i>)> + '_ {
        self.items.iter().map(|(k, v, _)| (*k, *v))
    }

    /// The entries not read yet.
    pub fn unread(&self) -> impl Iterator<Item = (&'a Key<'i>, &'a Value<'i>)> + '_ {
        self.items
            .iter()
            .filter(|(_, _, used)| !used)
            .map(|(k, v, _)| (*k, *v))
    }
}

impl<'s> Checker<'s> {
    /// Reports `message` at byte offset `at` of the file.
    pub fn error(&mut self, at: usize, message: String) {
        self.found.push((at, message));
    }

    fn finish(mut self, origin: &Path) -> Diagnostics {
        self.found.sort_by_key(|(at, _)| *at);
        self.found.dedup();
        let items = self
            .found
            .iter()
            .map(|(at, message)| {
                let (line, column) = self.lines.line_col(*at);
                Diagnostic {
                    line,
                    column,
                    message: crate::diagnostics::clip_message(message),
                }
            })
            .collect();
        Diagnostics {
            file: origin.to_path_buf(),
            items,
        }
    }

    /// The source text of `span`, shortened for a message.
    fn snippet(&self, span: Range<usize>) -> String {
        let text = self.text.get(span).unwrap_or("").trim();
        if text.chars().count() > 40 {
            let head: String = text.chars().take(37).collect();
            format!("{head}...")
        } else {
            text.to_string()
        }
    }

    /// "found ..." wording for a value of the wrong type or range.
    pub fn found(&self, value: &Value<'_>) -> String {
        let snippet = self.snippet(value.span());
        match value.get_ref() {
            DeValue::String(_) => format!("the string {snippet}"),
            DeValue::Integer(_) | DeValue::Float(_) | DeValue::Boolean(_) => snippet,
            DeValue::Datetime(_) => format!("the date-time {snippet}"),
            DeValue::Array(_) => "an array".to_string(),
            DeValue::Table(_) => "a table".to_string(),
        }
    }

    // ---- TOML-level errors ------------------------------------------------------------

    /// Reports the toml crate's errors, rephrasing duplicates. Returns the names of nodes
    /// defined twice: their recovered tables mix both definitions and are not checked.
    fn toml_errors(&mut self, doc: &DeTable<'_>, errors: &[toml::de::Error]) -> Vec<String> {
        let mut headers = Vec::new();
        header_starts(self.text, doc, &mut headers);
        headers.sort_unstable();
        let node_keys: Vec<(&Key<'_>, &Value<'_>)> = match doc.get("nodes").map(|v| v.get_ref()) {
            Some(DeValue::Table(nodes)) => nodes.iter().collect(),
            _ => Vec::new(),
        };

        // Pass 1: tables `[nodes.x]` defined twice, and the region of each second definition.
        let mut duplicated = Vec::new();
        let mut regions: Vec<Range<usize>> = Vec::new();
        for error in errors {
            let Some(span) = error.span() else { continue };
            if error.message() != TOML_DUPLICATE_KEY {
                continue;
            }
            let Some((key, value)) = node_keys.iter().find(|(k, _)| k.span() == span) else {
                continue;
            };
            let name = key.get_ref().to_string();
            let header = value.span();
            let end = headers
                .iter()
                .copied()
                .find(|&start| start > header.start)
                .unwrap_or(self.text.len());
            let first = self.earlier_header(header.clone());
            let first = first.map_or(String::new(), |line| format!(" (first at line {line})"));
            self.error(
                span.start,
                format!("node `{name}` is defined twice{first}; rename one of them"),
            );
            regions.push(header.start..end);
            duplicated.push(name);
        }

        // Pass 2: everything else.
        let mut definitions = Vec::new();
        key_definitions(doc, &mut Vec::new(), &mut definitions);
        for error in errors {
            let span = error.span().unwrap_or(0..0);
            if error.message() != TOML_DUPLICATE_KEY {
                self.error(span.start, format!("invalid TOML: {}", error.message()));
                continue;
            }
            if node_keys.iter().any(|(k, _)| k.span() == span) {
                continue; // reported in pass 1
            }
            if regions.iter().any(|region| region.contains(&span.start)) {
                continue; // a key of a node's second definition: that is the problem
            }
            let raw = self.text.get(span.clone()).unwrap_or("").trim();
            let key = raw.trim_matches(|c| c == '"' || c == '\'');
            let first = definitions
                .iter()
                .filter(|(_, k, start)| k == key && *start < span.start)
                .max_by_key(|(_, _, start)| *start);
            let message = match first {
                Some((path, _, start)) => format!(
                    "key `{key}` is defined twice {} (first at line {})",
                    place(path),
                    self.lines.line_col(*start).0
                ),
                None => format!("key `{key}` is defined twice"),
            };
            self.error(span.start, message);
        }
        duplicated
    }

    /// The line of an earlier table header with the same text as the header at `span`.
    fn earlier_header(&self, span: Range<usize>) -> Option<usize> {
        let squash = |s: &str| s.chars().filter(|c| !c.is_whitespace()).collect::<String>();
        let wanted = squash(self.text.get(span.clone())?);
        let (this_line, _) = self.lines.line_col(span.start);
        self.text
            .lines()
            .take(this_line.saturating_sub(1))
            .position(|line| {
                let line = line.split('#').next().unwrap_or("");
                squash(line) == wanted
            })
            .map(|index| index + 1)
    }

    // ---- the graph ----------------------------------------------------------------------

    /// Checks the whole document; `None` when something was wrong (already reported).
    fn graph(&mut self, doc: &DeTable<'_>, duplicated: &[String], origin: &Path) -> Option<Graph> {
        let file_dir = match origin.parent() {
            Some(parent) if !parent.as_os_str().is_empty() => parent.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let mut top = Entries::new(doc);
        // `base_dir` moves where relative paths point (read before the nodes use it):
        // `lidarflow profile` writes the graph it runs into its output folder and
        // points it back at the original file's folder.
        let base_dir = match top.take("base_dir") {
            None => file_dir,
            Some((_, value)) => match value.get_ref() {
                DeValue::String(dir) if !dir.is_empty() => file_dir.join(dir.as_ref()),
                _ => {
                    let found = self.found(value);
                    self.error(
                        value.span().start,
                        format!(
                            "`base_dir` must be a folder path (relative paths in the file are \
                             resolved against it), found {found}"
                        ),
                    );
                    file_dir
                }
            },
        };

        let name = match top.take("name") {
            None => {
                self.error(
                    0,
                    "missing top-level `name`: add e.g. `name = \"demo\"` (letters, digits, `_`, \
                     `-`; it prefixes the graph's shared-memory service names)"
                        .to_string(),
                );
                None
            }
            Some((_, value)) => self.graph_name(value),
        };
        let end_to_end_budget = match top.take("end_to_end_budget_ms") {
            Some((_, value)) => self.budget(value, "`end_to_end_budget_ms`"),
            None => None,
        };
        let hang_timeout = match top.take("hang_timeout_ms") {
            Some((_, value)) => self.hang_timeout(value, "`hang_timeout_ms`"),
            None => None,
        };
        let nodes_entry = top.take("nodes");
        let unknown: Vec<_> = top.unread().collect();
        for (key, _) in unknown {
            let word = key.get_ref().as_ref();
            let hint = hint(word, TOP_KEYS, "valid top-level keys are");
            self.error(
                key.span().start,
                format!("unknown top-level key `{word}`{hint}"),
            );
        }

        let mut raw = Vec::new();
        match nodes_entry {
            None => self.error(
                0,
                "the graph has no nodes: add at least one `[nodes.NAME]` table".to_string(),
            ),
            Some((key, value)) => match value.get_ref() {
                DeValue::Table(table) if table.is_empty() => self.error(
                    key.span().start,
                    "the graph has no nodes: add at least one `[nodes.NAME]` table".to_string(),
                ),
                DeValue::Table(table) if table.len() > MAX_NODES => {
                    // Refused before any node is checked: a graph this big is a mistake
                    // (or generated wrong), and checking it all would only take time.
                    let at = Entries::new(table)
                        .unread()
                        .nth(MAX_NODES)
                        .map_or(key.span().start, |(key, _)| key.span().start);
                    self.error(
                        at,
                        format!(
                            "the graph has {} nodes, more than the {MAX_NODES} a graph may have \
                             (MAX_NODES: one process and shared-memory services per node); \
                             this is node {}",
                            table.len(),
                            MAX_NODES + 1
                        ),
                    );
                }
                DeValue::Table(table) => {
                    for (key, value) in Entries::new(table).unread() {
                        let node = self.node(key, value, duplicated, &base_dir);
                        raw.push(node);
                    }
                }
                _ => {
                    let found = self.found(value);
                    self.error(
                        value.span().start,
                        format!("`nodes` must be a table of node tables (`[nodes.NAME]`), found {found}"),
                    );
                }
            },
        }
        if raw.len() > usize::from(NodeId::MAX) {
            self.error(
                0,
                format!(
                    "the graph has {} nodes; at most {} fit in a node id",
                    raw.len(),
                    NodeId::MAX
                ),
            );
        }

        self.edges(&mut raw);
        self.leaf_budgets(&raw);
        let name = name?;
        if !self.found.is_empty() {
            return None;
        }
        let hang_timeout = hang_timeout.unwrap_or(DEFAULT_HANG_TIMEOUT);
        Some(build(
            name,
            end_to_end_budget,
            hang_timeout,
            raw,
            origin,
            base_dir,
        ))
    }

    fn graph_name(&mut self, value: &Value<'_>) -> Option<String> {
        let found = self.found(value);
        let DeValue::String(name) = value.get_ref() else {
            self.error(
                value.span().start,
                format!("`name` must be a string, found {found}"),
            );
            return None;
        };
        match name_problem(name) {
            None => Some(name.to_string()),
            Some(problem) => {
                self.error(
                    value.span().start,
                    format!(
                        "graph name {} {problem} (it prefixes shared-memory service names)",
                        self.snippet(value.span())
                    ),
                );
                None
            }
        }
    }

    /// Reads one `[nodes.NAME]` table.
    fn node(
        &mut self,
        key: &Key<'_>,
        value: &Value<'_>,
        duplicated: &[String],
        base_dir: &Path,
    ) -> RawNode {
        let name = key.get_ref().to_string();
        let mut node = RawNode {
            name: name.clone(),
            kind: None,
            inputs: Vec::new(),
            budget: None,
            end_to_end_budget: None,
            restart: DEFAULT_RESTART,
            hang_timeout: None,
            buffer: DEFAULT_BUFFER,
        };
        if let Some(problem) = name_problem(&name) {
            self.error(
                key.span().start,
                format!("node name `{name}` {problem} (it goes into shared-memory service names)"),
            );
        }
        if duplicated.contains(&name) {
            return node; // reported with the duplicate; its merged table means nothing
        }
        let DeValue::Table(table) = value.get_ref() else {
            let found = self.found(value);
            self.error(
                value.span().start,
                format!("node `{name}` must be a table (`[nodes.{name}]`), found {found}"),
            );
            return node;
        };
        let at = format!("in node `{name}`");
        let mut entries = Entries::new(table);

        // kind
        let kinds: Vec<&str> = self.kinds.iter().map(|d| d.name).collect();
        let mut kind_name = None;
        match entries.take("kind") {
            None => self.error(
                key.span().start,
                format!(
                    "node `{name}` has no `kind`; add `kind = \"...\"` with one of {}",
                    list(&kinds)
                ),
            ),
            Some((_, value)) => match value.get_ref() {
                DeValue::String(kind) if kinds.contains(&kind.as_ref()) => {
                    kind_name = kinds.iter().copied().find(|k| *k == kind.as_ref());
                }
                DeValue::String(kind) => {
                    let hint = hint(kind, &kinds, "known kinds are");
                    self.error(
                        value.span().start,
                        format!("unknown node kind `{kind}` {at}{hint}"),
                    );
                }
                _ => {
                    let found = self.found(value);
                    self.error(
                        value.span().start,
                        format!(
                            "`kind` {at} must be a string naming the node kind ({}), found {found}",
                            list(&kinds)
                        ),
                    );
                }
            },
        }

        // common keys
        let input_entry = entries.take("input");
        if let Some((_, value)) = input_entry {
            match value.get_ref() {
                DeValue::String(input) => node.inputs.push(RawInput {
                    name: input.to_string(),
                    span: value.span(),
                    index: None,
                }),
                _ => {
                    let found = self.found(value);
                    self.error(
                        value.span().start,
                        format!(
                            "`input` {at} must be a string naming the node it reads, found {found}"
                        ),
                    );
                }
            }
        }
        let inputs_entry = entries.take("inputs");
        if let Some((inputs_key, value)) = inputs_entry {
            if let Some((input_key, _)) = input_entry {
                self.error(
                    input_key.span().start,
                    format!(
                        "node `{name}` sets both `input` and `inputs`; keep `inputs = [...]` \
                         naming every node it reads"
                    ),
                );
            }
            node.inputs.clear(); // `inputs` alone says what it reads
            self.inputs(&mut node, inputs_key, value, &at);
        }
        let reads = input_entry.is_some() || inputs_entry.is_some();
        if let Some((_, value)) = entries.take("budget_ms") {
            node.budget = self.budget(value, &format!("`budget_ms` {at}"));
        }
        if let Some((_, value)) = entries.take("end_to_end_budget_ms") {
            node.end_to_end_budget = self
                .budget(value, &format!("`end_to_end_budget_ms` {at}"))
                .map(|b| (b, value.span().start));
        }
        if let Some((_, value)) = entries.take("restart") {
            if let Some(restart) = self.restart(value, &at) {
                node.restart = restart;
            }
        }
        if let Some((_, value)) = entries.take("hang_timeout_ms") {
            node.hang_timeout = self.hang_timeout(value, &format!("`hang_timeout_ms` {at}"));
        }
        let buffer_entry = entries.take("buffer");
        if let Some((_, value)) = buffer_entry {
            let buffer = self.integer(
                value,
                &format!("`buffer` {at}"),
                1..=MAX_BUFFER as i128,
                "frames",
            );
            if let Some(buffer) = buffer.and_then(|b| usize::try_from(b).ok()) {
                node.buffer = buffer;
            }
        }

        // the kind's parameters
        let def = kind_name.and_then(|k| self.kinds.iter().find(|d| d.name == k));
        let (kind, kind_keys) = match def {
            Some(def) => {
                let mut table = NodeTable {
                    entries: &mut entries,
                    name: &name,
                    name_span: key.span(),
                    base_dir,
                    reads,
                };
                let params = (def.read)(self, &mut table);
                (params.map(|p| NodeKind::new(def.name, p)), (def.keys)())
            }
            None => (None, Vec::new()),
        };

        if let Some(def) = def {
            // A source takes no `input` or `buffer`: do not suggest them there. Parameters
            // too broken to build still get their unknown keys reported (often the
            // misspelt required one they were missing).
            let is_source = kind.as_ref().is_some_and(|k| k.consumes().is_none());
            let reads_several = kind.as_ref().is_some_and(NodeKind::reads_several);
            let valid: Vec<&str> = COMMON_KEYS
                .iter()
                .filter(|key| !(is_source && matches!(**key, "input" | "inputs" | "buffer")))
                .filter(|key| reads_several || **key != "inputs")
                .chain(&kind_keys)
                .copied()
                .collect();
            let unknown: Vec<_> = entries.unread().collect();
            for (key, _) in unknown {
                let word = key.get_ref().as_ref();
                let hint = hint(word, &valid, "valid keys are");
                self.error(
                    key.span().start,
                    format!(
                        "unknown key `{word}` in node `{name}` (kind {}){hint}",
                        def.name
                    ),
                );
            }
        }
        if let Some(kind) = &kind {
            let kind_name = kind.name();
            if kind.consumes().is_none() {
                for (input_key, _) in input_entry.iter().chain(&inputs_entry) {
                    let key = input_key.get_ref().as_ref();
                    self.error(
                        input_key.span().start,
                        format!(
                            "node `{name}` (kind {kind_name}) is a source and reads nothing; \
                             remove `{key}`"
                        ),
                    );
                }
                if let Some((buffer_key, _)) = buffer_entry {
                    self.error(
                        buffer_key.span().start,
                        format!(
                            "`buffer` sets a subscriber's depth, but node `{name}` (kind \
                             {kind_name}) is a source and subscribes to nothing; remove it"
                        ),
                    );
                }
            } else if !reads {
                let add = if kind.reads_several() {
                    "`inputs = [\"...\", \"...\"]` naming the nodes it reads from"
                } else {
                    "`input = \"...\"` naming the node it reads from"
                };
                self.error(
                    key.span().start,
                    format!("node `{name}` (kind {kind_name}) has no `input`; add {add}"),
                );
            } else if let Some((inputs_key, _)) = inputs_entry.filter(|_| !kind.reads_several()) {
                self.error(
                    inputs_key.span().start,
                    format!(
                        "node `{name}` (kind {kind_name}) reads one input; write `input = \"...\"` \
                         (a `merge` node reads several and joins them into one frame)"
                    ),
                );
            }
        }
        node.kind = kind;
        node
    }

    /// Reads `inputs = ["a", "b"]`: a non-empty array of distinct node names.
    fn inputs(&mut self, node: &mut RawNode, key: &Key<'_>, value: &Value<'_>, at: &str) {
        let DeValue::Array(items) = value.get_ref() else {
            let found = self.found(value);
            self.error(
                value.span().start,
                format!("`inputs` {at} must be an array of node names, found {found}"),
            );
            return;
        };
        if items.is_empty() {
            self.error(
                key.span().start,
                format!(
                    "`inputs` {at} is empty; name the nodes it reads, e.g. [\"front\", \"rear\"]"
                ),
            );
        }
        for (i, item) in items.iter().enumerate() {
            if i == MAX_INPUTS {
                self.error(
                    item.span().start,
                    format!(
                        "`inputs` {at} names {} nodes, more than the {MAX_INPUTS} a node may \
                         read (MAX_INPUTS); merge them in two stages",
                        items.len()
                    ),
                );
                break;
            }
            match item.get_ref() {
                DeValue::String(input) if node.inputs.iter().any(|i| i.name == **input) => {
                    self.error(
                        item.span().start,
                        format!("`inputs` {at} names `{input}` twice; name each node once"),
                    );
                }
                DeValue::String(input) => node.inputs.push(RawInput {
                    name: input.to_string(),
                    span: item.span(),
                    index: None,
                }),
                _ => {
                    let found = self.found(item);
                    self.error(
                        item.span().start,
                        format!("`inputs` {at} must list node names (strings), found {found}"),
                    );
                }
            }
        }
    }

    // ---- values -------------------------------------------------------------------------

    /// A positive, finite number of milliseconds, as a Duration.
    fn budget(&mut self, value: &Value<'_>, what: &str) -> Option<Duration> {
        let duration = number_of(value.get_ref())
            .filter(|ms| ms.is_finite() && *ms > 0.0 && *ms <= MAX_BUDGET_MS)
            .and_then(|ms| Duration::try_from_secs_f64(ms / 1000.0).ok())
            .filter(|duration| !duration.is_zero());
        if duration.is_none() {
            let found = self.found(value);
            self.error(
                value.span().start,
                format!(
                    "{what} must be a positive number of milliseconds, at most {MAX_BUDGET_MS} \
                     (an hour), found {found}"
                ),
            );
        }
        duration
    }

    /// A hang timeout: milliseconds above the nodes' stats interval, at most an hour.
    fn hang_timeout(&mut self, value: &Value<'_>, what: &str) -> Option<Duration> {
        let duration = number_of(value.get_ref())
            .filter(|ms| ms.is_finite() && *ms >= MIN_HANG_TIMEOUT_MS && *ms <= MAX_BUDGET_MS)
            .and_then(|ms| Duration::try_from_secs_f64(ms / 1000.0).ok());
        if duration.is_none() {
            let found = self.found(value);
            self.error(
                value.span().start,
                format!(
                    "{what} must be a number of milliseconds from {MIN_HANG_TIMEOUT_MS} to \
                     {MAX_BUDGET_MS} (longer than the nodes' 1 s stats interval), found {found}"
                ),
            );
        }
        duration
    }

    /// A finite number (integer or float) for which `ok` holds.
    pub fn number(
        &mut self,
        value: &Value<'_>,
        what: &str,
        expect: &str,
        ok: impl Fn(f64) -> bool,
    ) -> Option<f64> {
        let number = number_of(value.get_ref()).filter(|x| x.is_finite() && ok(*x));
        if number.is_none() {
            let found = self.found(value);
            self.error(
                value.span().start,
                format!("{what} must be {expect}, found {found}"),
            );
        }
        number
    }

    /// An integer within `range`; `unit` (may be empty) is named in the message.
    pub fn integer(
        &mut self,
        value: &Value<'_>,
        what: &str,
        range: RangeInclusive<i128>,
        unit: &str,
    ) -> Option<i128> {
        let integer = match value.get_ref() {
            DeValue::Integer(integer) => i128::from_str_radix(integer.as_str(), integer.radix())
                .ok()
                .filter(|i| range.contains(i)),
            _ => None,
        };
        if integer.is_none() {
            let found = self.found(value);
            let expect = integer_expectation(&range, unit);
            self.error(
                value.span().start,
                format!("{what} must be {expect}, found {found}"),
            );
        }
        integer
    }

    /// A non-empty path string, resolved against `base_dir`, within Linux's limits.
    pub fn path(&mut self, value: &Value<'_>, what: &str, base_dir: &Path) -> Option<PathBuf> {
        match value.get_ref() {
            DeValue::String(s) if !s.is_empty() => {
                let path = base_dir.join(s.as_ref());
                self.path_fits(value, what, &path).then_some(path)
            }
            _ => {
                let found = self.found(value);
                self.error(
                    value.span().start,
                    format!("{what} must be a file path, found {found}"),
                );
                None
            }
        }
    }

    /// True when `path` fits Linux's limits (PATH_MAX, NAME_MAX); else reports it at
    /// `value` (a 5 MB `dir` once made a node fail, restart and repeat it, 30 MB of
    /// messages in 6 s).
    pub fn path_fits(&mut self, value: &Value<'_>, what: &str, path: &Path) -> bool {
        let bytes = path.as_os_str().len();
        let longest = path
            .components()
            .map(|c| c.as_os_str().len())
            .max()
            .unwrap_or(0);
        if bytes < MAX_PATH_BYTES && longest <= MAX_PATH_COMPONENT_BYTES {
            return true;
        }
        let found = self.found(value);
        self.error(
            value.span().start,
            format!(
                "{what} is {bytes} bytes long, with a {longest}-byte name in it; a path has \
                 at most {} bytes and each name in it {MAX_PATH_COMPONENT_BYTES} (Linux's \
                 PATH_MAX and NAME_MAX), found {found}",
                MAX_PATH_BYTES - 1
            ),
        );
        false
    }

    /// A string key with a fixed set of values (and a default when absent).
    pub fn choice(
        &mut self,
        entries: &mut Entries<'_, '_>,
        key: &str,
        at: &str,
        values: &[&str],
        default: &str,
    ) -> String {
        let Some((_, v)) = entries.take(key) else {
            return default.to_string();
        };
        match v.get_ref() {
            DeValue::String(s) if values.contains(&s.as_ref()) => s.to_string(),
            DeValue::String(s) => {
                let hint = hint(s, values, "the choices are");
                self.error(v.span().start, format!("unknown `{key}` `{s}` {at}{hint}"));
                default.to_string()
            }
            _ => {
                let choices = values
                    .iter()
                    .map(|c| format!("\"{c}\""))
                    .collect::<Vec<_>>()
                    .join(", ");
                self.expected(v, &format!("`{key}` {at}"), &format!("one of {choices}"));
                default.to_string()
            }
        }
    }

    /// Reports `what` as not `expect` (a value of the wrong type or shape).
    pub fn expected(&mut self, value: &Value<'_>, what: &str, expect: &str) {
        let found = self.found(value);
        self.error(
            value.span().start,
            format!("{what} must be {expect}, found {found}"),
        );
    }

    fn restart(&mut self, value: &Value<'_>, at: &str) -> Option<RestartPolicy> {
        let policy = match value.get_ref() {
            DeValue::String(s) => match s.as_ref() {
                "always" => Some(RestartPolicy::Always),
                "on-failure" => Some(RestartPolicy::OnFailure),
                "never" => Some(RestartPolicy::Never),
                _ => None,
            },
            _ => None,
        };
        if policy.is_none() {
            let found = self.found(value);
            let hint = match value.get_ref() {
                DeValue::String(s) => closest(s, RESTART_VALUES)
                    .map_or(String::new(), |c| format!("; did you mean \"{c}\"?")),
                _ => String::new(),
            };
            self.error(
                value.span().start,
                format!(
                    "`restart` {at} must be one of \"always\", \"on-failure\", \"never\", \
                     found {found}{hint}"
                ),
            );
        }
        policy
    }

    // ---- edges --------------------------------------------------------------------------

    /// Resolves inputs, then checks cycles, chain depth, and the data along each edge.
    /// A node's own `end_to_end_budget_ms` bounds the path that ends at it, so it is
    /// refused on a node that feeds another (it would silently mean nothing there).
    fn leaf_budgets(&mut self, raw: &[RawNode]) {
        for (i, node) in raw.iter().enumerate() {
            let Some((_, at)) = node.end_to_end_budget else {
                continue;
            };
            if let Some(consumer) = raw.iter().find(|n| n.input_indices().any(|j| j == i)) {
                self.error(
                    at,
                    format!(
                        "`end_to_end_budget_ms` in node `{}` bounds the path that ends at a leaf, but `{}` \
                         reads this node; set it on the leaf, or set the graph's top-level \
                         `end_to_end_budget_ms`",
                        node.name, consumer.name
                    ),
                );
            }
        }
    }

    fn edges(&mut self, raw: &mut [RawNode]) {
        let index: HashMap<String, usize> = raw
            .iter()
            .enumerate()
            .map(|(i, node)| (node.name.clone(), i))
            .collect();
        let names: Vec<String> = raw.iter().map(|node| node.name.clone()).collect();
        for node in raw.iter_mut() {
            for input in &mut node.inputs {
                match index.get(&input.name) {
                    Some(&i) => input.index = Some(i),
                    None => {
                        let others: Vec<&str> = names
                            .iter()
                            .map(String::as_str)
                            .filter(|other| *other != node.name)
                            .collect();
                        let wanted = &input.name;
                        let hint = hint(wanted, &others, "the nodes are");
                        let message = format!(
                            "node `{}` reads `{wanted}`, but there is no node named `{wanted}`{hint}",
                            node.name
                        );
                        self.found.push((input.span.start, message));
                    }
                }
            }
        }
        let inputs: Vec<Vec<usize>> = raw
            .iter()
            .map(|node| node.input_indices().collect())
            .collect();

        let mut consumers = vec![0usize; raw.len()];
        for node in raw.iter() {
            for input in &node.inputs {
                let Some(up) = input.index else {
                    continue;
                };
                consumers[up] += 1;
                if consumers[up] == MAX_CONSUMERS + 1 {
                    let total = inputs.iter().filter(|i| i.contains(&up)).count();
                    let input_name = &input.name;
                    self.found.push((
                        input.span.start,
                        format!(
                            "`{input_name}` has {total} consumers, more than the {MAX_CONSUMERS} a \
                             node may feed (MAX_CONSUMERS: each one multiplies the frames the \
                             producer preallocates in shared memory); `{}` is consumer {}; read \
                             from a passthrough of `{input_name}` to fan out further",
                            node.name,
                            MAX_CONSUMERS + 1
                        ),
                    ));
                }
            }
        }

        for cycle in cycles(&inputs) {
            let first = cycle[0];
            let mut path: Vec<&str> = cycle.iter().map(|&i| raw[i].name.as_str()).collect();
            path.push(&raw[first].name);
            // The first node reads the last one: that entry closes the cycle.
            let at = raw[first].input_at(cycle.last().copied());
            self.error(
                at,
                format!(
                    "cycle: {} (each node reads the one before it); no frame ever enters a \
                     cycle, so one of them must read from a source or its chain instead",
                    path.join(" -> ")
                ),
            );
        }

        let depths = depths(&inputs);
        for (i, depth) in depths.iter().enumerate() {
            if *depth != Some(MAX_CHAIN_DEPTH + 1) {
                continue;
            }
            // The deepest way up: each step to the input with the longest chain.
            let mut chain = vec![raw[i].name.as_str()];
            let mut current = i;
            while let Some(up) = inputs[current].iter().copied().max_by_key(|&up| depths[up]) {
                chain.push(&raw[up].name);
                current = up;
            }
            chain.reverse();
            let deepest = inputs[i].iter().copied().max_by_key(|&up| depths[up]);
            self.error(
                raw[i].input_at(deepest),
                format!(
                    "chain too deep: {} has {} nodes, but a frame's header has room for \
                     {MAX_CHAIN_DEPTH} stage stamps (MAX_CHAIN_DEPTH)",
                    chain.join(" -> "),
                    MAX_CHAIN_DEPTH + 1
                ),
            );
        }

        for node in raw.iter() {
            let Some(kind) = &node.kind else {
                continue;
            };
            for input in &node.inputs {
                let Some(up) = input.index else {
                    continue;
                };
                let (Some(wanted), Some(input_kind)) = (kind.consumes(), &raw[up].kind) else {
                    continue;
                };
                let input_name = &input.name;
                let message = match input_kind.produces() {
                    None => format!(
                        "node `{}` reads `{input_name}`, but `{input_name}` (kind {}) publishes no \
                         data; read from a node that publishes {wanted}",
                        node.name,
                        input_kind.name()
                    ),
                    Some(produced) if produced != wanted => format!(
                        "node `{}` (kind {}) reads {wanted}, but `{input_name}` (kind {}) \
                         publishes {produced}",
                        node.name,
                        kind.name(),
                        input_kind.name()
                    ),
                    Some(_) => continue,
                };
                self.found.push((input.span.start, message));
            }
        }
    }
}

/// Assembles the checked nodes into a graph, in topological order.
fn build(
    name: String,
    end_to_end_budget: Option<Duration>,
    hang_timeout: Duration,
    raw: Vec<RawNode>,
    origin: &Path,
    base_dir: PathBuf,
) -> Graph {
    let inputs: Vec<Vec<usize>> = raw
        .iter()
        .map(|node| node.input_indices().collect())
        .collect();
    let order = topological_order(&inputs);
    let mut id_of = vec![0; raw.len()];
    for (id, &i) in order.iter().enumerate() {
        // The node count was checked against NodeId::MAX.
        id_of[i] = NodeId::try_from(id).unwrap_or(NodeId::MAX);
    }
    let mut slots: Vec<Option<RawNode>> = raw.into_iter().map(Some).collect();
    let mut nodes: Vec<Node> = Vec::with_capacity(order.len());
    for &i in &order {
        let Some(node) = slots[i].take() else {
            continue;
        };
        let inputs: Vec<NodeId> = node.input_indices().map(|j| id_of[j]).collect();
        let Some(kind) = node.kind else {
            continue; // unreachable: a node without a kind was reported
        };
        // A stage writes at most what it reads: one input's frame size, or, for a
        // merge, the sum of its inputs' (it concatenates them).
        let max_points = match kind.params().frame_capacity() {
            Some(capacity) => capacity,
            None => inputs
                .iter()
                .filter_map(|&input| nodes.get(usize::from(input)))
                .map(|input| input.max_points)
                .fold(0usize, usize::saturating_add),
        };
        nodes.push(Node {
            id: id_of[i],
            name: node.name,
            kind,
            inputs,
            budget: node.budget,
            end_to_end_budget: node.end_to_end_budget.map(|(b, _)| b),
            restart: node.restart,
            hang_timeout: node.hang_timeout.unwrap_or(hang_timeout),
            buffer: node.buffer,
            max_points,
        });
    }
    Graph {
        name,
        end_to_end_budget,
        hang_timeout,
        nodes,
        file: origin.to_path_buf(),
        base_dir,
    }
}

/// Why `name` is not a valid graph or node name, if it is not.
pub fn name_problem(name: &str) -> Option<String> {
    if name.is_empty() {
        Some("is empty".to_string())
    } else if !name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        Some("may contain only ASCII letters, digits, `_` and `-`".to_string())
    } else if name.len() > MAX_NAME_LEN {
        Some(format!(
            "is {} characters long; at most {MAX_NAME_LEN} are allowed",
            name.len()
        ))
    } else {
        None
    }
}

/// An integer or float value as f64 (NaN and infinities included).
pub fn number_of(value: &DeValue<'_>) -> Option<f64> {
    match value {
        DeValue::Integer(integer) => i128::from_str_radix(integer.as_str(), integer.radix())
            .ok()
            .map(|i| i as f64),
        DeValue::Float(float) => float.as_str().parse().ok(),
        _ => None,
    }
}

/// "at top level", "in node `x`", "in table `a.b`".
fn place(path: &[String]) -> String {
    match path {
        [] => "at top level".to_string(),
        [nodes, node] if nodes == "nodes" => format!("in node `{node}`"),
        _ => format!("in table `{}`", path.join(".")),
    }
}

/// Start offsets of the `[table]` and `[[array]]` headers in a document.
fn header_starts(text: &str, table: &DeTable<'_>, out: &mut Vec<usize>) {
    for (_, value) in table.iter() {
        match value.get_ref() {
            DeValue::Table(inner) => {
                if text.as_bytes().get(value.span().start) == Some(&b'[') {
                    out.push(value.span().start);
                }
                header_starts(text, inner, out);
            }
            DeValue::Array(array) => {
                for element in array.iter() {
                    if let DeValue::Table(inner) = element.get_ref() {
                        if text.as_bytes().get(element.span().start) == Some(&b'[') {
                            out.push(element.span().start);
                        }
                        header_starts(text, inner, out);
                    }
                }
            }
            _ => {}
        }
    }
}

/// Every key in a document: (path of its table, key, start offset).
fn key_definitions(
    table: &DeTable<'_>,
    path: &mut Vec<String>,
    out: &mut Vec<(Vec<String>, String, usize)>,
) {
    for (key, value) in table.iter() {
        out.push((path.clone(), key.get_ref().to_string(), key.span().start));
        if let DeValue::Table(inner) = value.get_ref() {
            path.push(key.get_ref().to_string());
            key_definitions(inner, path, out);
            path.pop();
        }
    }
}

/// The cycles among the nodes (`inputs[i]` = the nodes `i` reads), one per input edge
/// that closes a loop in a depth-first walk up the inputs. Each cycle lists its nodes in
/// data-flow order (each reads the one before), starting at its lowest index; cycles are
/// in order of that index.
fn cycles(inputs: &[Vec<usize>]) -> Vec<Vec<usize>> {
    const UNSEEN: u8 = 0;
    const ON_PATH: u8 = 1;
    const DONE: u8 = 2;
    let mut state = vec![UNSEEN; inputs.len()];
    let mut found: Vec<Vec<usize>> = Vec::new();
    for start in 0..inputs.len() {
        if state[start] != UNSEEN {
            continue;
        }
        // The walk: each node on the path with the next of its inputs to follow.
        let mut path: Vec<(usize, usize)> = vec![(start, 0)];
        state[start] = ON_PATH;
        while let Some(&mut (i, ref mut next)) = path.last_mut() {
            let Some(&up) = inputs[i].get(*next) else {
                state[i] = DONE;
                path.pop();
                continue;
            };
            *next += 1;
            match state[up] {
                UNSEEN => {
                    state[up] = ON_PATH;
                    path.push((up, 0));
                }
                ON_PATH => {
                    // The path ends with the cycle, in input order: up, ..., i.
                    let Some(at) = path.iter().position(|&(p, _)| p == up) else {
                        continue;
                    };
                    let mut cycle: Vec<usize> = path[at..].iter().map(|&(p, _)| p).collect();
                    cycle.reverse(); // data-flow order
                    let lowest = (0..cycle.len()).min_by_key(|&k| cycle[k]).unwrap_or(0);
                    cycle.rotate_left(lowest);
                    found.push(cycle);
                }
                _ => {}
            }
        }
    }
    found.sort_by_key(|cycle| cycle[0]);
    found
}

/// Each node's place in its longest chain from a source (a source is 1); `None` for
/// nodes in or fed by a cycle.
fn depths(inputs: &[Vec<usize>]) -> Vec<Option<usize>> {
    let mut depth: Vec<Option<usize>> = vec![None; inputs.len()];
    for i in topological_order(inputs) {
        let deepest_input = inputs[i].iter().filter_map(|&up| depth[up]).max();
        depth[i] = Some(deepest_input.unwrap_or(0) + 1);
    }
    depth
}

/// Nodes sorted so that every node comes after its inputs; among nodes whose inputs are
/// placed, the one earliest in the file goes first. Nodes in or fed by a cycle are left
/// out (a graph with a cycle is refused before this).
fn topological_order(inputs: &[Vec<usize>]) -> Vec<usize> {
    let n = inputs.len();
    let mut placed = vec![false; n];
    let mut order = Vec::with_capacity(n);
    while let Some(next) = (0..n).find(|&i| !placed[i] && inputs[i].iter().all(|&up| placed[up])) {
        placed[next] = true;
        order.push(next);
    }
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `inputs` of nodes that read at most one.
    fn one(inputs: &[Option<usize>]) -> Vec<Vec<usize>> {
        inputs.iter().map(|i| i.iter().copied().collect()).collect()
    }

    #[test]
    fn topological_order_puts_inputs_first_and_keeps_file_order() {
        // 0 reads 2, 1 reads 0, 2 is a source, 3 is a source, 4 reads 3.
        let inputs = one(&[Some(2), Some(0), None, None, Some(3)]);
        assert_eq!(topological_order(&inputs), vec![2, 0, 1, 3, 4]);
        // Already ordered: unchanged.
        assert_eq!(
            topological_order(&one(&[None, Some(0), Some(1)])),
            vec![0, 1, 2]
        );
        // Two sources with a consumer of the second listed before the first source.
        assert_eq!(
            topological_order(&one(&[Some(2), None, None])),
            vec![1, 2, 0]
        );
        // A merge listed first waits for both of its inputs.
        assert_eq!(
            topological_order(&[vec![1, 2], vec![], vec![1]]),
            vec![1, 2, 0]
        );
    }

    #[test]
    fn topological_order_leaves_out_cycles() {
        assert_eq!(
            topological_order(&one(&[None, Some(2), Some(1), Some(0)])),
            vec![0, 3]
        );
        // A merge fed by a cycle is left out with it.
        assert_eq!(
            topological_order(&[vec![], vec![2], vec![1], vec![0, 2]]),
            vec![0]
        );
    }

    #[test]
    fn cycles_are_found_in_data_flow_order() {
        // 0 <- 1 <- 2 <- 0: 0 reads 2, 2 reads 1, 1 reads 0, so data flows 0 -> 1 -> 2 -> 0.
        assert_eq!(
            cycles(&one(&[Some(2), Some(0), Some(1)])),
            vec![vec![0, 1, 2]]
        );
        // A self-loop, and a node fed by a cycle that is not in it.
        assert_eq!(cycles(&one(&[Some(0), Some(0), None])), vec![vec![0]]);
        // Two separate cycles, and an acyclic chain.
        let inputs = one(&[None, Some(0), Some(3), Some(2), Some(5), Some(4)]);
        assert_eq!(cycles(&inputs), vec![vec![2, 3], vec![4, 5]]);
        assert!(cycles(&one(&[None, Some(0), Some(1)])).is_empty());
    }

    #[test]
    fn a_diamond_is_no_cycle_but_a_loop_through_a_merge_is() {
        // 0 -> 1, 0 -> 2, merge 3 reads both: two paths, no cycle.
        assert!(cycles(&[vec![], vec![0], vec![0], vec![1, 2]]).is_empty());
        // Merge 1 reads the source 0 and node 2, which reads the merge.
        assert_eq!(cycles(&[vec![], vec![0, 2], vec![1]]), vec![vec![1, 2]]);
    }

    #[test]
    fn depths_count_nodes_from_the_source() {
        assert_eq!(
            depths(&one(&[Some(1), None, Some(0), Some(1)])),
            vec![Some(2), Some(1), Some(3), Some(2)]
        );
        assert_eq!(
            depths(&one(&[Some(1), Some(0), Some(0)])),
            vec![None, None, None]
        );
        // A merge is one deeper than its deepest input.
        assert_eq!(
            depths(&[vec![], vec![0], vec![], vec![1, 2]]),
            vec![Some(1), Some(2), Some(1), Some(3)]
        );
    }

    #[test]
    fn names_are_checked() {
        assert_eq!(name_problem("lidar_front-2"), None);
        assert!(name_problem("").is_some());
        assert!(name_problem("my node").is_some());
        assert!(name_problem("a.b").is_some());
        assert!(name_problem("é").is_some());
        assert_eq!(name_problem(&"a".repeat(MAX_NAME_LEN)), None);
        assert!(name_problem(&"a".repeat(MAX_NAME_LEN + 1)).is_some());
    }

    #[test]
    fn numbers_read_integers_and_floats() {
        let doc = DeTable::parse("a = 1_000\nb = 0x10\nc = -2.5\nd = nan\ne = \"1\"\n")
            .map(Spanned::into_inner)
            .unwrap_or_default();
        let get = |key: &str| doc.get(key).and_then(|v| number_of(v.get_ref()));
        assert_eq!(get("a"), Some(1000.0));
        assert_eq!(get("b"), Some(16.0));
        assert_eq!(get("c"), Some(-2.5));
        assert!(get("d").is_some_and(f64::is_nan));
        assert_eq!(get("e"), None);
    }
}
