//! Overload: a live Ouster OS-128 2048x10 stream sent over loopback at twice its rate by
//! `lidarflow replay --speed 2` loses no packet (not in the kernel, not in the decoder),
//! and a consumer slower than the sensor drops its oldest frames, counted, without
//! slowing the decoder or its other consumer.
//!
//! A test binary of its own, not a module of `e2e`: it needs the machine to itself (a
//! test beside it on the other core cost it 470 of 27 582 packets in the kernel).
//!
//! CI runs 10 s; the issue's long version is the same test for 60 s:
//! `LIDARFLOW_OVERLOAD_SECONDS=60 cargo test --release -p lidarflow --test overload`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{
    graph_file, read_report, scratch, skip_or_fail, stage, succeed, udp_receive_queue, LIDARFLOW,
};

/// The receive buffer the graph asks for, the default (32 MiB; a busy 2-core runner
/// once stalled the decoder past the earlier 8 MiB's 130 ms at this rate); the kernel
/// grants at most `net.core.rmem_max`.
const RECV_BUFFER_BYTES: u64 = lidarflow_kinds::sources::DEFAULT_RECV_BUFFER_BYTES as u64;
/// Packets per OS-128 2048x10 frame: 2048 columns, 16 per packet.
const PACKETS_PER_FRAME: u64 = 128;

/// `/proc/net/snmp`'s UDP counter `name` (machine-wide, this network namespace).
fn udp_counter(name: &str) -> u64 {
    let text = std::fs::read_to_string("/proc/net/snmp").unwrap();
    let mut udp = text.lines().filter(|l| l.starts_with("Udp:"));
    let (names, values) = (udp.next().unwrap(), udp.next().unwrap());
    let at = names.split_whitespace().position(|n| n == name).unwrap();
    values.split_whitespace().nth(at).unwrap().parse().unwrap()
}

