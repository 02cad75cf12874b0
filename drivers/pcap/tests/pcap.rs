//! Reader and writer tests: real captures, generated round trips, damage, filters.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::collections::BTreeMap;
use std::io::{BufReader, Cursor};
use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::{Path, PathBuf};

use common::*;
use lidarflow_pcap::{
    ByteOrder, CaptureFormat, CorruptReason, Counters, Filter, LinkType, PcapError, Reader,
    ReassemblyLimits, TimestampResolution, TruncatedItem, UdpPacket, Writer, WriterOptions,
};

const SENSOR: Ipv4Addr = Ipv4Addr::new(192, 168, 1, 201);
const OTHER_SENSOR: Ipv4Addr = Ipv4Addr::new(192, 168, 1, 202);
const HOST: Ipv4Addr = Ipv4Addr::new(192, 168, 1, 100);

/// A delivered packet, owned.
#[derive(Clone, PartialEq, Eq)]
struct Owned {
    timestamp_ns: u64,
    src: SocketAddrV4,
    dst: SocketAddrV4,
    payload: Vec<u8>,
}

impl std::fmt::Debug for Owned {
    // Short: a failing comparison of kilobyte payloads is unreadable otherwise.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let head = &self.payload[..self.payload.len().min(8)];
        write!(
            f,
            "{{{} ns {} -> {}, {} bytes {:02x?}..}}",
            self.timestamp_ns,
            self.src,
            self.dst,
            self.payload.len(),
            head
        )
    }
}

impl From<UdpPacket<'_>> for Owned {
    fn from(p: UdpPacket<'_>) -> Self {
        Owned {
            timestamp_ns: p.timestamp_ns,
            src: p.src,
            dst: p.dst,
            payload: p.payload.to_vec(),
        }
    }
}

/// Reads to the end; returns the packets, the error that ended them if any, and the
/// counters. Checks that the reader returns `None` after the end or the error.
fn read_all(bytes: &[u8], filter: &Filter) -> (Vec<Owned>, Option<PcapError>, Counters) {
    read_all_with(bytes, filter, ReassemblyLimits::default())
}

fn read_all_with(
    bytes: &[u8],
    filter: &Filter,
    limits: ReassemblyLimits,
) -> (Vec<Owned>, Option<PcapError>, Counters) {
    let mut reader = Reader::with_limits(bytes, limits).expect("header");
    let mut packets = Vec::new();
    let mut error = None;
    while let Some(item) = reader.next_udp(filter) {
        match item {
            Ok(packet) => packets.push(packet.into()),
            Err(e) => {
                error = Some(e);
                break;
            }
        }
    }
    assert!(reader.next_udp(filter).is_none(), "None after the end");
    assert!(reader.next_udp(filter).is_none(), "and None again");
    (packets, error, *reader.counters())
}

fn payload(len: usize, seed: u8) -> Vec<u8> {
    (0..len)
        .map(|i| (i as u8).wrapping_mul(31).wrapping_add(seed))
        .collect()
}

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data")
}

// ---------------------------------------------------------------- real captures

/// (file, [(destination port, payload bytes, packets)], first and last timestamp).
type Expected = (&'static str, &'static [(u16, usize, u64)], u64, u64);

/// Counts from the data README and an independent pass with dpkt; timestamps from
/// the raw record headers.
const REAL_CAPTURES: &[Expected] = &[
    (
        "velodyne/vlp16_1200rpm_50frames.pcap",
        &[(2368, 1206, 1902), (8308, 512, 367)],
        1_415_069_209_556_942_000,
        1_415_069_212_080_628_000,
    ),
    (
        "velodyne/hdl32e_monterey_first100.pcap",
        &[(2368, 1206, 2702), (8308, 512, 299)],
        1_355_263_594_123_168_000,
        1_355_263_595_616_799_000,
    ),
    (
        "velodyne/vlp16_strongest_2018.pcap",
        &[(2368, 1206, 84)],
        1_525_347_606_362_040_000,
        1_525_347_606_472_382_000,
    ),
    (
        "velodyne/vlp16_single_packet.pcap",
        &[(2368, 1206, 1)],
        1_437_687_665_703_255_000,
        1_437_687_665_703_255_000,
    ),
    (
        "velodyne/vlp16_position_packet.pcap",
        &[(8308, 512, 1)],
        1_437_687_665_704_139_000,
        1_437_687_665_704_139_000,
    ),
    (
        "velodyne/not_velodyne_1212_byte_packet.pcap",
        &[(2368, 1212, 1)],
        1_666_315_463_845_132_000,
        1_666_315_463_845_132_000,
    ),
    (
        "ouster/os1-32_legacy_fw2.1.1_1024x10.pcap",
        &[(7502, 6464, 64)],
        1_624_323_701_543_631_000,
        1_624_323_701_641_844_000,
    ),
    (
        "ouster/os2-128_single_RNG19_fw2.3.0_1024x10.pcap",
        &[(7502, 24832, 64), (7503, 48, 10)],
        1_650_411_847_014_372_000,
        1_650_411_847_112_698_000,
    ),
    (
        "ouster/os0-32_dual_fw2.2.0_1024x10.pcap",
        &[(7502, 8448, 64), (7503, 48, 10)],
        1_635_444_808_686_123_000,
        1_635_444_808_784_550_000,
    ),
    (
        "ouster/os0-128_lowdata_RNG15_fw2.3.0_1024x10.pcap",
        &[(7502, 8448, 64), (7503, 48, 10)],
        1_650_408_693_797_044_000,
        1_650_408_693_895_200_000,
    ),
    (
        "ouster/os1-128_fusa_lowdata_dual_fw3.1_1024x10.pcap",
        &[(7502, 16640, 8), (7503, 48, 2)],
        1_689_188_450_035_785_000,
        1_689_188_450_046_644_000,
    ),
];

