//! `kind = "bridge_out"` and `kind = "bridge_in"`: the Zenoh endpoint both ends (and
//! `ros2`) open, the remote graph and node, the clock.

use std::ops::Range;
use std::sync::Arc;

use lidarflow_graph::read::{
    hint, Checker, DataKind, Entries, KindDef, KindParams, NodeTable, Value,
};
use toml::de::DeValue;

use crate::read::Reader;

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

/// Every key a `bridge_out` node may have besides the common ones.
pub const BRIDGE_OUT_KEYS: &[&str] = &["mode", "connect", "listen"];

/// Every key a `bridge_in` node may have besides the common ones.
pub const BRIDGE_IN_KEYS: &[&str] = &["mode", "connect", "listen", "from", "max_points", "clock"];

const MODES: &[&str] = &["peer", "client"];

const CLOCKS: &[&str] = &["synced", "estimate"];

impl Reader<'_, '_> {
    /// A `bridge_out` node's parameters.
    pub(crate) fn bridge_out(
        &mut self,
        entries: &mut Entries<'_, '_>,
        name: &str,
        name_span: Range<usize>,
    ) -> BridgeOutParams {
        let at = format!("in node `{name}`");
        BridgeOutParams {
            endpoint: self.endpoint(entries, &at, name_span.start, &[], &[DEFAULT_BRIDGE_LISTEN]),
        }
    }

    /// A `bridge_in` node's parameters; `None` when `from` or `max_points` is missing.
    pub(crate) fn bridge_in(
        &mut self,
        entries: &mut Entries<'_, '_>,
        name: &str,
        name_span: Range<usize>,
    ) -> Option<BridgeInParams> {
        let at = format!("in node `{name}`");
        let endpoint = self.endpoint(entries, &at, name_span.start, &[], &[]);
        if endpoint.connect.is_empty() && endpoint.listen.is_empty() {
            self.error(
                name_span.start,
                format!(
                    "node `{name}` (kind bridge_in) has neither `connect` nor `listen`; add e.g. \
                     `connect = [\"tcp/10.0.0.1:7450\"]`, the sending computer's bridge_out"
                ),
            );
        }
        let from = match entries.take("from") {
            None => {
                self.error(
                    name_span.start,
                    format!(
                        "node `{name}` (kind bridge_in) has no `from`; add `from = \"GRAPH/NODE\"`, \
                         the sending graph's name and the node its bridge_out reads"
                    ),
                );
                None
            }
            Some((_, v)) => self.graph_node(v, &format!("`from` {at}")),
        };
        let max_points = match entries.take("max_points") {
            None => {
                self.error(
                    name_span.start,
                    format!(
                        "node `{name}` (kind bridge_in) has no `max_points`; add the sending \
                         topic's (its `lidarflow check` prints max_points per node): it sizes \
                         this graph's shared memory"
                    ),
                );
                None
            }
            Some((_, v)) => self
                .integer(
                    v,
                    &format!("`max_points` {at}"),
                    1..=MAX_BRIDGE_POINTS,
                    "points",
                )
                .and_then(|n| usize::try_from(n).ok()),
        };
        let mut clock = LinkClock::Synced;
        if let Some((_, v)) = entries.take("clock") {
            match v.get_ref() {
                DeValue::String(s) if s.as_ref() == "synced" => clock = LinkClock::Synced,
                DeValue::String(s) if s.as_ref() == "estimate" => clock = LinkClock::Estimate,
                _ => {
                    let found = self.found(v);
                    let h = match v.get_ref() {
                        DeValue::String(s) => hint(s, CLOCKS, "valid values are"),
                        _ => String::new(),
                    };
                    self.error(
                        v.span().start,
                        format!(
                            "`clock` {at} must be \"synced\" (the two computers' clocks agree) or \
                             \"estimate\" (correct by a ping's estimate), found {found}{h}"
                        ),
                    );
                }
            }
        }
        let (graph, node) = from?;
        Some(BridgeInParams {
            endpoint,
            graph,
            node,
            max_points: max_points?,
            clock,
        })
    }

