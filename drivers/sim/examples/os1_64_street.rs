//! Simulates an Ouster OS1-64 (1024x10) driving down the street and reports how fast
//! that ran against real time; with an output folder, also writes the sensor metadata
//! (`metadata.json`) and the packets (raw, concatenated) there.
//!
//! `cargo run --release -p lidarflow-sim --example os1_64_street -- [SECONDS] [OUT_DIR]`

use std::error::Error;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::time::Instant;

use lidarflow_sim::{Echo, GroundTruth, OusterConfig, OusterSimulator, Scene, Trajectory};

fn main() -> Result<(), Box<dyn Error>> {
    let mut args = std::env::args().skip(1);
    let seconds: f64 = args.next().map_or(Ok(10.0), |s| s.parse())?;
    let out_dir = args.next().map(PathBuf::from);
    let mut sim = OusterSimulator::new(
        Scene::street(1),
        Trajectory::street(),
        OusterConfig::default(),
    )?;
    let packets = (seconds * sim.packets_per_second()).round() as u64;
    let mut raw = match &out_dir {
        Some(dir) => {
            std::fs::create_dir_all(dir)?;
            std::fs::write(dir.join("metadata.json"), sim.metadata_json())?;
            Some(BufWriter::new(File::create(dir.join("packets.bin"))?))
        }
        None => None,
    };
    let mut packet = vec![0u8; sim.packet_bytes()];
    let mut truth = vec![GroundTruth::default(); sim.pixels_per_packet()];
    let (mut returns, mut dropped) = (0usize, 0usize);
    let started = Instant::now();
    for _ in 0..packets {
        sim.next_packet(&mut packet, &mut truth)?;
        returns += truth.iter().filter(|t| t.echo == Echo::Hit).count();
        dropped += truth.iter().filter(|t| t.echo == Echo::Dropout).count();
        if let Some(raw) = &mut raw {
            raw.write_all(&packet)?;
        }
    }
    if let Some(raw) = &mut raw {
        raw.flush()?;
    }
    let elapsed = started.elapsed().as_secs_f64();
    println!(
        "{seconds} s of OS1-64 1024x10: {packets} packets ({returns} returns, {dropped} dropouts) \
         in {elapsed:.2} s = {:.1}x real time",
        seconds / elapsed
    );
    Ok(())
}