#[test]
fn real_captures_have_the_documented_packet_counts_per_port() {
    let dir = data_dir();
    if !dir.join("velodyne").is_dir() || !dir.join("ouster").is_dir() {
        println!("SKIPPED: {} not found", dir.display());
        return;
    }
    // Every pcap in the folders is covered by the table.
    for sub in ["velodyne", "ouster"] {
        for entry in std::fs::read_dir(dir.join(sub)).expect("list") {
            let name = entry
                .expect("entry")
                .file_name()
                .into_string()
                .expect("utf-8");
            if name.ends_with(".pcap") {
                let rel = format!("{sub}/{name}");
                assert!(
                    REAL_CAPTURES.iter().any(|e| e.0 == rel),
                    "{rel} has no expectation"
                );
            }
        }
    }
    for &(file, expected, first_ns, last_ns) in REAL_CAPTURES {
        let path = dir.join(file);
        let source = BufReader::new(std::fs::File::open(&path).expect("open"));
        let mut reader = Reader::new(source).expect("header");
        assert_eq!(
            reader.format(),
            CaptureFormat::Pcap {
                byte_order: ByteOrder::Little,
                resolution: TimestampResolution::Microsecond,
                link_type: LinkType::Ethernet,
            },
            "{file}"
        );
        let mut counts: BTreeMap<(u16, usize), u64> = BTreeMap::new();
        let mut timestamps = Vec::new();
        while let Some(packet) = reader.next_udp(&Filter::ANY) {
            let packet = packet.unwrap_or_else(|e| panic!("{file}: {e}"));
            *counts
                .entry((packet.dst.port(), packet.payload.len()))
                .or_default() += 1;
            timestamps.push(packet.timestamp_ns);
        }
        let want: BTreeMap<(u16, usize), u64> = expected
            .iter()
            .map(|&(port, len, n)| ((port, len), n))
            .collect();
        assert_eq!(counts, want, "{file}");
        assert_eq!(timestamps.first(), Some(&first_ns), "{file}");
        assert_eq!(timestamps.last(), Some(&last_ns), "{file}");
        let c = reader.counters();
        let total: u64 = want.values().sum();
        assert_eq!((c.frames_read, c.udp_delivered), (total, total), "{file}");
        assert_eq!(
            reader.offset_bytes(),
            std::fs::metadata(&path).expect("stat").len()
        );

        // Port filter: only the data port.
        let data_port = expected[0].0;
        let mut reader =
            Reader::new(BufReader::new(std::fs::File::open(&path).expect("open"))).expect("header");
        let filter = Filter {
            dst_port: Some(data_port),
            ..Filter::ANY
        };
        let mut n = 0;
        while let Some(packet) = reader.next_udp(&filter) {
            assert_eq!(packet.expect("packet").dst.port(), data_port);
            n += 1;
        }
        assert_eq!(n, expected[0].2, "{file}");
        assert_eq!(reader.counters().filtered_out, total - n, "{file}");
    }
}

#[test]
fn real_capture_survives_a_read_write_read_round_trip() {
    let path = data_dir().join("velodyne/vlp16_1200rpm_50frames.pcap");
    if !path.is_file() {
        println!("SKIPPED: {} not found", path.display());
        return;
    }
    let original = std::fs::read(&path).expect("read");
    let (packets, error, _) = read_all(&original, &Filter::ANY);
    assert!(error.is_none());
    let mut writer = Writer::new(Vec::new()).expect("header");
    for p in &packets {
        writer
            .write_udp(p.timestamp_ns, p.src, p.dst, &p.payload)
            .expect("write");
    }
    let (again, error, _) = read_all(&writer.into_inner(), &Filter::ANY);
    assert!(error.is_none());
    assert_eq!(again, packets);
}

// ---------------------------------------------------------------- writer round trips

fn sample_packets(n: usize) -> Vec<Owned> {
    (0..n)
        .map(|i| Owned {
            // Nanosecond detail, to see what each resolution keeps.
            timestamp_ns: 1_700_000_000_123_456_789 + i as u64 * 1_234_567,
            src: SocketAddrV4::new(
                if i % 3 == 0 { OTHER_SENSOR } else { SENSOR },
                2368 + i as u16 % 2,
            ),
            dst: SocketAddrV4::new(HOST, if i % 2 == 0 { 2368 } else { 8308 }),
            payload: payload(if i % 2 == 0 { 1206 } else { 512 }, i as u8),
        })
        .collect()
}

fn write(options: WriterOptions, packets: &[Owned]) -> Vec<u8> {
    let mut writer = Writer::with_options(Vec::new(), options).expect("header");
    for p in packets {
        writer
            .write_udp(p.timestamp_ns, p.src, p.dst, &p.payload)
            .expect("write");
    }
    writer.into_inner()
}

