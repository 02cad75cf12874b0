//! `kind = "passthrough"`: busy work and sleep per frame, a stand-in for real stages.

use lidarflow_graph::read::{fields, Check, DataKind, Kind, KindDef, KindParams};
use serde::Deserialize;

/// Upper bound of a passthrough's `work_ms` and `sleep_ms`: an hour, the longest budget
/// and hang timeout; a longer stage is hung by any measure.
pub const MAX_STAGE_DELAY_MS: f64 = 3_600_000.0;

/// Default `work_ms`: no busy work, so a passthrough only measures the transport.
pub const DEFAULT_WORK_MS: f64 = 0.0;

/// Parameters of a `passthrough` node.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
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

/// The `passthrough` kind, for the registry.
pub const KIND: KindDef = KindDef::of::<PassthroughParams>();

impl Kind for PassthroughParams {
    const NAME: &'static str = "passthrough";
    fn keys() -> Vec<&'static str> {
        fields::<PassthroughParams>()
    }
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        let p: PassthroughParams = t.read()?;
        let expect = format!("a number of milliseconds from 0 to {MAX_STAGE_DELAY_MS} (an hour)");
        let ok = |ms| (0.0..=MAX_STAGE_DELAY_MS).contains(&ms);
        t.number("work_ms", p.work_ms, &expect, ok);
        t.number("sleep_ms", p.sleep_ms, &expect, ok);
        Some(p)
    }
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

/// `key = value` pairs for `lidarflow check`.
fn describe(p: &PassthroughParams) -> Vec<(&'static str, String)> {
    vec![
        ("work_ms", p.work_ms.to_string()),
        ("sleep_ms", p.sleep_ms.to_string()),
    ]
}