    /// `mode`, `connect` and `listen`, with defaults.
    pub(crate) fn endpoint(
        &mut self,
        entries: &mut Entries<'_, '_>,
        at: &str,
        node_at: usize,
        default_connect: &[&str],
        default_listen: &[&str],
    ) -> ZenohEndpoint {
        let mut endpoint = ZenohEndpoint {
            mode: ZenohMode::Peer,
            connect: default_connect.iter().map(|s| s.to_string()).collect(),
            listen: default_listen.iter().map(|s| s.to_string()).collect(),
        };
        if let Some((_, v)) = entries.take("mode") {
            match v.get_ref() {
                DeValue::String(s) if s.as_ref() == "peer" => endpoint.mode = ZenohMode::Peer,
                DeValue::String(s) if s.as_ref() == "client" => endpoint.mode = ZenohMode::Client,
                _ => {
                    let found = self.found(v);
                    let h = match v.get_ref() {
                        DeValue::String(s) => hint(s, MODES, "valid values are"),
                        _ => String::new(),
                    };
                    self.error(
                        v.span().start,
                        format!("`mode` {at} must be \"peer\" or \"client\", found {found}{h}"),
                    );
                }
            }
        }
        for key in ["connect", "listen"] {
            let Some((_, v)) = entries.take(key) else {
                continue;
            };
            let what = format!("`{key}` {at}");
            if let Some(list) = self.locators(v, &what, key == "listen") {
                if key == "connect" {
                    endpoint.connect = list;
                } else {
                    endpoint.listen = list;
                }
            }
        }
        if endpoint.mode == ZenohMode::Client && endpoint.connect.is_empty() {
            self.error(
                node_at,
                format!("`mode = \"client\"` {at} needs a router to `connect` to"),
            );
        }
        endpoint
    }

    /// An array of `tcp/HOST:PORT` locators (port 0 only where listening).
    pub(crate) fn locators(
        &mut self,
        value: &Value<'_>,
        what: &str,
        listening: bool,
    ) -> Option<Vec<String>> {
        let DeValue::Array(items) = value.get_ref() else {
            let found = self.found(value);
            self.error(
                value.span().start,
                format!("{what} must be an array of locators like [\"tcp/10.0.0.1:7450\"], found {found}"),
            );
            return None;
        };
        let mut out = Vec::new();
        let mut ok = true;
        for item in items.iter() {
            let problem = match item.get_ref() {
                DeValue::String(s) => match locator_problem(s, listening) {
                    None => {
                        out.push(s.to_string());
                        continue;
                    }
                    Some(problem) => problem,
                },
                _ => format!("must be a string, found {}", self.found(item)),
            };
            ok = false;
            self.error(item.span().start, format!("locator in {what} {problem}"));
        }
        ok.then_some(out)
    }

    /// A frame id or ROS node name: letters, digits and `_` (a frame id also `/`).
    pub(crate) fn token_string(
        &mut self,
        value: &Value<'_>,
        what: &str,
        node_name: bool,
    ) -> Option<String> {
        let text = match value.get_ref() {
            DeValue::String(s) => s.to_string(),
            _ => String::new(),
        };
        let valid = !text.is_empty()
            && text.len() <= 255
            && text
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || (!node_name && c == '/'))
            && !(node_name && text.starts_with(|c: char| c.is_ascii_digit()));
        if !valid {
            let found = self.found(value);
            let allowed = if node_name {
                "letters, digits and `_`, not starting with a digit"
            } else {
                "letters, digits, `_` and `/`"
            };
            self.error(
                value.span().start,
                format!("{what} must be a non-empty string of {allowed}, found {found}"),
            );
            return None;
        }
        Some(text)
    }

    /// `"GRAPH/NODE"`, both valid names.
    pub(crate) fn graph_node(&mut self, value: &Value<'_>, what: &str) -> Option<(String, String)> {
        let parts = match value.get_ref() {
            DeValue::String(s) => s
                .split_once('/')
                .map(|(g, n)| (g.to_string(), n.to_string())),
            _ => None,
        };
        let valid = parts.as_ref().is_some_and(|(g, n)| {
            lidarflow_graph::read::name_problem(g).is_none()
                && lidarflow_graph::read::name_problem(n).is_none()
        });
        if !valid {
            let found = self.found(value);
            self.error(
                value.span().start,
                format!(
                    "{what} must be \"GRAPH/NODE\" (the sending graph's name and the node its \
                     bridge_out reads, each letters, digits, `_` and `-`), found {found}"
                ),
            );
            return None;
        }
        parts
    }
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

/// The `bridge_out` kind, for the registry.
pub const BRIDGE_OUT: KindDef = KindDef {
    name: "bridge_out",
    keys: || BRIDGE_OUT_KEYS.to_vec(),
    read: read_out,
};

/// The `bridge_in` kind, for the registry.
pub const BRIDGE_IN: KindDef = KindDef {
    name: "bridge_in",
    keys: || BRIDGE_IN_KEYS.to_vec(),
    read: read_in,
};

fn read_out(c: &mut Checker<'_>, t: &mut NodeTable<'_, '_, '_>) -> Option<Arc<dyn KindParams>> {
    Some(Arc::new(Reader(c).bridge_out(
        t.entries,
        t.name,
        t.name_span.clone(),
    )))
}

fn read_in(c: &mut Checker<'_>, t: &mut NodeTable<'_, '_, '_>) -> Option<Arc<dyn KindParams>> {
    let params = Reader(c).bridge_in(t.entries, t.name, t.name_span.clone())?;
    Some(Arc::new(params))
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