#[test]
fn writer_round_trips_in_both_byte_orders_and_both_resolutions() {
    let packets = sample_packets(20);
    for byte_order in [ByteOrder::Little, ByteOrder::Big] {
        for resolution in [
            TimestampResolution::Microsecond,
            TimestampResolution::Nanosecond,
        ] {
            let bytes = write(
                WriterOptions {
                    resolution,
                    byte_order,
                },
                &packets,
            );
            let reader = Reader::new(bytes.as_slice()).expect("header");
            assert_eq!(
                reader.format(),
                CaptureFormat::Pcap {
                    byte_order,
                    resolution,
                    link_type: LinkType::Ethernet
                }
            );
            let (got, error, counters) = read_all(&bytes, &Filter::ANY);
            assert!(error.is_none(), "{error:?}");
            let expected: Vec<Owned> = packets
                .iter()
                .map(|p| Owned {
                    timestamp_ns: match resolution {
                        TimestampResolution::Microsecond => p.timestamp_ns / 1000 * 1000,
                        TimestampResolution::Nanosecond => p.timestamp_ns,
                    },
                    ..p.clone()
                })
                .collect();
            assert_eq!(got, expected, "{byte_order:?} {resolution:?}");
            assert_eq!(counters.frames_read, 20);
            assert_eq!(counters.udp_delivered, 20);
        }
    }
}

#[test]
fn writer_headers_are_valid_ethernet_ipv4_udp_with_correct_checksums() {
    let packets = sample_packets(3);
    let bytes = write(WriterOptions::default(), &packets);
    // Walk the file by hand, per the pcap spec.
    assert_eq!(&bytes[0..4], &[0xd4, 0xc3, 0xb2, 0xa1]);
    assert_eq!(u32::from_le_bytes(bytes[20..24].try_into().unwrap()), 1);
    let mut at = 24;
    for (i, p) in packets.iter().enumerate() {
        let caplen = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap()) as usize;
        let origlen = u32::from_le_bytes(bytes[at + 12..at + 16].try_into().unwrap()) as usize;
        assert_eq!((caplen, origlen), (14 + 20 + 8 + p.payload.len(), caplen));
        let frame = &bytes[at + 16..at + 16 + caplen];
        assert_eq!(&frame[12..14], &[0x08, 0x00], "EtherType IPv4");
        let ip = &frame[14..34];
        assert_eq!(ip[0], 0x45);
        assert_eq!(
            u16::from_be_bytes([ip[2], ip[3]]) as usize,
            20 + 8 + p.payload.len()
        );
        assert_eq!(
            u16::from_be_bytes([ip[4], ip[5]]),
            i as u16,
            "identification counts up"
        );
        assert_eq!(ip[6] & 0x40, 0x40, "don't fragment");
        assert_eq!(ip[9], 17);
        assert_eq!(ones_complement_sum(ip, 0), 0xffff, "IPv4 header checksum");
        assert_eq!(&ip[12..16], &p.src.ip().octets());
        assert_eq!(&ip[16..20], &p.dst.ip().octets());
        let udp = &frame[34..];
        assert_eq!(u16::from_be_bytes([udp[0], udp[1]]), p.src.port());
        assert_eq!(u16::from_be_bytes([udp[2], udp[3]]), p.dst.port());
        assert_eq!(
            u16::from_be_bytes([udp[4], udp[5]]) as usize,
            8 + p.payload.len()
        );
        // UDP checksum over the pseudo-header (RFC 768) verifies to all ones.
        let mut pseudo = Vec::new();
        pseudo.extend_from_slice(&ip[12..20]);
        pseudo.extend_from_slice(&[0, 17]);
        pseudo.extend_from_slice(&udp[4..6]);
        let sum = u32::from(ones_complement_sum(&pseudo, 0));
        assert_ne!(&udp[6..8], &[0, 0], "checksum present");
        assert_eq!(ones_complement_sum(udp, sum), 0xffff, "UDP checksum");
        assert_eq!(&udp[8..], &p.payload[..]);
        at += 16 + caplen;
    }
    assert_eq!(at, bytes.len());
}

// ---------------------------------------------------------------- containers

#[test]
fn hand_written_classic_pcap_in_every_variant() {
    let frame = ethernet(
        ETHERTYPE_IPV4,
        &ipv4_udp(SENSOR, HOST, 2368, 2368, b"hello"),
    );
    for order in [Order::Little, Order::Big] {
        for nanosecond in [false, true] {
            let fraction = if nanosecond { 123_456_789 } else { 123_456 };
            let bytes = classic_pcap(
                order,
                nanosecond,
                LINKTYPE_ETHERNET,
                &[Record::new(1_600_000_000, fraction, frame.clone())],
            );
            let (got, error, _) = read_all(&bytes, &Filter::ANY);
            assert!(error.is_none());
            let expected_ns =
                1_600_000_000 * 1_000_000_000 + if nanosecond { 123_456_789 } else { 123_456_000 };
            assert_eq!(got.len(), 1);
            assert_eq!(
                got[0].timestamp_ns, expected_ns,
                "{order:?} ns={nanosecond}"
            );
            assert_eq!(got[0].payload, b"hello");
            assert_eq!(got[0].src, SocketAddrV4::new(SENSOR, 2368));
        }
    }
}

