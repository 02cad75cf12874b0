//! `kind = "merge"`: several inputs' latest frames joined into one, with a sync policy.

use lidarflow_graph::read::{fields, Check, DataKind, Kind, KindDef, KindParams};
use serde::Deserialize;

/// Default `window_ms`: two sweeps whose times differ by more belong to different
/// moments. Half the 100 ms period of a 10 Hz sensor: sweeps of two free-running 10 Hz
/// sensors are at most 50 ms from one of the other's, so each finds its partner.
pub const DEFAULT_WINDOW_MS: f64 = 50.0;

/// Default `timeout_ms`: how long a set waits for its late inputs after its first frame
/// came in. One 10 Hz period: a sensor that sent nothing in a whole period after
/// another did is late, not out of phase.
pub const DEFAULT_TIMEOUT_MS: f64 = 100.0;

/// Default `max_age_ms`: an input frame older than this when it arrives (its source
/// completed it that long ago, a stalled hop) is dropped, not merged with fresh ones.
pub const DEFAULT_MAX_AGE_MS: f64 = 500.0;

/// The longest `window_ms`, `timeout_ms` or `max_age_ms`: a minute; beyond that no
/// robot would still call the frames "now".
pub const MAX_SYNC_MS: f64 = 60_000.0;

/// Which time the window compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SyncClock {
    /// The sweeps' sensor times (the end of each sweep): right when the sensors share a
    /// clock (PTP, or a replay of one capture).
    Sensor,
    /// When each frame was complete at its source (the host's monotonic clock): for
    /// sensors whose clocks are not synchronised.
    Arrival,
}

impl SyncClock {
    /// The spelling in a graph file.
    pub fn as_str(self) -> &'static str {
        match self {
            SyncClock::Sensor => "sensor",
            SyncClock::Arrival => "arrival",
        }
    }
}

/// Parameters of a `merge` node (its `inputs` are the graph's).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MergeParams {
    /// Frames whose times differ by at most this are merged into one, milliseconds.
    pub window_ms: f64,
    /// A set goes out this long after its first frame arrived, with whatever inputs are
    /// in by then (flagged incomplete), milliseconds.
    pub timeout_ms: f64,
    /// Input frames older than this on arrival are dropped (counted), milliseconds.
    pub max_age_ms: f64,
    /// The time `window_ms` compares: `"sensor"` (sweep times) or `"arrival"`.
    pub clock: SyncClock,
}

impl Default for MergeParams {
    fn default() -> Self {
        MergeParams {
            window_ms: DEFAULT_WINDOW_MS,
            timeout_ms: DEFAULT_TIMEOUT_MS,
            max_age_ms: DEFAULT_MAX_AGE_MS,
            clock: SyncClock::Sensor,
        }
    }
}

/// The `merge` kind, for the registry.
pub const KIND: KindDef = KindDef::of::<MergeParams>();

impl Kind for MergeParams {
    const NAME: &'static str = "merge";
    fn keys() -> Vec<&'static str> {
        fields::<MergeParams>()
    }
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        let p: MergeParams = t.read()?;
        let expect = format!("a number of milliseconds above 0, at most {MAX_SYNC_MS} (a minute)");
        let ok = |ms| ms > 0.0 && ms <= MAX_SYNC_MS;
        t.number("window_ms", p.window_ms, &expect, ok);
        t.number("timeout_ms", p.timeout_ms, &expect, ok);
        t.number("max_age_ms", p.max_age_ms, &expect, ok);
        if p.max_age_ms.is_finite() && p.max_age_ms < p.timeout_ms {
            t.error_at(
                "max_age_ms",
                format!(
                    "`max_age_ms` ({}) is below `timeout_ms` ({}) {}: a frame that waited for a \
                     late input would then be too old to send; raise `max_age_ms`",
                    p.max_age_ms,
                    p.timeout_ms,
                    t.at()
                ),
            );
        }
        Some(p)
    }
}

impl KindParams for MergeParams {
    fn consumes(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn produces(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn reads_several(&self) -> bool {
        true
    }
    fn describe(&self) -> Vec<(&'static str, String)> {
        vec![
            ("window_ms", self.window_ms.to_string()),
            ("timeout_ms", self.timeout_ms.to_string()),
            ("max_age_ms", self.max_age_ms.to_string()),
            ("clock", self.clock.as_str().to_string()),
        ]
    }
}
