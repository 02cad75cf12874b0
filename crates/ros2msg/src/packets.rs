//! Lidar packet messages as ROS 2 drivers record them: `velodyne_msgs/msg/VelodyneScan`
//! (a revolution's packets, each `builtin_interfaces/Time stamp` + `uint8[1206] data`,
//! ros-drivers/velodyne's `velodyne_msgs/msg/VelodynePacket.msg`) and ouster-ros's
//! `ouster_sensor_msgs/msg/PacketMsg` (`uint8[] buf`; `ouster_msgs` before its rename),
//! read from CDR without copying the packets.

use crate::cdr::{CdrError, Reader};
use crate::{read_header, Header};

/// The type name of a Velodyne scan message.
pub const VELODYNE_SCAN: &str = "velodyne_msgs/msg/VelodyneScan";

/// The type names of an Ouster packet message: ouster-ros's, and its name before the
/// package was renamed (`ouster_msgs`).
pub const OUSTER_PACKET: [&str; 2] = [
    "ouster_sensor_msgs/msg/PacketMsg",
    "ouster_msgs/msg/PacketMsg",
];

/// Bytes of one Velodyne data packet (`VelodynePacket.data`).
pub const VELODYNE_PACKET_BYTES: usize = 1206;

/// One packet of a scan: its stamp (the driver's receive time) and its UDP payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StampedPacket<'a> {
    /// When the driver received it, ns since the Unix epoch.
    pub stamp_ns: u64,
    /// The 1206-byte UDP payload, as the sensor sent it.
    pub data: &'a [u8],
}

/// A `velodyne_msgs/msg/VelodyneScan`, its packets borrowed from the message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VelodyneScan<'a> {
    /// The scan's stamp and frame.
    pub header: Header<'a>,
    /// Its packets, in order.
    pub packets: Vec<StampedPacket<'a>>,
}

/// Reads a `velodyne_msgs/msg/VelodyneScan` from CDR.
pub fn decode_velodyne_scan(bytes: &[u8]) -> Result<VelodyneScan<'_>, CdrError> {
    let mut r = Reader::new(bytes)?;
    let header = read_header(&mut r)?;
    let n = r.sequence_len(8 + VELODYNE_PACKET_BYTES, "packets")?;
    let mut packets = Vec::with_capacity(n);
    for _ in 0..n {
        let sec = r.i32("packet stamp.sec")?;
        let nanosec = r.u32("packet stamp.nanosec")?;
        let stamp = crate::Time { sec, nanosec };
        packets.push(StampedPacket {
            stamp_ns: stamp.to_ns(),
            data: r.bytes(VELODYNE_PACKET_BYTES, "packet data")?,
        });
    }
    Ok(VelodyneScan { header, packets })
}

/// Reads an Ouster `PacketMsg` from CDR: the UDP payload, borrowed.
pub fn decode_ouster_packet(bytes: &[u8]) -> Result<&[u8], CdrError> {
    Reader::new(bytes)?.byte_sequence("buf")
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A scan laid out by hand as CDR: header, count, then per packet a stamp and 1206
    /// bytes, the next stamp aligned to 4 (two padding bytes after each packet).
    fn scan_bytes(packets: &[(i32, u32, u8)]) -> Vec<u8> {
        let mut b = crate::CDR_LE_HEADER.to_vec();
        b.extend(7i32.to_le_bytes());
        b.extend(8u32.to_le_bytes());
        b.extend(9u32.to_le_bytes());
        b.extend(b"velodyne\0\0\0\0"); // 9 bytes, padded to 12
        b.extend((packets.len() as u32).to_le_bytes());
        for &(sec, nanosec, fill) in packets {
            while !(b.len() - 4).is_multiple_of(4) {
                b.push(0);
            }
            b.extend(sec.to_le_bytes());
            b.extend(nanosec.to_le_bytes());
            b.extend([fill; VELODYNE_PACKET_BYTES]);
        }
        b
    }

    #[test]
    fn a_scans_packets_come_out_with_their_stamps_across_the_padding() {
        let bytes = scan_bytes(&[(1, 5, 0xAA), (2, 6, 0xBB)]);
        assert_eq!(bytes.len(), 4 + 28 + 1214 + 2 + 1214);
        let scan = decode_velodyne_scan(&bytes).unwrap();
        assert_eq!(scan.header.frame_id, "velodyne");
        assert_eq!(scan.header.stamp.to_ns(), 7_000_000_008);
        assert_eq!(scan.packets.len(), 2);
        assert_eq!(scan.packets[0].stamp_ns, 1_000_000_005);
        assert_eq!(scan.packets[1].stamp_ns, 2_000_000_006);
        assert!(scan.packets[0].data.iter().all(|&v| v == 0xAA));
        assert!(scan.packets[1].data.iter().all(|&v| v == 0xBB));
        for len in 0..bytes.len() {
            assert!(decode_velodyne_scan(&bytes[..len]).is_err(), "length {len}");
        }
        // A count the bytes cannot hold is refused before allocating.
        let mut hostile = bytes.clone();
        hostile[28..32].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode_velodyne_scan(&hostile).is_err());
    }

    #[test]
    fn an_ouster_packet_is_its_buffer() {
        let mut b = crate::CDR_LE_HEADER.to_vec();
        b.extend(3u32.to_le_bytes());
        b.extend([1, 2, 3]);
        assert_eq!(decode_ouster_packet(&b).unwrap(), &[1, 2, 3]);
        assert!(decode_ouster_packet(&b[..9]).is_err());
    }
}