/// A pcapng capture: little-endian section (default and nanosecond interfaces, an
/// unknown block, a name resolution block, a simple packet block, statistics), then
/// a big-endian section with a binary (2^-10 s) resolution.
#[test]
fn hand_written_pcapng_with_unknown_blocks_and_timestamp_resolutions() {
    let le = Order::Little;
    let be = Order::Big;
    let pkt = |n: u8| {
        ethernet(
            ETHERTYPE_IPV4,
            &ipv4_udp(SENSOR, HOST, 7502, 7502, &payload(100 + n as usize, n)),
        )
    };
    let mut bytes = Vec::new();
    bytes.extend(shb(le));
    bytes.extend(idb(le, 1, None)); // interface 0: microseconds
    bytes.extend(block(le, 0x0bad_f00d, &[1, 2, 3, 4, 5, 6, 7, 8])); // unknown type
    bytes.extend(idb(le, 1, Some(9))); // interface 1: nanoseconds
    bytes.extend(block(le, 4, &[0, 0, 0, 0])); // name resolution: skipped
    bytes.extend(epb(le, 0, 1_600_000_000_000_001, &pkt(0)));
    bytes.extend(epb(le, 1, 1_600_000_000_000_000_002, &pkt(1)));
    bytes.extend(spb(le, &pkt(2))); // no timestamp: the previous packet's
    bytes.extend(block(le, 5, &[0; 20])); // interface statistics: skipped
    bytes.extend(shb(be));
    bytes.extend(idb(be, 1, Some(0x80 | 10))); // 1/1024 s
    bytes.extend(epb(be, 0, 1_600_000_000 * 1024 + 512, &pkt(3)));

    let reader = Reader::new(bytes.as_slice()).expect("header");
    assert_eq!(reader.format(), CaptureFormat::PcapNg);
    let (got, error, counters) = read_all(&bytes, &Filter::ANY);
    assert!(error.is_none(), "{error:?}");
    let stamps: Vec<u64> = got.iter().map(|p| p.timestamp_ns).collect();
    assert_eq!(
        stamps,
        [
            1_600_000_000_000_001_000,
            1_600_000_000_000_000_002,
            1_600_000_000_000_000_002,
            1_600_000_000_500_000_000,
        ]
    );
    for (n, p) in got.iter().enumerate() {
        assert_eq!(p.payload, payload(100 + n, n as u8));
        assert_eq!(p.dst, SocketAddrV4::new(HOST, 7502));
    }
    assert_eq!(counters.blocks_skipped, 3);
    assert_eq!(counters.frames_read, 4);
}

