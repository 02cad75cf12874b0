//! Any bytes as a bridge message, read the way `bridge_in` reads one: the header must
//! decode or be refused, a length check must hold before any point is read, and the
//! points read must encode back to the same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use lidarflow_cloud::Point;
use lidarflow_link::{decode_points, encode_frame, LinkHeader, HEADER_BYTES, POINT_BYTES};

/// As many points as `bridge_in` decodes per read.
const CHUNK_POINTS: usize = 512;

fuzz_target!(|data: &[u8]| {
    let Ok(header) = LinkHeader::decode(data) else {
        return;
    };
    if header.check_length(data.len()).is_err() {
        return;
    }
    let body = &data[HEADER_BYTES..];
    let mut chunk = [Point::default(); CHUNK_POINTS];
    let mut points = Vec::new();
    for bytes in body.chunks(CHUNK_POINTS * POINT_BYTES) {
        let n = decode_points(bytes, &mut chunk);
        assert_eq!(
            n * POINT_BYTES,
            bytes.len(),
            "a checked message has whole points"
        );
        points.extend_from_slice(&chunk[..n]);
    }
    assert_eq!(points.len(), header.point_count as usize);
    let mut again = Vec::new();
    encode_frame(&header, &points, &mut again);
    // Header fields round-trip exactly; points compare as bytes (NaN payloads included).
    assert_eq!(again.as_slice(), data);
});