/// The number before `what` in the node's summary line (`[lidar] 29728 lidar packets, ...`).
fn count_before(line: &str, what: &str) -> u64 {
    let end = line
        .find(what)
        .unwrap_or_else(|| panic!("no `{what}` in {line}"));
    line[..end]
        .trim_end()
        .rsplit([' ', '('])
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

#[test]
fn twice_an_os128_2048x10_over_loopback_loses_no_packet_and_a_slow_consumer_drops_counted() {
    let rmem_max: u64 = std::fs::read_to_string("/proc/sys/net/core/rmem_max")
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    if rmem_max < RECV_BUFFER_BYTES {
        let message = format!(
            "net.core.rmem_max is {rmem_max} bytes: a live 2048x128 stream needs the socket's \
             {RECV_BUFFER_BYTES}-byte buffer (sysctl -w net.core.rmem_max={RECV_BUFFER_BYTES}, \
             see the README's deployment section)"
        );
        skip_or_fail(&message);
        return;
    }
    let seconds: u64 = std::env::var("LIDARFLOW_OVERLOAD_SECONDS").map_or(10, |s| {
        s.parse()
            .expect("LIDARFLOW_OVERLOAD_SECONDS: whole seconds")
    });
    let dir = scratch("overload");
    succeed(
        Command::new(LIDARFLOW)
            .args([
                "sim",
                "--model",
                "OS2-128",
                "--mode",
                "2048x10",
                "--seconds",
                "3",
            ])
            .arg("--out")
            .arg(dir.join("os128")),
    );

    let port = common::test_port();
    let (_, graph) = graph_file(
        &dir,
        "overload",
        &format!(
            r#"[nodes.lidar]
kind = "ouster"
source = "udp://127.0.0.1:{port}"
sensor_address = "127.0.0.1"
recv_buffer_bytes = {RECV_BUFFER_BYTES}
metadata = "os128/metadata.json"

[nodes.crop]
kind = "filter"
input = "lidar"
crop_range_m = [0.5, 50.0]

# Slower than the sensor's 50 ms period at twice its rate. It sleeps rather than
# spins: a busy one would hold one of a 2-core machine's cores, and the test would
# then measure the CPU left to the decoder, not the queue between them.
[nodes.slow]
kind = "passthrough"
input = "lidar"
sleep_ms = 80
"#
        ),
    );
    let report_path = dir.join("report.json");
    let mut launcher = Command::new(LIDARFLOW)
        .arg("run")
        .arg(&graph)
        .arg("--report")
        .arg(&report_path)
        .arg("--quiet")
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while udp_receive_queue(port).is_none() {
        assert!(
            Instant::now() < deadline,
            "the ouster node never bound udp port {port}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }

    let (buffer_errors, in_errors) = (udp_counter("RcvbufErrors"), udp_counter("InErrors"));
    let replay = Command::new(LIDARFLOW)
        .arg("replay")
        .arg(dir.join("os128/capture.pcap"))
        .args([
            "--to",
            &format!("udp://127.0.0.1:{port}"),
            "--speed",
            "2",
            "--loop",
        ])
        .args(["--duration", &format!("{seconds}s")])
        .output()
        .unwrap();
    let replay_log = String::from_utf8_lossy(&replay.stderr).into_owned();
    assert!(replay.status.success(), "{replay_log}");
    let sent = count_before(
        replay_log
            .lines()
            .find(|l| l.contains("lidarflow: sent"))
            .unwrap(),
        "packets (",
    );
    // Let the decoder take the last datagrams off the socket, however busy the machine.
    let deadline = Instant::now() + Duration::from_secs(30);
    while udp_receive_queue(port).is_some_and(|bytes| bytes > 0) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(200));
    let kernel_buffer_errors = udp_counter("RcvbufErrors") - buffer_errors;
    let kernel_in_errors = udp_counter("InErrors") - in_errors;
    let _ = Command::new("kill")
        .args(["-TERM", &launcher.id().to_string()])
        .status();
    let mut log = String::new();
    launcher
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut log)
        .unwrap();
    assert!(launcher.wait().unwrap().success(), "{log}");
    let report = read_report(&report_path);
    let summary = log
        .lines()
        .find(|l| l.starts_with("[lidar]") && l.contains("lidar packets"))
        .unwrap_or_else(|| panic!("no decoder summary in {log}"));
    eprintln!("replay: {sent} packets in {seconds} s\n{summary}\nkernel: RcvbufErrors +{kernel_buffer_errors}, InErrors +{kernel_in_errors}");

    // 2560 packets/s of 24.8 kB: about 63 MB/s.
    assert!(
        sent >= seconds * 2 * 1280 * 9 / 10,
        "the replay sent only {sent} packets in {seconds} s: {replay_log}"
    );
    // No datagram was lost: the socket's own drop count (/proc/net/udp, exact) is 0 and
    // the decoder counted every datagram sent (below). The machine-wide /proc/net/snmp
    // counters above are printed, not asserted: any other UDP user moves them.
    let lidar = stage(&report, "lidar");
    assert_eq!(lidar["kernel_drops"], 0, "{report:#}");
    assert_eq!(lidar["lost_packets"], 0, "{report:#}");
    assert_eq!(lidar["bad_packets"], 0, "{report:#}");
    // Every datagram sent reached a frame (the lidar packets) or was counted as the IMU
    // packet it is (the simulated capture carries 100 Hz of them, all sent to the one
    // port): none refused, late (the replay's loops included), duplicated or lost.
    let imu = count_before(summary, "IMU packets");
    assert!(imu > 0, "the capture's IMU packets: {summary}");
    let lidar_packets = count_before(summary, "lidar packets");
    assert_eq!(lidar_packets + imu, sent, "{summary}");
    for what in [
        "refused",
        "late",
        "duplicate",
        "lost packets",
        "missing columns",
    ] {
        assert_eq!(count_before(summary, what), 0, "{what}: {summary}");
    }
    let frames = lidar["frames_out"].as_u64().unwrap();
    let whole = lidar_packets / PACKETS_PER_FRAME;
    assert!(
        frames + 1 >= whole && frames <= whole + 1,
        "{frames} frames from {lidar_packets} lidar packets"
    );

    // The fast consumer got every frame; the slow one dropped its oldest, counted, and
    // only the frames still queued for it when the graph stopped are not accounted.
    let crop = stage(&report, "crop");
    assert_eq!(crop["frames_in"], frames, "{report:#}");
    assert_eq!(crop["dropped"], 0, "{report:#}");
    let slow = stage(&report, "slow");
    let (slow_in, slow_dropped) = (
        slow["frames_in"].as_u64().unwrap(),
        slow["dropped"].as_u64().unwrap(),
    );
    assert!(slow_dropped > frames / 4, "{report:#}");
    let unaccounted = frames as i64 - (slow_in + slow_dropped) as i64;
    assert!(
        (0..=5).contains(&unaccounted),
        "{unaccounted} frames neither seen nor dropped: {report:#}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
