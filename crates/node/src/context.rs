//! [`Context`]: what every running stage has at hand.

use std::time::Duration;

use lidarflow_bus::{open_node, FramePublisher, OpenError, ReadyListener, StatsPublisher};
use lidarflow_profile::clock::monotonic_ns;
use lidarflow_profile::{MissNotice, StageRecorder};
use nix::sys::resource::{getrusage, UsageWho};

use crate::NodeSpec;

/// How often a node sends its stats (the launcher's table refreshes at this pace).
pub const STATS_INTERVAL_NS: u64 = 1_000_000_000;

/// Longest a node sleeps before checking for a stop request, so `run` stops within its 2 s.
pub const WAKE_CHECK: Duration = Duration::from_millis(100);

/// How long a producer in a live graph waits at start for its consumers to connect
/// before it sends anyway. Without the wait the first frames of a run could be lost to
/// consumers still starting (a recording beginning at frame 1 or 2 on a loaded
/// machine); a restarted producer wakes its idle consumers, which answer at once. A
/// consumer that never comes up (one crash-looping at start) costs the others this
/// much of the sensor's first data, so it is kept to 1 s: consumers start in tens of
/// milliseconds, a few hundred on a loaded 2-core machine.
pub const LIVE_START_WAIT: Duration = Duration::from_secs(1);

/// A running node: its place in the graph, its iceoryx2 node, its stats.
///
/// Stages record every frame through it ([`Self::frame_done`], [`Self::frame_failed`]):
/// that is what the launcher's table, `profile` and `list` show, and what its hang
/// detection watches.
pub struct Context {
    /// Where the node sits in its graph.
    pub spec: NodeSpec,
    /// The iceoryx2 node all ports hang from.
    pub bus: lidarflow_bus::Node,
    /// Latency and counters of this node.
    pub recorder: StageRecorder,
    stats: StatsPublisher,
    next_stats_ns: u64,
    error_log: RateLimit,
    /// One limiter per call site of [`Self::log_limited`], so "N more like it" counts
    /// only lines of the same kind (one shared limiter once said "261830 more" of
    /// kernel drops that were refused packets).
    note_logs: Vec<(&'static std::panic::Location<'static>, RateLimit)>,
    /// See [`Self::received_ns`]; set by the consumer loop (side-topic addition below).
    pub(crate) received_ns: u64,
}

impl Context {
    /// Opens the node's iceoryx2 node and stats topic.
    pub fn open(spec: NodeSpec) -> Result<Self, OpenError> {
        let bus = open_node(spec.graph(), spec.name(), true)?;
        let stats = StatsPublisher::create(&bus, &spec.topic)?;
        let now = monotonic_ns();
        let recorder = StageRecorder::new(
            u32::from(spec.id),
            std::process::id(),
            spec.budget_ns,
            spec.end_to_end_budget_ns,
            now,
        );
        Ok(Self {
            spec,
            bus,
            recorder,
            stats,
            next_stats_ns: now + STATS_INTERVAL_NS,
            error_log: RateLimit::default(),
            note_logs: Vec::new(),
            received_ns: 0,
        })
    }

    /// The node's name in its graph.
    pub fn name(&self) -> &str {
        self.spec.name()
    }

