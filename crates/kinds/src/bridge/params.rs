//! `kind = "bridge_out"` and `kind = "bridge_in"`: the Zenoh endpoint both ends (and
//! `ros2`) open, the remote graph and node, the clock.

use lidarflow_graph::read::{
    fields, hint, name_problem, Check, DataKind, Kind, KindDef, KindParams,
};
use serde::de::IgnoredAny;
use serde::Deserialize;
use toml::de::DeValue;

/// How a node's Zenoh session reaches the others.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ZenohEndpoint {
    /// `peer` (talks to other peers directly, as rmw_zenoh's nodes do) or `client`
    /// (everything through the router it connects to).
    pub mode: ZenohMode,
    /// Locators to connect to, e.g. `tcp/10.0.0.1:7450`.
    pub connect: Vec<String>,
    /// Locators to listen on, e.g. `tcp/0.0.0.0:7450`.
    pub listen: Vec<String>,
}

/// A Zenoh session's mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ZenohMode {
    /// A peer.
    Peer,
    /// A client of a router.
    Client,
}

impl ZenohMode {
    /// The mode's spelling in a graph file and in Zenoh's configuration.
    pub fn as_str(self) -> &'static str {
        match self {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
        }
    }
}

/// Default `listen` of a `bridge_out` node: every address, port 7450 (Zenoh's own
/// default is 7447, which a ROS 2 router on the same computer already holds).
pub const DEFAULT_BRIDGE_LISTEN: &str = "tcp/0.0.0.0:7450";

/// Parameters of a `bridge_out` sink.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BridgeOutParams {
    /// Where the Zenoh session connects and listens.
    pub endpoint: ZenohEndpoint,
}

/// How `bridge_in` turns the sender's send time into a one-way latency.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkClock {
    /// The two realtime clocks agree (one computer, or NTP/PTP): latency = arrival -
    /// send time as stamped.
    Synced,
    /// Correct the sender's stamps by the clock offset a ping once a second estimates
    /// (accurate to half the round trip's asymmetry).
    Estimate,
}

impl LinkClock {
    /// The spelling in a graph file.
    pub fn as_str(self) -> &'static str {
        match self {
            LinkClock::Synced => "synced",
            LinkClock::Estimate => "estimate",
        }
    }
}

/// Parameters of a `bridge_in` source.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BridgeInParams {
    /// Where the Zenoh session connects and listens.
    pub endpoint: ZenohEndpoint,
    /// The sending graph's name.
    pub graph: String,
    /// The node of the sending graph whose frames its `bridge_out` carries.
    pub node: String,
    /// The most points a frame may have (sizes this graph's topic; the sender's
    /// `lidarflow check` prints its topic's).
    pub max_points: usize,
    /// How the link's one-way latency is measured.
    pub clock: LinkClock,
}

/// The key expression a bridge carries `node`'s frames of graph `graph` on.
pub fn bridge_key_expr(graph: &str, node: &str) -> String {
    format!("lidarflow/{graph}/{node}/points")
}

/// The most points `max_points` may ask for: 4 M points (96 MB per sample) is beyond
/// any sensor's frame.
pub const MAX_BRIDGE_POINTS: i128 = 4 * 1024 * 1024;

const MODES: &[&str] = &["peer", "client"];

const CLOCKS: &[&str] = &["synced", "estimate"];

/// `mode`, `connect` and `listen` as a node's table writes them (`bridge_out`,
/// `bridge_in` and `ros2` open the same endpoint).
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub(crate) struct EndpointTable {
    /// `"peer"` or `"client"`.
    mode: Option<String>,
    /// Locators to connect to.
    connect: Option<Vec<Locator>>,
    /// Locators to listen on.
    listen: Option<Vec<Locator>>,
}

/// An item of a `connect` or `listen` array: a string, or anything else (reported at
/// its place, so the rest of the array is still checked).
#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum Locator {
    /// A string, checked by [`locator_problem`].
    Text(String),
    /// Not a string.
    Other(IgnoredAny),
}

/// The keys of `bridge_in`'s table besides the endpoint's.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct BridgeInTable {
    /// `"GRAPH/NODE"`, required.
    from: Option<String>,
    /// The sending topic's frame size, required.
    max_points: Option<i64>,
    /// `"synced"` or `"estimate"`.
    clock: Option<String>,
}

/// The `bridge_out` kind, for the registry.
pub const BRIDGE_OUT: KindDef = KindDef::of::<BridgeOutParams>();

/// The `bridge_in` kind, for the registry.
pub const BRIDGE_IN: KindDef = KindDef::of::<BridgeInParams>();

impl Kind for BridgeOutParams {
    const NAME: &'static str = "bridge_out";
    fn keys() -> Vec<&'static str> {
        fields::<EndpointTable>()
    }
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        Some(BridgeOutParams {
            endpoint: endpoint(t, &[], &[DEFAULT_BRIDGE_LISTEN]),
        })
    }
}

