//! Test helpers: a tiny classic-pcap walker, a collecting sink and a packet builder.
#![allow(dead_code)]

use std::path::PathBuf;

use lidarflow_velodyne::{FrameInfo, FrameSink, Point, PointSink, DATA_PACKET_LEN};

/// `../../../shared/data/velodyne` beside the checkout, or `None` (with a message) when
/// absent: the captures are not part of the repository.
pub fn data_dir() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/velodyne");
    if dir.is_dir() {
        Some(dir)
    } else {
        println!("SKIPPED: capture folder {} not found", dir.display());
        None
    }
}

/// A data file of the capture folder, or `None` (with a message) when the folder is
/// absent. A folder without the file fails the test: a misnamed capture must not turn a
/// test into one that checks nothing.
pub fn data_file(name: &str) -> Option<PathBuf> {
    let path = data_dir()?.join(name);
    assert!(
        path.is_file(),
        "{} is missing from the capture folder",
        path.display()
    );
    Some(path)
}

/// One UDP datagram of a capture.
pub struct UdpRecord {
    /// Capture time, ns since the epoch.
    pub time_ns: u64,
    pub dst_port: u16,
    pub payload: Vec<u8>,
}

/// Classic libpcap (little-endian, µs or ns magic), Ethernet + IPv4 + UDP only: enough for
/// the shared captures. Panics on anything else (test-only).
pub fn read_pcap(path: &std::path::Path) -> Vec<UdpRecord> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let u32_at =
        |o: usize| u32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
    let frac_ns = match u32_at(0) {
        0xA1B2_C3D4 => 1_000,
        0xA1B2_3C4D => 1,
        magic => panic!(
            "{}: not a little-endian classic pcap (magic {magic:08x})",
            path.display()
        ),
    };
    assert_eq!(u32_at(20), 1, "link type must be Ethernet");
    let mut records = Vec::new();
    let mut offset = 24;
    while offset + 16 <= bytes.len() {
        let seconds = u64::from(u32_at(offset));
        let fraction = u64::from(u32_at(offset + 4));
        let captured = u32_at(offset + 8) as usize;
        let frame = &bytes[offset + 16..offset + 16 + captured];
        offset += 16 + captured;
        if frame.len() < 42 || frame[12..14] != [0x08, 0x00] {
            continue;
        }
        let ip = &frame[14..];
        let ihl = usize::from(ip[0] & 0x0F) * 4;
        if ip[9] != 17 || ip.len() < ihl + 8 {
            continue;
        }
        let udp = &ip[ihl..];
        let dst_port = u16::from_be_bytes([udp[2], udp[3]]);
        let udp_len = usize::from(u16::from_be_bytes([udp[4], udp[5]]));
        let end = udp_len.clamp(8, udp.len());
        records.push(UdpRecord {
            time_ns: seconds * 1_000_000_000 + fraction * frac_ns,
            dst_port,
            payload: udp[8..end].to_vec(),
        });
    }
    records
}

/// Collects every frame with its points (allocates: tests only).
#[derive(Default)]
pub struct CollectSink {
    pub current: Vec<Point>,
    pub frames: Vec<(FrameInfo, Vec<Point>)>,
    /// Refuse points beyond this many per frame.
    pub capacity: Option<usize>,
}

impl PointSink for CollectSink {
    fn push(&mut self, point: Point) -> bool {
        if self.capacity.is_some_and(|c| self.current.len() >= c) {
            return false;
        }
        self.current.push(point);
        true
    }
}

impl FrameSink for CollectSink {
    fn finish(&mut self, frame: &FrameInfo) {
        assert_eq!(
            frame.points,
            self.current.len(),
            "FrameInfo.points matches the pushes"
        );
        self.frames
            .push((*frame, std::mem::take(&mut self.current)));
    }
}

/// Frames written in place into fixed room of `capacity` points per frame (a sink that
/// offers `spare` / `commit`, as a loaned iceoryx2 sample does: the decoder's column
/// path); allocates per frame: tests only.
pub struct RoomSink {
    room: Vec<Point>,
    len: usize,
    pub frames: Vec<(FrameInfo, Vec<Point>)>,
}