#[test]
fn pcapng_packet_on_an_undescribed_interface_is_corrupt() {
    let le = Order::Little;
    let frame = ethernet(ETHERTYPE_IPV4, &ipv4_udp(SENSOR, HOST, 1, 2, b"x"));
    let mut bytes = shb(le);
    bytes.extend(idb(le, 1, None));
    bytes.extend(epb(le, 0, 0, &frame));
    let offset = bytes.len() as u64;
    bytes.extend(epb(le, 1, 0, &frame));
    let (got, error, _) = read_all(&bytes, &Filter::ANY);
    assert_eq!(got.len(), 1);
    match error {
        Some(PcapError::Corrupt {
            offset: o,
            reason:
                CorruptReason::UnknownInterface {
                    interface_id: 1,
                    interfaces: 1,
                },
        }) => {
            assert_eq!(o, offset)
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn pcapng_interface_with_unsupported_link_type_is_counted_and_skipped() {
    let le = Order::Little;
    let frame = ethernet(ETHERTYPE_IPV4, &ipv4_udp(SENSOR, HOST, 1, 2, b"x"));
    let mut bytes = shb(le);
    bytes.extend(idb(le, 189, None)); // USB: not decoded
    bytes.extend(idb(le, 1, None));
    bytes.extend(epb(le, 0, 0, &[0; 48]));
    bytes.extend(epb(le, 1, 0, &frame));
    let (got, error, counters) = read_all(&bytes, &Filter::ANY);
    assert!(error.is_none());
    assert_eq!(got.len(), 1);
    assert_eq!(counters.unsupported_link_skipped, 1);
}

// ---------------------------------------------------------------- link layers

fn one_udp_frame(link_type: u32, frame: Vec<u8>) -> (Vec<Owned>, Counters) {
    let bytes = classic_pcap(Order::Little, false, link_type, &[Record::new(5, 6, frame)]);
    let (got, error, counters) = read_all(&bytes, &Filter::ANY);
    assert!(error.is_none(), "{error:?}");
    (got, counters)
}

fn assert_one_hello(got: &[Owned]) {
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].payload, b"hello");
    assert_eq!(got[0].src, SocketAddrV4::new(SENSOR, 2368));
    assert_eq!(got[0].dst, SocketAddrV4::new(HOST, 2369));
    assert_eq!(got[0].timestamp_ns, 5_000_006_000);
}

#[test]
fn linux_cooked_sll_and_sll2() {
    let ip = ipv4_udp(SENSOR, HOST, 2368, 2369, b"hello");
    assert_one_hello(&one_udp_frame(LINKTYPE_LINUX_SLL, sll(ETHERTYPE_IPV4, &ip)).0);
    assert_one_hello(&one_udp_frame(LINKTYPE_LINUX_SLL2, sll2(ETHERTYPE_IPV4, &ip)).0);
    // Non-IPv4 protocols in either are counted.
    let (got, c) = one_udp_frame(LINKTYPE_LINUX_SLL2, sll2(ETHERTYPE_ARP, &arp()));
    assert!(got.is_empty());
    assert_eq!(c.non_ipv4_skipped, 1);
    let (got, c) = one_udp_frame(LINKTYPE_LINUX_SLL2, vec![0; 10]); // shorter than the header
    assert!(got.is_empty());
    assert_eq!(c.malformed_skipped, 1);
}

#[test]
fn raw_ip_and_raw_ipv4() {
    let ip = ipv4_udp(SENSOR, HOST, 2368, 2369, b"hello");
    assert_one_hello(&one_udp_frame(LINKTYPE_RAW, ip.clone()).0);
    assert_one_hello(&one_udp_frame(LINKTYPE_IPV4, ip).0);
    // A raw IPv6 packet (version 6, 40-byte header, no next header).
    let (got, c) = one_udp_frame(LINKTYPE_RAW, ipv6_empty());
    assert!(got.is_empty());
    assert_eq!(c.non_ipv4_skipped, 1);
}

#[test]
fn one_and_two_vlan_tags() {
    let ip = ipv4_udp(SENSOR, HOST, 2368, 2369, b"hello");
    let single = ethernet_tagged(&[(TPID_8021Q, 100)], ETHERTYPE_IPV4, &ip);
    assert_one_hello(&one_udp_frame(LINKTYPE_ETHERNET, single).0);
    let qinq = ethernet_tagged(
        &[(TPID_8021AD, 200), (TPID_8021Q, 100)],
        ETHERTYPE_IPV4,
        &ip,
    );
    assert_one_hello(&one_udp_frame(LINKTYPE_ETHERNET, qinq).0);
    let double_8021q =
        ethernet_tagged(&[(TPID_8021Q, 200), (TPID_8021Q, 100)], ETHERTYPE_IPV4, &ip);
    assert_one_hello(&one_udp_frame(LINKTYPE_ETHERNET, double_8021q).0);
}

#[test]
fn ethernet_padding_and_fcs_after_the_ip_packet_are_ignored() {
    let mut frame = ethernet(
        ETHERTYPE_IPV4,
        &ipv4_udp(SENSOR, HOST, 2368, 2369, b"hello"),
    );
    frame.extend_from_slice(&[0; 8]); // padding to 60 bytes, say, then an FCS
    frame.extend_from_slice(&[0xde, 0xad, 0xbe, 0xef]);
    assert_one_hello(&one_udp_frame(LINKTYPE_ETHERNET, frame).0);
}

#[test]
fn non_ipv4_non_udp_malformed_and_snapped_frames_are_counted() {
    let mut tcp_header = [0u8; 20];
    tcp_header[12] = 0x50; // data offset: 5 words
    let udp_frame = ethernet(
        ETHERTYPE_IPV4,
        &ipv4_udp(SENSOR, HOST, 1, 2, &payload(200, 1)),
    );
    let mut bad_udp_len = udp_frame.clone();
    bad_udp_len[14 + 20 + 4..14 + 20 + 6].copy_from_slice(&4u16.to_be_bytes()); // < 8
    let mut snapped = Record::new(0, 0, udp_frame[..100].to_vec());
    snapped.original_len = Some(udp_frame.len() as u32);
    let records = vec![
        Record::new(0, 0, ethernet(ETHERTYPE_ARP, &arp())),
        Record::new(0, 0, ethernet(ETHERTYPE_IPV6, &ipv6_empty())),
        Record::new(
            0,
            0,
            ethernet(
                ETHERTYPE_IPV4,
                &ipv4(SENSOR, HOST, PROTO_TCP, 1, 0, false, &tcp_header),
            ),
        ),
        Record::new(0, 0, ethernet(ETHERTYPE_IPV4, &[0x45, 0, 0])), // IPv4 header cut short
        Record::new(0, 0, bad_udp_len),
        snapped,
        Record::new(0, 0, udp_frame),
    ];
    let (got, error, c) = read_all(&ethernet_pcap(&records), &Filter::ANY);
    assert!(error.is_none());
    assert_eq!(got.len(), 1);
    assert_eq!(c.frames_read, 7);
    assert_eq!(c.non_ipv4_skipped, 2);
    assert_eq!(c.non_udp_skipped, 1);
    assert_eq!(c.malformed_skipped, 2);
    assert_eq!(c.snapped_skipped, 1);
    assert_eq!(c.udp_delivered, 1);
}

// ---------------------------------------------------------------- fragments

#[test]
fn ipv4_fragments_out_of_order_reassemble_to_the_original() {
    let original = payload(3000, 9);
    let frags = ipv4_udp_fragments(SENSOR, HOST, 7502, 7502, 0x1234, &original, 1480);
    assert_eq!(frags.len(), 3);
    let other = ethernet(ETHERTYPE_IPV4, &ipv4_udp(SENSOR, HOST, 7503, 7503, b"imu"));
    let records: Vec<Record> = [
        (1, ethernet(ETHERTYPE_IPV4, &frags[2])),
        (2, other),
        (3, ethernet(ETHERTYPE_IPV4, &frags[0])),
        (4, ethernet(ETHERTYPE_IPV4, &frags[1])),
    ]
    .into_iter()
    .map(|(us, frame)| Record::new(10, us, frame))
    .collect();
    let (got, error, c) = read_all(&ethernet_pcap(&records), &Filter::ANY);
    assert!(error.is_none());
    assert_eq!(got.len(), 2);
    assert_eq!(got[0].payload, b"imu");
    assert_eq!(got[1].payload, original);
    assert_eq!(got[1].src, SocketAddrV4::new(SENSOR, 7502));
    assert_eq!(got[1].dst, SocketAddrV4::new(HOST, 7502));
    assert_eq!(
        got[1].timestamp_ns, 10_000_004_000,
        "stamped by the completing fragment"
    );
    assert_eq!(c.fragments_received, 3);
    assert_eq!(c.datagrams_reassembled, 1);
    assert_eq!((c.fragments_pending, c.datagrams_pending), (0, 0));

    // The port filter applies to the reassembled datagram.
    let filter = Filter {
        dst_port: Some(7502),
        ..Filter::ANY
    };
    let (got, _, c) = read_all(&ethernet_pcap(&records), &filter);
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].payload, original);
    assert_eq!(c.filtered_out, 1);
}

