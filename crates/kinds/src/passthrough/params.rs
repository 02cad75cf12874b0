//! `kind = "passthrough"`: busy work and sleep per frame, a stand-in for real stages.

use std::sync::Arc;

use lidarflow_graph::read::{Checker, DataKind, Entries, KindDef, KindParams, NodeTable};

use crate::read::Reader;

/// Upper bound of a passthrough's `work_ms` and `sleep_ms`: an hour, the longest budget
/// and hang timeout; a longer stage is hung by any measure.
pub const MAX_STAGE_DELAY_MS: f64 = 3_600_000.0;

/// Default `work_ms`: no busy work, so a passthrough only measures the transport.
pub const DEFAULT_WORK_MS: f64 = 0.0;

/// Parameters of a `passthrough` node.
#[derive(Debug, Clone, PartialEq)]
pub struct PassthroughParams {
    /// Busy-wait this long per frame, milliseconds (>= 0): a stand-in for real work, used
    /// by tests and demos to provoke budget misses.
    pub work_ms: f64,
    /// Then sleep this long per frame, milliseconds (>= 0): a slow stage that leaves the
    /// CPU free, like one waiting on a GPU or a disk.
    pub sleep_ms: f64,
}

impl Default for PassthroughParams {
    fn default() -> Self {
        PassthroughParams {
            work_ms: DEFAULT_WORK_MS,
            sleep_ms: 0.0,
        }
    }
}

impl Reader<'_, '_> {
    pub(crate) fn passthrough(
        &mut self,
        entries: &mut Entries<'_, '_>,
        at: &str,
    ) -> PassthroughParams {
        let mut params = PassthroughParams::default();
        for (key, field) in [
            ("work_ms", &mut params.work_ms),
            ("sleep_ms", &mut params.sleep_ms),
        ] {
            if let Some((_, value)) = entries.take(key) {
                let ms = self.number(
                    value,
                    &format!("`{key}` {at}"),
                    &format!("a number of milliseconds from 0 to {MAX_STAGE_DELAY_MS} (an hour)"),
                    |ms| (0.0..=MAX_STAGE_DELAY_MS).contains(&ms),
                );
                if let Some(ms) = ms {
                    *field = ms;
                }
            }
        }
        params
    }
}

/// The `passthrough` kind, for the registry.
pub const KIND: KindDef = KindDef {
    name: "passthrough",
    keys: PASSTHROUGH_KEYS,
    read,
};

fn read(c: &mut Checker<'_>, t: &mut NodeTable<'_, '_, '_>) -> Option<Arc<dyn KindParams>> {
    Some(Arc::new(Reader(c).passthrough(t.entries, &t.at())))
}

impl KindParams for PassthroughParams {
    fn consumes(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn produces(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn describe(&self) -> Vec<(&'static str, String)> {
        describe(self)
    }
}

/// Every key a `passthrough` node may have besides the common ones.
pub const PASSTHROUGH_KEYS: &[&str] = &["work_ms", "sleep_ms"];

/// `key = value` pairs for `lidarflow check`.
fn describe(p: &PassthroughParams) -> Vec<(&'static str, String)> {
    vec![
        ("work_ms", p.work_ms.to_string()),
        ("sleep_ms", p.sleep_ms.to_string()),
    ]
}