    /// The output publisher of this node (for kinds that produce data).
    ///
    /// A frame sent before a consumer has connected reaches nobody: so the publisher is
    /// returned only once each of the node's consumers has said it is connected (the
    /// [`lidarflow_bus::ReadyListener`] handshake; the chain starts from its sinks up,
    /// since each node subscribes after creating its own publisher). In a batch replay
    /// (`speed = "max"`) every frame must reach every node, so it waits as long as it
    /// takes; a live graph waits at most [`LIVE_START_WAIT`], so a consumer that never
    /// comes up cannot hold the sensor's data back.
    pub fn publisher(&self) -> Result<FramePublisher, OpenError> {
        let spec = &self.spec.topic;
        // The listener exists before the publisher, so a consumer that sees the
        // publisher can always be heard.
        let mut ready = ReadyListener::create(&self.bus, spec)?;
        let publisher = FramePublisher::create(&self.bus, spec, u32::from(self.spec.id))?;
        let consumers = spec.consumers;
        let batch = spec.lossless;
        let since = monotonic_ns();
        let mut said = false;
        let mut next_wake_ns = since;
        while ready.wait(Duration::from_millis(5)) < consumers && !self.stopping() {
            // Consumers already waiting (this producer restarted) look when woken; ones
            // still starting look by themselves once subscribed.
            if monotonic_ns() >= next_wake_ns {
                publisher.wake_subscribers();
                next_wake_ns = monotonic_ns() + 50_000_000;
            }
            let waited = Duration::from_nanos(monotonic_ns() - since);
            if !batch && waited >= LIVE_START_WAIT {
                tracing::warn!(
                    "[{}] starting with {} of its {consumers} consumer(s) connected after {} ms: frames sent before the others connect reach only the connected ones",
                    self.name(),
                    ready.wait(Duration::ZERO),
                    waited.as_millis()
                );
                break;
            }
            if batch && !said && waited > Duration::from_secs(5) {
                tracing::info!(
                    "[{}] waiting for its {consumers} consumer(s) to connect before replaying",
                    self.name()
                );
                said = true;
            }
        }
        publisher.connect();
        Ok(publisher)
    }

    /// True once SIGINT or SIGTERM has arrived (see [`crate::stop`]).
    pub fn stopping(&self) -> bool {
        crate::stop::requested()
    }

    /// Sleeps up to `duration`; false when a stop request ended (or precedes) the sleep.
    pub fn nap(&self, duration: Duration) -> bool {
        !crate::stop::wait(duration)
    }

    /// A source under `run` whose input has ended stays up until the launcher stops
    /// the graph: its consumers map a publisher's shared memory when they first read
    /// from it, so a source that exited right after its last (or only) frame could take
    /// that frame with it. The stats say it ended, which is what the launcher waits for.
    pub fn linger(&mut self) {
        self.recorder.source_ended();
        self.send_stats(monotonic_ns());
        self.next_stats_ns = monotonic_ns() + STATS_INTERVAL_NS;
        while !self.stopping() {
            let now = monotonic_ns();
            self.tick(now);
            let nap = self
                .until_tick(now)
                .clamp(Duration::from_millis(1), WAKE_CHECK);
            if !self.nap(nap) {
                break;
            }
        }
    }

    /// Records a finished frame and logs (rate-limited) when it missed the budget.
    pub fn frame_done(&mut self, received_ns: u64, done_ns: u64, source_complete_ns: u64) {
        let age_ns = done_ns.saturating_sub(source_complete_ns);
        if let Some(notice) = self.recorder.frame_done(received_ns, done_ns, age_ns) {
            self.log_miss(notice);
        }
        // A consumer drains its queue in one go (in a batch replay, as long as its input
        // keeps it full): send stats from here too, or the launcher would think it hung.
        self.tick(done_ns);
    }

    /// Counts and logs (rate-limited) a frame the node could not handle.
    pub fn frame_failed(&mut self, what: &dyn std::fmt::Display) {
        self.recorder.error();
        self.tick(monotonic_ns());
        if let Some(suppressed) = self.error_log.due(monotonic_ns()) {
            tracing::warn!(
                "[{}] {what}{}",
                self.name(),
                if suppressed > 0 {
                    format!(" ({suppressed} more errors since the last report)")
                } else {
                    String::new()
                }
            );
        }
    }

    /// Logs a line about the input (refused packets, oversized frames), at most one per
    /// 5 s per call site, saying how many lines of that site were held back.
    #[track_caller]
    pub fn log_limited(&mut self, what: &dyn std::fmt::Display) {
        let site = std::panic::Location::caller();
        let index = match self.note_logs.iter().position(|(s, _)| *s == site) {
            Some(index) => index,
            None => {
                self.note_logs.push((site, RateLimit::default()));
                self.note_logs.len() - 1
            }
        };
        if let Some(suppressed) = self.note_logs[index].1.due(monotonic_ns()) {
            if suppressed > 0 {
                tracing::warn!(
                    "[{}] {what} (and {suppressed} more like it since the last such line)",
                    self.name()
                );
            } else {
                tracing::warn!("[{}] {what}", self.name());
            }
        }
    }