impl Kind for BridgeInParams {
    const NAME: &'static str = "bridge_in";
    fn keys() -> Vec<&'static str> {
        let mut keys = fields::<EndpointTable>();
        keys.extend(fields::<BridgeInTable>());
        keys
    }
    /// `None` when `from` or `max_points` is missing or wrong.
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        let endpoint = endpoint(t, &[], &[]);
        let table: BridgeInTable = t.read()?;
        let name = t.name;
        if endpoint.connect.is_empty() && endpoint.listen.is_empty() {
            t.missing(format!(
                "node `{name}` (kind bridge_in) has neither `connect` nor `listen`; add e.g. \
                 `connect = [\"tcp/10.0.0.1:7450\"]`, the sending computer's bridge_out"
            ));
        }
        let from = if t.has("from") {
            graph_node(t, "from", table.from.as_deref())
        } else {
            t.missing(format!(
                "node `{name}` (kind bridge_in) has no `from`; add `from = \"GRAPH/NODE\"`, \
                 the sending graph's name and the node its bridge_out reads"
            ));
            None
        };
        let max_points = if t.has("max_points") {
            let range = 1..=MAX_BRIDGE_POINTS;
            t.integer("max_points", table.max_points, range, "points")
                .then_some(table.max_points)
                .flatten()
                .and_then(|n| usize::try_from(n).ok())
        } else {
            t.missing(format!(
                "node `{name}` (kind bridge_in) has no `max_points`; add the sending \
                 topic's (its `lidarflow check` prints max_points per node): it sizes \
                 this graph's shared memory"
            ));
            None
        };
        let expect = "\"synced\" (the two computers' clocks agree) or \"estimate\" (correct by \
                      a ping's estimate)";
        let clock = match word(t, "clock", table.clock.as_deref(), CLOCKS, expect) {
            Some(1) => LinkClock::Estimate,
            _ => LinkClock::Synced,
        };
        let (graph, node) = from?;
        Some(BridgeInParams {
            endpoint,
            graph,
            node,
            max_points: max_points?,
            clock,
        })
    }
}

/// Reads and checks `mode`, `connect` and `listen`; the defaults stand for those not
/// written or wrong (reported).
pub(crate) fn endpoint(
    t: &mut Check<'_, '_, '_, '_>,
    default_connect: &[&str],
    default_listen: &[&str],
) -> ZenohEndpoint {
    let table: EndpointTable = t.read().unwrap_or_default();
    let defaults = |list: &[&str]| list.iter().map(|s| s.to_string()).collect();
    let mode = match word(
        t,
        "mode",
        table.mode.as_deref(),
        MODES,
        "\"peer\" or \"client\"",
    ) {
        Some(1) => ZenohMode::Client,
        _ => ZenohMode::Peer,
    };
    let connect = locators(t, "connect", table.connect, false);
    let listen = locators(t, "listen", table.listen, true);
    let endpoint = ZenohEndpoint {
        mode,
        connect: connect.unwrap_or_else(|| defaults(default_connect)),
        listen: listen.unwrap_or_else(|| defaults(default_listen)),
    };
    if endpoint.mode == ZenohMode::Client && endpoint.connect.is_empty() {
        let at = t.at();
        t.missing(format!(
            "`mode = \"client\"` {at} needs a router to `connect` to"
        ));
    }
    endpoint
}

/// The index in `words` of the word `value` at `path`; `None` when it is not written, or
/// is not one of them (reported as not `expect`, the closest word suggested).
fn word(
    t: &mut Check<'_, '_, '_, '_>,
    path: &str,
    value: Option<&str>,
    words: &[&str],
    expect: &str,
) -> Option<usize> {
    // Claims a value that is not a string.
    t.expect(path, expect, true);
    let value = value?;
    if let Some(index) = words.iter().position(|w| *w == value) {
        return Some(index);
    }
    let hint = hint(value, words, "valid values are");
    let what = t.what(path);
    let found = t.found(path);
    t.error_at(
        path,
        format!("{what} must be {expect}, found {found}{hint}"),
    );
    None
}

/// The array of `tcp/HOST:PORT` locators at `path` (port 0 only where `listening`);
/// `None` when it is not written, or is wrong (each bad item reported at its place).
fn locators(
    t: &mut Check<'_, '_, '_, '_>,
    path: &str,
    items: Option<Vec<Locator>>,
    listening: bool,
) -> Option<Vec<String>> {
    let expect = "an array of locators like [\"tcp/10.0.0.1:7450\"]";
    if !t.expect(path, expect, true) {
        return None;
    }
    let items = items?;
    let written = match t.value(path).map(|v| v.get_ref()) {
        Some(DeValue::Array(written)) => written.iter().collect(),
        _ => Vec::new(),
    };
    let what = t.what(path);
    let mut out = Vec::new();
    let mut ok = true;
    for (item, value) in items.into_iter().zip(written) {
        let problem = match item {
            Locator::Text(s) => match locator_problem(&s, listening) {
                None => {
                    out.push(s);
                    continue;
                }
                Some(problem) => problem,
            },
            Locator::Other(_) => format!("must be a string, found {}", t.found_value(value)),
        };
        ok = false;
        t.error(value.span().start, format!("locator in {what} {problem}"));
    }
    ok.then_some(out)
}

