//! Two graphs on two "computers": each in its own network namespace, joined by a veth
//! pair, one sending a synthetic sensor's frames through `bridge_out`, the other
//! receiving them with `bridge_in` and recording them. Checks that the frames cross
//! whole, that the receiving graph's report counts them, their link latency and the
//! frames lost on the way (a stalled receiver makes some), and that what was lost is
//! exactly what the recording is missing.
//!
//! Without CAP_NET_ADMIN (or without `ip`), the two graphs run over loopback instead, and
//! the test says so.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;

use crate::common::{
    read_report, scratch, skip_or_fail, stage, wait_for_node, Namespaces, LIDARFLOW,
};

const SENDER_IP: &str = "10.231.0.1";
const RECEIVER_IP: &str = "10.231.0.2";

/// `lidarflow run GRAPH`, inside `netns` if given.
fn run_in(netns: Option<&str>, graph: &Path, report: &Path) -> Child {
    let mut command = match netns {
        Some(ns) => {
            let mut c = Command::new("ip");
            c.args(["netns", "exec", ns, LIDARFLOW]);
            c
        }
        None => Command::new(LIDARFLOW),
    };
    command
        .arg("run")
        .arg(graph)
        .arg("--quiet")
        .arg("--report")
        .arg(report)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

const FRAMES: u64 = 60;

/// Polls `done` every 20 ms until it holds; fails the test after `limit` (generous: the
/// waits are for states, so a loaded machine only makes them longer).
fn wait_until(what: &str, limit: Duration, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + limit;
    while !done() {
        assert!(Instant::now() < deadline, "waited {limit:?} for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The TCP sockets on local port `port` in the network namespace of process `pid`
/// (`/proc/PID/net/tcp` and `tcp6` show that process's namespace): state (hex, `0A`
/// listening, `01` established) and receive queue bytes of each.
fn tcp_sockets(pid: i32, port: u16) -> Vec<(String, u64)> {
    let needle = format!(":{port:04X}");
    let mut sockets = Vec::new();
    for table in ["tcp", "tcp6"] {
        let Ok(text) = std::fs::read_to_string(format!("/proc/{pid}/net/{table}")) else {
            continue;
        };
        for line in text.lines().skip(1) {
            let fields: Vec<&str> = line.split_whitespace().collect();
            if fields.len() > 4 && fields[1].ends_with(&needle) {
                let rx = fields[4].split(':').nth(1).unwrap_or("0");
                sockets.push((
                    fields[3].to_string(),
                    u64::from_str_radix(rx, 16).unwrap_or(0),
                ));
            }
        }
    }
    sockets
}

/// Frames a recorder has finished in `dir` (it writes `.frame_*.tmp` and renames).
fn recorded(dir: &Path) -> u64 {
    std::fs::read_dir(dir).map_or(0, |entries| {
        entries
            .filter_map(|e| e.ok())
            .filter(|e| {
                let name = e.file_name();
                let name = name.to_string_lossy();
                name.ends_with(".pcd") && !name.starts_with('.')
            })
            .count() as u64
    })
}

/// The launcher's status of graph `graph` (`lidarflow list` reads the same file): when
/// it was written, and each node's frames out.
fn status(graph: &str) -> Option<(u64, BTreeMap<String, u64>)> {
    let path = lidarflow_bus::runtime_dir().join(format!("{graph}.json"));
    let status: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    let frames = status["nodes"]
        .as_array()?
        .iter()
        .map(|n| {
            (
                n["name"].as_str().unwrap_or("").to_string(),
                n["frames_out"].as_u64().unwrap_or(0),
            )
        })
        .collect();
    Some((status["updated_unix_ns"].as_u64()?, frames))
}

#[test]
fn frames_cross_between_two_graphs_in_two_network_namespaces() {
    let dir = scratch("bridge");
    let pid = std::process::id();
    // LIDARFLOW_TEST_LOOPBACK=1 takes the path of a machine without CAP_NET_ADMIN (a
    // skip like any other: it passes with LIDARFLOW_ALLOW_SKIP=1 only).
    let forced = std::env::var_os("LIDARFLOW_TEST_LOOPBACK").is_some();
    let created = if forced {
        Err("LIDARFLOW_TEST_LOOPBACK is set".to_string())
    } else {
        Namespaces::create(["send", "recv"], [SENDER_IP, RECEIVER_IP])
    };
    let namespaces = match created {
        Ok(ns) => Some(ns),
        // Without namespaces only the loopback half of the check runs: that is a skip,
        // so it fails unless the user opted out (./test.sh installs `ip`; it needs root).
        Err(why) => {
            skip_or_fail(&format!(
                "cannot create the network namespaces ({why}), so the bridge would cross \
                 only loopback (run as root; ./test.sh installs iproute2's `ip`)"
            ));
            None
        }
    };
    let (send_ip, recv_ip) = if namespaces.is_some() {
        (SENDER_IP, RECEIVER_IP)
    } else {
        ("127.0.0.1", "127.0.0.1")
    };
    let port = 17_450 + (pid % 500) as u16;
    // iceoryx2's shared memory is machine-wide: the graphs need different names.
    let sender = format!("sensor-{pid}");
    let receiver = format!("main-{pid}");
    let send_graph = dir.join("send.toml");
    std::fs::write(
        &send_graph,
        format!(
            r#"name = "{sender}"

[nodes.lidar]
kind = "synthetic"
rate_hz = 20
rings = 16
columns = 360
frames = {FRAMES}

[nodes.rec]
kind = "record"
input = "lidar"
dir = "sent"

[nodes.out]
kind = "bridge_out"
input = "lidar"
listen = ["tcp/{send_ip}:0"]
connect = ["tcp/{recv_ip}:{port}"]
"#
        ),
    )
    .unwrap();
    let recv_graph = dir.join("recv.toml");
    std::fs::write(
        &recv_graph,
        format!(
            r#"name = "{receiver}"

[nodes.in]
kind = "bridge_in"
from = "{sender}/lidar"
listen = ["tcp/{recv_ip}:{port}"]
max_points = 5760

# Deep enough for the burst that follows the stall: the recorder itself loses nothing.
[nodes.rec]
kind = "record"
input = "in"
dir = "received"
buffer = 64
"#
        ),
    )
    .unwrap();
    let (send_report, recv_report) = (dir.join("send.json"), dir.join("recv.json"));
    let ns = |f: fn(&Namespaces) -> &str| namespaces.as_ref().map(f);

    // The receiver listens first; the sender connects at start.
    let recv = run_in(ns(|n| &n.b), &recv_graph, &recv_report);
    let in_pid = wait_for_node(&recv_graph, "in");
    wait_until(
        "bridge_in to listen on its port",
        Duration::from_secs(30),
        || {
            tcp_sockets(in_pid, port)
                .iter()
                .any(|(state, _)| state == "0A")
        },
    );
    let mut send = run_in(ns(|n| &n.a), &send_graph, &send_report);

    // Once frames flow, stall the receiver while the sender publishes 30 more (1.5 s at
    // 20 Hz): its 4-frame queue overflows, and the link must count what it lost.
    let (sent_dir, received_dir) = (dir.join("sent"), dir.join("received"));
    wait_until("frames to cross the link", Duration::from_secs(30), || {
        recorded(&received_dir) >= 3
    });
    kill(Pid::from_raw(in_pid), Signal::SIGSTOP).unwrap();
    let stalled_at = recorded(&sent_dir);
    wait_until(
        "the sender to publish 30 frames into the stall",
        Duration::from_secs(30),
        || recorded(&sent_dir) >= stalled_at + 30 || send.try_wait().unwrap().is_some(),
    );
    kill(Pid::from_raw(in_pid), Signal::SIGCONT).unwrap();

    wait_until(
        "the sending graph to finish",
        Duration::from_secs(60),
        || send.try_wait().unwrap().is_some(),
    );
    let sent_out = send.wait_with_output().unwrap();
    assert!(
        sent_out.status.success(),
        "{}",
        String::from_utf8_lossy(&sent_out.stderr)
    );
    // Everything that crossed is recorded before the receiver stops: the sender is gone
    // and the link's connection with it (no socket on the port but the listener, so no
    // byte unread), then two status writes later (the nodes' counters are sent once a
    // second, so the second is from after that) the recorder has written every frame
    // bridge_in published.
    wait_until(
        "the connection from the sender to close",
        // Zenoh closes its side when it notices; on a loaded 2-core machine (four builds
        // beside) that once took over 30 s.
        Duration::from_secs(90),
        || {
            tcp_sockets(in_pid, port)
                .iter()
                .all(|(state, _)| state == "0A")
        },
    );
    let mut last_ns = status(&receiver).map_or(0, |(at, _)| at);
    let mut writes = 0;
    wait_until(
        "the receiver to record every frame that crossed",
        Duration::from_secs(30),
        || {
            let Some((at, frames)) = status(&receiver) else {
                return false;
            };
            if at > last_ns {
                writes += 1;
                last_ns = at;
            }
            let published = frames.get("in").copied().unwrap_or(0);
            writes >= 2
                && published > 0
                && frames.get("rec") == Some(&published)
                && recorded(&received_dir) == published
        },
    );
    // Stop the receiver as Ctrl-C would.
    let mut recv = recv;
    kill(Pid::from_raw(recv.id() as i32), Signal::SIGTERM).unwrap();
    let deadline = Instant::now() + Duration::from_secs(15);
    while recv.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = recv.kill();
            panic!("the receiving graph did not stop within 15 s of SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let recv_out = recv.wait_with_output().unwrap();
    let recv_log = String::from_utf8_lossy(&recv_out.stderr).into_owned();
    assert!(recv_out.status.success(), "{recv_log}");
    print!("{}", String::from_utf8_lossy(&recv_out.stdout));

    let frames = |sub: &str| -> BTreeMap<u64, Vec<lidarflow_cloud::Point>> {
        std::fs::read_dir(dir.join(sub))
            .unwrap()
            .map(|e| {
                let c = lidarflow_files::pcd::decode(&std::fs::read(e.unwrap().path()).unwrap())
                    .unwrap();
                (c.sequence.unwrap(), c.points)
            })
            .collect()
    };
    let sent = frames("sent");
    let received = frames("received");
    assert_eq!(sent.len() as u64, FRAMES);
    // Whatever crossed, crossed whole.
    for (sequence, points) in &received {
        assert_eq!(Some(points), sent.get(sequence), "frame {sequence}");
    }

    let report = read_report(&recv_report);
    let link = stage(&report, "in");
    let frames_in = link["frames_in"].as_u64().unwrap();
    let dropped = link["dropped"].as_u64().unwrap();
    assert_eq!(frames_in, received.len() as u64, "{link}");
    assert!(
        frames_in >= FRAMES / 3,
        "only {frames_in} of {FRAMES} frames crossed"
    );
    // Lost on the link: exactly the gaps in what the receiver recorded, between its first
    // and last frame (frames before the subscription reached the sender are not gaps).
    let first = *received.keys().next().unwrap();
    let last = *received.keys().last().unwrap();
    let missing = (last - first + 1) - received.len() as u64;
    assert_eq!(dropped, missing, "{link}");
    // 15-25 frames usually; fewer when the machine is busy and the sender's frames come
    // late, so only "some, each counted" is asserted.
    assert!(dropped > 0, "the 1.5 s stall lost no frame");
    // The link latency: one host's clock on both sides, so the one-way figure is exact.
    let latency = &link["queueing"];
    assert_eq!(latency["count"].as_u64().unwrap(), frames_in);
    let p50 = latency["p50_ms"].as_f64().unwrap();
    assert!(p50 > 0.0 && p50 < 1000.0, "link latency p50 {p50} ms");
    // The recorder's end-to-end age spans both graphs: more than the link alone.
    let e2e = stage(&report, "rec")["end_to_end"]["p50_ms"]
        .as_f64()
        .unwrap();
    assert!(e2e >= p50, "end to end {e2e} ms < link {p50} ms");
    assert!(
        recv_log.contains("link: round trip"),
        "no round trip logged:\n{recv_log}"
    );
    println!(
        "{} of {FRAMES} frames crossed{}, {dropped} lost in the stall, link latency p50 \
         {p50:.3} ms",
        received.len(),
        if namespaces.is_some() {
            " between two network namespaces"
        } else {
            " over loopback (namespaces SKIPPED)"
        }
    );
    drop(namespaces);
    std::fs::remove_dir_all(&dir).unwrap();
}