#[test]
fn duplicate_fragments_still_reassemble_and_conflicting_ones_are_dropped() {
    let original = payload(2000, 3);
    let frags = ipv4_udp_fragments(SENSOR, HOST, 1, 2, 7, &original, 1000);
    let frame = |f: &Vec<u8>| Record::new(0, 0, ethernet(ETHERTYPE_IPV4, f));
    let (got, _, c) = read_all(
        &ethernet_pcap(&[
            frame(&frags[0]),
            frame(&frags[0]),
            frame(&frags[2]),
            frame(&frags[1]),
        ]),
        &Filter::ANY,
    );
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].payload, original);
    assert_eq!(c.fragments_received, 4);

    let mut forged = frags[1].clone();
    let last = forged.len() - 1;
    forged[last] ^= 0xff; // same range, different bytes
    let (got, _, c) = read_all(
        &ethernet_pcap(&[
            frame(&frags[0]),
            frame(&frags[1]),
            frame(&forged),
            frame(&frags[2]),
        ]),
        &Filter::ANY,
    );
    assert!(got.is_empty());
    assert_eq!(c.datagrams_inconsistent, 1);
}

#[test]
fn fragments_that_never_complete_are_bounded_counted_and_dropped() {
    let limits = ReassemblyLimits {
        max_datagrams_in_flight: 4,
        ..ReassemblyLimits::default()
    };
    let mut records = Vec::new();
    for id in 0..100u16 {
        // The first two of three fragments; the last never comes.
        let frags = ipv4_udp_fragments(SENSOR, HOST, 1, 2, id, &payload(2000, id as u8), 800);
        records.push(Record::new(0, 0, ethernet(ETHERTYPE_IPV4, &frags[0])));
        records.push(Record::new(0, 0, ethernet(ETHERTYPE_IPV4, &frags[1])));
        // A whole datagram after each, so every next_udp returns and we can look.
        records.push(Record::new(
            0,
            0,
            ethernet(ETHERTYPE_IPV4, &ipv4_udp(SENSOR, HOST, 3, 4, b"tick")),
        ));
    }
    // And a good fragmented datagram at the end: evicting the oldest makes room.
    let good = payload(2000, 77);
    for f in ipv4_udp_fragments(SENSOR, HOST, 1, 2, 999, &good, 800) {
        records.push(Record::new(0, 0, ethernet(ETHERTYPE_IPV4, &f)));
    }
    let bytes = ethernet_pcap(&records);
    let mut reader = Reader::with_limits(bytes.as_slice(), limits).expect("header");
    let mut ticks = 0;
    let mut last = Vec::new();
    while let Some(packet) = reader.next_udp(&Filter::ANY) {
        let packet = packet.expect("packet");
        if packet.payload == b"tick" {
            ticks += 1;
        } else {
            last = packet.payload.to_vec();
        }
        let c = reader.counters();
        assert!(c.datagrams_pending <= 4, "{c:?}");
        assert!(c.fragments_pending <= 8, "{c:?}");
    }
    assert_eq!(ticks, 100);
    assert_eq!(last, good);
    let c = reader.counters();
    assert_eq!(c.datagrams_reassembled, 1);
    assert_eq!(c.datagrams_evicted + c.datagrams_expired, 100);
    assert_eq!(
        c.datagrams_evicted, 97,
        "three still held at the end of the capture"
    );
    assert_eq!(c.fragments_dropped, 200);
    assert_eq!(c.fragments_received, 203);
    assert_eq!((c.fragments_pending, c.datagrams_pending), (0, 0));
}