/// `"GRAPH/NODE"` at `path`, both valid names; `None` when it is not (reported).
fn graph_node(
    t: &mut Check<'_, '_, '_, '_>,
    path: &str,
    value: Option<&str>,
) -> Option<(String, String)> {
    let parts = value
        .and_then(|s| s.split_once('/'))
        .map(|(g, n)| (g.to_string(), n.to_string()));
    let valid = parts
        .as_ref()
        .is_some_and(|(g, n)| name_problem(g).is_none() && name_problem(n).is_none());
    let expect = "\"GRAPH/NODE\" (the sending graph's name and the node its bridge_out reads, \
                  each letters, digits, `_` and `-`)";
    if !t.expect(path, expect, valid) {
        return None;
    }
    parts
}

/// Why `locator` is not a `tcp/HOST:PORT` locator, if it is not.
fn locator_problem(locator: &str, listening: bool) -> Option<String> {
    let Some((protocol, address)) = locator.split_once('/') else {
        return Some(format!("`{locator}` must look like \"tcp/10.0.0.1:7450\""));
    };
    if protocol != "tcp" {
        return Some(format!(
            "`{locator}`: only tcp/ locators are built in (Zenoh's other transports are not \
             compiled into lidarflow)"
        ));
    }
    let Some((host, port)) = address.rsplit_once(':') else {
        return Some(format!("`{locator}` has no port (\"tcp/HOST:PORT\")"));
    };
    let host_ok = !host.is_empty()
        && (host.starts_with('[') && host.ends_with(']')
            || host
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '.' || c == '-'));
    if !host_ok {
        return Some(format!(
            "`{locator}`: `{host}` is not an address or host name (IPv6 goes in brackets)"
        ));
    }
    match port.parse::<u16>() {
        Ok(0) if !listening => Some(format!("`{locator}`: cannot connect to port 0")),
        Ok(_) => None,
        Err(_) => Some(format!("`{locator}`: port `{port}` is not 0-65535")),
    }
}

/// `key = value` pairs of a Zenoh endpoint, for `lidarflow check`.
pub fn describe_endpoint(e: &ZenohEndpoint) -> Vec<(&'static str, String)> {
    vec![
        ("mode", e.mode.as_str().to_string()),
        ("connect", format!("{:?}", e.connect)),
        ("listen", format!("{:?}", e.listen)),
    ]
}

/// `key = value` pairs of a `bridge_out` node.
pub fn describe_bridge_out(p: &BridgeOutParams) -> Vec<(&'static str, String)> {
    describe_endpoint(&p.endpoint)
}

/// `key = value` pairs of a `bridge_in` node.
pub fn describe_bridge_in(p: &BridgeInParams) -> Vec<(&'static str, String)> {
    let mut out = describe_endpoint(&p.endpoint);
    out.extend([
        ("from", format!("{}/{}", p.graph, p.node)),
        ("max_points", p.max_points.to_string()),
        ("clock", p.clock.as_str().to_string()),
    ]);
    out
}

impl KindParams for BridgeOutParams {
    fn consumes(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn produces(&self) -> Option<DataKind> {
        None
    }
    fn describe(&self) -> Vec<(&'static str, String)> {
        describe_bridge_out(self)
    }
}

impl KindParams for BridgeInParams {
    fn consumes(&self) -> Option<DataKind> {
        None
    }
    fn produces(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn frame_capacity(&self) -> Option<usize> {
        Some(self.max_points)
    }
    fn describe(&self) -> Vec<(&'static str, String)> {
        describe_bridge_in(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locators_are_tcp_with_a_host_and_port() {
        assert_eq!(locator_problem("tcp/10.0.0.1:7450", false), None);
        assert_eq!(locator_problem("tcp/[::1]:7450", false), None);
        assert_eq!(locator_problem("tcp/robot-main.local:7447", false), None);
        assert_eq!(locator_problem("tcp/0.0.0.0:0", true), None);
        assert!(locator_problem("tcp/0.0.0.0:0", false).is_some());
        assert!(locator_problem("udp/10.0.0.1:7450", false).is_some());
        assert!(locator_problem("tcp/10.0.0.1", false).is_some());
        assert!(locator_problem("tcp/:7450", false).is_some());
        assert!(locator_problem("tcp/a b:1", false).is_some());
        assert!(locator_problem("10.0.0.1:7450", false).is_some());
        assert!(locator_problem("tcp/h:70000", false).is_some());
    }

    #[test]
    fn the_bridge_key_names_graph_and_node() {
        assert_eq!(
            bridge_key_expr("sensor", "lidar"),
            "lidarflow/sensor/lidar/points"
        );
    }
}