impl RoomSink {
    pub fn new(capacity: usize) -> Self {
        Self {
            room: vec![Point::default(); capacity],
            len: 0,
            frames: Vec::new(),
        }
    }
}

impl PointSink for RoomSink {
    fn push(&mut self, point: Point) -> bool {
        match self.room.get_mut(self.len) {
            Some(slot) => {
                *slot = point;
                self.len += 1;
                true
            }
            None => false,
        }
    }

    fn spare(&mut self) -> &mut [Point] {
        &mut self.room[self.len..]
    }

    fn commit(&mut self, n: usize) {
        assert!(self.len + n <= self.room.len(), "committed beyond the room");
        self.len += n;
    }
}

impl FrameSink for RoomSink {
    fn finish(&mut self, frame: &FrameInfo) {
        assert_eq!(
            frame.points, self.len,
            "FrameInfo.points matches the writes"
        );
        self.frames.push((*frame, self.room[..self.len].to_vec()));
        self.len = 0;
    }
}

/// Every field of each point as bits, for bit-for-bit comparisons.
pub fn bits(points: &[Point]) -> Vec<[u32; 7]> {
    points
        .iter()
        .map(|p| {
            [
                p.x.to_bits(),
                p.y.to_bits(),
                p.z.to_bits(),
                u32::from(p.intensity) | u32::from(p.ring) << 16,
                p.time_offset_ns,
                u32::from(p.return_index),
                u32::from(p.cluster) | u32::from(p.label) << 16 | u32::from(p.sensor) << 24,
            ]
        })
        .collect()
}

/// Builds synthetic data packets per spec §1.1.
#[derive(Clone)]
pub struct PacketBuilder {
    pub bytes: Vec<u8>,
}

impl PacketBuilder {
    /// All blocks flagged `FF EE`, azimuth 0, no returns; the given mode and product bytes.
    pub fn new(return_mode: u8, product_id: u8) -> Self {
        let mut bytes = vec![0u8; DATA_PACKET_LEN];
        for block in 0..12 {
            bytes[block * 100] = 0xFF;
            bytes[block * 100 + 1] = 0xEE;
        }
        bytes[1204] = return_mode;
        bytes[1205] = product_id;
        Self { bytes }
    }

    pub fn azimuth(mut self, block: usize, azimuth_cdeg: u16) -> Self {
        self.bytes[block * 100 + 2..block * 100 + 4].copy_from_slice(&azimuth_cdeg.to_le_bytes());
        self
    }

    /// Block azimuths `start + step·b` (mod 36000).
    pub fn azimuths(mut self, start_cdeg: u32, step_cdeg: u32) -> Self {
        for block in 0..12 {
            self = self.azimuth(
                block,
                ((start_cdeg + step_cdeg * block as u32) % 36_000) as u16,
            );
        }
        self
    }

    pub fn channel(
        mut self,
        block: usize,
        channel: usize,
        raw_distance: u16,
        reflectivity: u8,
    ) -> Self {
        let o = block * 100 + 4 + 3 * channel;
        self.bytes[o..o + 2].copy_from_slice(&raw_distance.to_le_bytes());
        self.bytes[o + 2] = reflectivity;
        self
    }

    /// The same return in every channel of every block.
    pub fn all_channels(mut self, raw_distance: u16, reflectivity: u8) -> Self {
        for block in 0..12 {
            for channel in 0..32 {
                self = self.channel(block, channel, raw_distance, reflectivity);
            }
        }
        self
    }

    pub fn toh_us(mut self, toh_us: u32) -> Self {
        self.bytes[1200..1204].copy_from_slice(&toh_us.to_le_bytes());
        self
    }

    pub fn build(self) -> Vec<u8> {
        self.bytes
    }
}

/// Azimuth of a point, degrees clockwise from forward (Velodyne's α), 0..360.
pub fn azimuth_deg(p: &Point) -> f64 {
    let a = f64::atan2(-f64::from(p.y), f64::from(p.x)).to_degrees();
    a.rem_euclid(360.0)
}

/// Smallest signed difference `a − b` of two angles, degrees.
pub fn angle_diff_deg(a: f64, b: f64) -> f64 {
    (a - b + 540.0).rem_euclid(360.0) - 180.0
}