#[test]
fn incomplete_datagrams_expire_by_age_in_frames_and_in_time() {
    let frags = ipv4_udp_fragments(SENSOR, HOST, 1, 2, 1, &payload(2000, 1), 1000);
    let tick = ethernet(ETHERTYPE_IPV4, &ipv4_udp(SENSOR, HOST, 3, 4, b"tick"));
    // By frames: the rest arrives 5 frames later, with a limit of 3.
    let mut records = vec![Record::new(0, 0, ethernet(ETHERTYPE_IPV4, &frags[0]))];
    records.extend((0..5).map(|_| Record::new(0, 0, tick.clone())));
    records.push(Record::new(0, 0, ethernet(ETHERTYPE_IPV4, &frags[1])));
    records.push(Record::new(0, 0, ethernet(ETHERTYPE_IPV4, &frags[2])));
    let by_frames = ReassemblyLimits {
        max_age_frames: 3,
        ..ReassemblyLimits::default()
    };
    let (got, _, c) = read_all_with(&ethernet_pcap(&records), &Filter::ANY, by_frames);
    assert_eq!(got.len(), 5, "only the ticks");
    assert_eq!(
        c.datagrams_expired, 2,
        "the first part for age, the rest at the end"
    );
    let (got, _, c) = read_all(&ethernet_pcap(&records), &Filter::ANY);
    assert_eq!(got.len(), 6, "default limits wait long enough");
    assert_eq!(c.datagrams_expired, 0);

    // By time: the rest arrives 2 s later; the default limit is 1 s.
    let records = vec![
        Record::new(100, 0, ethernet(ETHERTYPE_IPV4, &frags[0])),
        Record::new(102, 0, ethernet(ETHERTYPE_IPV4, &frags[1])),
        Record::new(102, 1, ethernet(ETHERTYPE_IPV4, &frags[2])),
    ];
    let (got, _, c) = read_all(&ethernet_pcap(&records), &Filter::ANY);
    assert!(got.is_empty());
    assert_eq!(c.datagrams_expired, 2);
}

#[test]
fn fragments_from_a_filtered_source_are_not_held() {
    let frags = ipv4_udp_fragments(OTHER_SENSOR, HOST, 1, 2, 1, &payload(2000, 1), 1000);
    let records: Vec<Record> = frags
        .iter()
        .map(|f| Record::new(0, 0, ethernet(ETHERTYPE_IPV4, f)))
        .collect();
    let filter = Filter {
        src_addr: Some(SENSOR),
        ..Filter::ANY
    };
    let (got, _, c) = read_all(&ethernet_pcap(&records), &filter);
    assert!(got.is_empty());
    assert_eq!(c.filtered_out, 3);
    assert_eq!(c.fragments_received, 0);
}

// ---------------------------------------------------------------- damage

fn five_packets() -> (Vec<u8>, Vec<usize>) {
    let packets = sample_packets(5);
    let bytes = write(WriterOptions::default(), &packets);
    // Start offset of each record.
    let mut starts = Vec::new();
    let mut at = 24;
    for p in &packets {
        starts.push(at);
        at += 16 + 42 + p.payload.len();
    }
    (bytes, starts)
}

#[test]
fn truncated_in_a_record_delivers_everything_before_then_one_error() {
    let (bytes, starts) = five_packets();
    // Cut in the middle of record 3's data, and in the middle of its header.
    for (cut, available) in [(starts[3] + 16 + 100, 116), (starts[3] + 7, 7)] {
        let (got, error, c) = read_all(&bytes[..cut], &Filter::ANY);
        assert_eq!(got.len(), 3);
        assert_eq!(c.frames_read, 3);
        let error = error.expect("an error");
        match &error {
            PcapError::Truncated {
                offset,
                item: TruncatedItem::Record,
                available_bytes,
                needed_bytes,
            } => {
                assert_eq!(*offset, starts[3] as u64);
                assert_eq!(*available_bytes, available);
                assert!(*needed_bytes > *available_bytes);
            }
            other => panic!("{other:?}"),
        }
        let message = error.to_string();
        assert!(
            message.contains(&format!("byte offset {}", starts[3])),
            "{message}"
        );
    }
    // Cut exactly at a record boundary: a clean end, no error.
    let (got, error, _) = read_all(&bytes[..starts[3]], &Filter::ANY);
    assert_eq!(got.len(), 3);
    assert!(error.is_none());
}

#[test]
fn truncated_pcapng_block_names_its_offset() {
    let le = Order::Little;
    let frame = ethernet(
        ETHERTYPE_IPV4,
        &ipv4_udp(SENSOR, HOST, 1, 2, &payload(500, 0)),
    );
    let mut bytes = shb(le);
    bytes.extend(idb(le, 1, None));
    bytes.extend(epb(le, 0, 0, &frame));
    let start = bytes.len();
    bytes.extend(epb(le, 0, 0, &frame));
    let (got, error, _) = read_all(&bytes[..start + 300], &Filter::ANY);
    assert_eq!(got.len(), 1);
    match error {
        Some(PcapError::Truncated {
            offset,
            item: TruncatedItem::Block,
            available_bytes: 300,
            ..
        }) => {
            assert_eq!(offset, start as u64)
        }
        other => panic!("{other:?}"),
    }
    // And in a skipped block.
    let mut skipped = bytes[..start].to_vec();
    skipped.extend(block(le, 0x0bad_f00d, &[0; 64]));
    let (_, error, _) = read_all(&skipped[..skipped.len() - 10], &Filter::ANY);
    assert!(
        matches!(error, Some(PcapError::Truncated { offset, .. }) if offset == start as u64),
        "{error:?}"
    );
}