    /// Sends the stats interval if one is due (or its per-frame records are full);
    /// call on every wake-up.
    pub fn tick(&mut self, now_ns: u64) {
        if now_ns >= self.next_stats_ns || self.recorder.records_full() {
            self.send_stats(now_ns);
            self.next_stats_ns = now_ns + STATS_INTERVAL_NS;
        }
    }

    /// Nanoseconds until the next stats interval is due.
    pub fn until_tick(&self, now_ns: u64) -> Duration {
        Duration::from_nanos(self.next_stats_ns.saturating_sub(now_ns))
    }

    /// Sends the stats of the interval so far (the last, partial one at exit, so the
    /// launcher's summary counts every frame).
    pub fn send_stats(&mut self, now_ns: u64) {
        if let Ok(usage) = getrusage(UsageWho::RUSAGE_SELF) {
            let ns = |t: nix::sys::time::TimeVal| {
                (t.tv_sec().max(0) as u64) * 1_000_000_000 + (t.tv_usec().max(0) as u64) * 1_000
            };
            let cpu_ns = ns(usage.user_time()) + ns(usage.system_time());
            // Linux reports ru_maxrss in kilobytes.
            self.recorder
                .process_usage(cpu_ns, usage.max_rss().max(0) as u64);
        }
        match self.recorder.take_interval(now_ns) {
            Ok((header, payload)) => {
                if let Err(e) = self.stats.publish(&header, payload) {
                    tracing::warn!("[{}] cannot send stats: {e}", self.name());
                }
            }
            Err(e) => tracing::warn!("[{}] {e}", self.name()),
        }
    }

    fn log_miss(&self, notice: MissNotice) {
        tracing::warn!(
            "[{}] {} frame(s) over the {:.2} ms budget (worst {:.2} ms)",
            self.name(),
            notice.misses,
            notice.budget_ms,
            notice.worst_ms
        );
    }
}

// SDK addition for stages that publish a side topic (a clusterer's boxes, a mapper's
// poses) beside their points: the input frame's receive time, to stamp it with.
impl Context {
    /// The input frame's receive time (monotonic ns; 0 before one): stamps a side topic's frame as its points.
    pub fn received_ns(&self) -> u64 {
        self.received_ns
    }
}

impl AsMut<Context> for Context {
    fn as_mut(&mut self) -> &mut Context {
        self
    }
}

/// A log limiter: lets one line through per interval and counts the rest.
#[derive(Default)]
struct RateLimit {
    last_ns: Option<u64>,
    suppressed: u64,
}

impl RateLimit {
    /// At most one line per this many nanoseconds (5 s).
    const INTERVAL_NS: u64 = 5_000_000_000;

    /// Some(lines suppressed since the last one) when a line may be written now.
    fn due(&mut self, now_ns: u64) -> Option<u64> {
        if self
            .last_ns
            .is_some_and(|last| now_ns.saturating_sub(last) < Self::INTERVAL_NS)
        {
            self.suppressed += 1;
            return None;
        }
        self.last_ns = Some(now_ns);
        Some(std::mem::take(&mut self.suppressed))
    }
}

/// When `run` started this process, asks the kernel to send SIGTERM when the launcher
/// dies (so no node outlives it), and refuses to start if it is already gone.
///
/// Under a `--prefix` that forks (`perf record`, `strace -f`) the parent is that
/// program, not the launcher: the signal then comes when the prefix's process dies,
/// and the launcher need only be alive.
pub fn die_with_launcher() -> Result<(), String> {
    let Ok(parent) = std::env::var(crate::PARENT_PID_ENV) else {
        return Ok(());
    };
    nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM)
        .map_err(|e| format!("cannot set the parent-death signal: {e}"))?;
    let launcher = parent.parse::<i32>().ok();
    if launcher == Some(nix::unistd::getppid().as_raw()) {
        return Ok(());
    }
    let prefixed = std::env::var_os(crate::PREFIX_ENV).is_some();
    let alive = launcher
        .is_some_and(|pid| nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), None).is_ok());
    if prefixed && alive && nix::unistd::getppid().as_raw() != 1 {
        return Ok(());
    }
    Err(format!("the launcher (pid {parent}) is gone; not starting"))
}
