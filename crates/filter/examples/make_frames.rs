//! Writes the benchmark inputs: a simulated VLP-16 street frame and several consecutive
//! frames merged into one larger cloud, as raw `Point` files (see `bench/filter/README.md`).
//!
//! `cargo run --release -p lidarflow-filter --example make_frames -- OUT_DIR [MERGED]`

#[path = "../tests/common/frames.rs"]
mod frames;

use std::io::Write;
use std::path::Path;

use lidarflow_cloud::Point;

/// Revolutions merged into the large cloud when not given: five VLP-16 revolutions of
/// the street are about 139 k points.
const DEFAULT_MERGED_FRAMES: usize = 5;

/// File magic of the raw point files: "LFPT", then the point count (u64 LE), then
/// `count` 24-byte little-endian `Point`s (x y z f32, intensity u16, ring u8,
/// return_index u8, time_offset_ns u32, cluster u16, label u8, sensor u8).
const MAGIC: &[u8; 4] = b"LFPT";

fn write_points(path: &Path, points: &[Point]) -> std::io::Result<()> {
    let mut bytes = Vec::with_capacity(12 + points.len() * 24);
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&(points.len() as u64).to_le_bytes());
    for p in points {
        bytes.extend_from_slice(&p.x.to_le_bytes());
        bytes.extend_from_slice(&p.y.to_le_bytes());
        bytes.extend_from_slice(&p.z.to_le_bytes());
        bytes.extend_from_slice(&p.intensity.to_le_bytes());
        bytes.push(p.ring);
        bytes.push(p.return_index);
        bytes.extend_from_slice(&p.time_offset_ns.to_le_bytes());
        bytes.extend_from_slice(&p.cluster.to_le_bytes());
        bytes.push(p.label);
        bytes.push(p.sensor);
    }
    std::fs::File::create(path)?.write_all(&bytes)
}

fn main() -> std::io::Result<()> {
    let mut args = std::env::args().skip(1);
    let out = args.next().unwrap_or_else(|| ".".to_owned());
    let merged_frames = args
        .next()
        .and_then(|s| s.parse().ok())
        .unwrap_or(DEFAULT_MERGED_FRAMES);
    let out = Path::new(&out);
    std::fs::create_dir_all(out)?;
    let frames = frames::street_frames(1);
    let Some(first) = frames.first() else {
        return Err(std::io::Error::other(
            "the simulator made no complete frame",
        ));
    };
    write_points(&out.join("vlp16.bin"), first)?;
    let merged = frames::merged_street_cloud(merged_frames.max(1));
    write_points(&out.join("merged.bin"), &merged)?;
    println!(
        "wrote {} ({} points) and {} ({} points, {} frames)",
        out.join("vlp16.bin").display(),
        first.len(),
        out.join("merged.bin").display(),
        merged.len(),
        merged_frames.max(1)
    );
    Ok(())
}