#[test]
fn corrupt_lengths_are_refused_with_their_offset() {
    let (mut bytes, starts) = five_packets();
    let at = starts[2] + 8;
    bytes[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    let (got, error, _) = read_all(&bytes, &Filter::ANY);
    assert_eq!(got.len(), 2);
    match error {
        Some(PcapError::Corrupt {
            offset,
            reason: CorruptReason::RecordTooLarge { .. },
        }) => {
            assert_eq!(offset, starts[2] as u64)
        }
        other => panic!("{other:?}"),
    }

    let (mut bytes, starts) = five_packets();
    let at = starts[1] + 4;
    bytes[at..at + 4].copy_from_slice(&1_000_000u32.to_le_bytes());
    let (got, error, _) = read_all(&bytes, &Filter::ANY);
    assert_eq!(got.len(), 1);
    assert!(matches!(
        error,
        Some(PcapError::Corrupt {
            reason: CorruptReason::FractionOutOfRange { .. },
            ..
        })
    ));

    // pcapng: the trailing length disagrees.
    let le = Order::Little;
    let mut bytes = shb(le);
    bytes.extend(idb(le, 1, None));
    let start = bytes.len();
    let mut bad = epb(le, 0, 0, &[0; 60]);
    let n = bad.len();
    bad[n - 4..].copy_from_slice(&4u32.to_le_bytes());
    bytes.extend(bad);
    let (_, error, _) = read_all(&bytes, &Filter::ANY);
    match error {
        Some(
            e @ PcapError::Corrupt {
                reason: CorruptReason::BlockLengthMismatch { .. },
                ..
            },
        ) => {
            assert!(
                e.to_string().contains(&format!("byte offset {start}")),
                "{e}"
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn garbage_magic_is_not_pcap() {
    let error = Reader::new(&b"GIF89a garbage garbage garbage"[..])
        .err()
        .expect("an error");
    assert!(
        matches!(error, PcapError::NotPcap { magic } if &magic == b"GIF8"),
        "{error:?}"
    );
    assert!(error.to_string().contains("47 49 46 38"), "{error}");
    let error = Reader::new(&b""[..]).err().expect("an error");
    assert!(matches!(
        error,
        PcapError::Truncated {
            offset: 0,
            item: TruncatedItem::FileHeader,
            ..
        }
    ));
    let error = Reader::new(&[0xd4, 0xc3, 0xb2, 0xa1, 2, 0][..])
        .err()
        .expect("an error");
    assert!(matches!(
        error,
        PcapError::Truncated {
            offset: 0,
            available_bytes: 6,
            ..
        }
    ));
}

#[test]
fn unsupported_link_type_and_version_are_refused() {
    let bytes = classic_pcap(Order::Little, false, 147, &[]);
    let error = Reader::new(bytes.as_slice()).err().expect("an error");
    assert!(
        matches!(error, PcapError::UnsupportedLinkType { link_type: 147 }),
        "{error:?}"
    );
    let mut bytes = classic_pcap(Order::Little, false, 1, &[]);
    bytes[4] = 3;
    let error = Reader::new(bytes.as_slice()).err().expect("an error");
    assert!(
        matches!(error, PcapError::UnsupportedVersion { major: 3, .. }),
        "{error:?}"
    );
}

#[test]
fn a_failing_source_is_an_io_error_with_the_offset() {
    struct Failing(Cursor<Vec<u8>>);
    impl std::io::Read for Failing {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            if self.0.position() >= 100 {
                return Err(std::io::Error::other("disk on fire"));
            }
            let limit = buf.len().min(100 - self.0.position() as usize);
            self.0.read(&mut buf[..limit])
        }
    }
    let (bytes, _) = five_packets();
    let mut reader = Reader::new(Failing(Cursor::new(bytes))).expect("header");
    match reader.next_udp(&Filter::ANY) {
        Some(Err(PcapError::Io { offset: 100, .. })) => {}
        other => panic!("{other:?}"),
    }
    assert!(reader.next_udp(&Filter::ANY).is_none());
}

// ---------------------------------------------------------------- filters

#[test]
fn filters_by_destination_port_and_source_address() {
    let packets = sample_packets(12);
    let bytes = write(WriterOptions::default(), &packets);
    let cases = [
        Filter::ANY,
        Filter {
            dst_port: Some(8308),
            ..Filter::ANY
        },
        Filter {
            src_addr: Some(OTHER_SENSOR),
            ..Filter::ANY
        },
        Filter {
            dst_port: Some(2368),
            src_addr: Some(SENSOR),
        },
        Filter {
            dst_port: Some(9999),
            ..Filter::ANY
        },
    ];
    for filter in cases {
        let expected: Vec<Owned> = packets
            .iter()
            .filter(|p| filter.matches(p.src, p.dst))
            .map(|p| Owned {
                timestamp_ns: p.timestamp_ns / 1000 * 1000, // a microsecond file
                ..p.clone()
            })
            .collect();
        let (got, error, c) = read_all(&bytes, &filter);
        assert!(error.is_none());
        assert_eq!(got, expected, "{filter:?}");
        assert_eq!(c.filtered_out, (packets.len() - expected.len()) as u64);
    }
    // The cases are not vacuous.
    let count = |f: Filter| packets.iter().filter(|p| f.matches(p.src, p.dst)).count();
    assert_eq!(
        count(Filter {
            dst_port: Some(8308),
            ..Filter::ANY
        }),
        6
    );
    assert_eq!(
        count(Filter {
            src_addr: Some(OTHER_SENSOR),
            ..Filter::ANY
        }),
        4
    );
    assert_eq!(
        count(Filter {
            dst_port: Some(2368),
            src_addr: Some(SENSOR)
        }),
        4
    );
}
