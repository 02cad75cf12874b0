//! `lidarflow sim`: write a simulated drive as a pcap capture plus its ground truth, or
//! (`--rig`) one capture per sensor of a rig plus the robot's ground truth.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use lidarflow_pcap::Writer;
use lidarflow_profile::clock::realtime_ns;
use lidarflow_sim::{OusterSimulator, PacketSimulator, Rig, RigModel, RigSimulator, SimScene};

use crate::ConfigError;
use lidarflow_kinds::ouster::OUSTER_LIDAR_PORT;
use lidarflow_kinds::ouster::{new_ouster_simulator, OusterSimLayout};
use lidarflow_kinds::velodyne::{DATA_PORT, POSITION_PORT};
use lidarflow_sim::{vlp16_simulator, StreetStart};

/// Address the simulated sensor sends from (Velodyne's factory default).
const SENSOR_ADDR: SocketAddrV4 = SocketAddrV4::new(Ipv4Addr::new(192, 168, 1, 201), 2368);
/// Address it sends to (broadcast, as the factory setting does).
const HOST_IP: Ipv4Addr = Ipv4Addr::new(255, 255, 255, 255);

/// Poses per second of a rig's base trajectory (DIR/trajectory.tum): 100 Hz samples
/// the smooth street drive (at most 5 cm apart at 5 m/s) finely enough to interpolate.
const BASE_TRAJECTORY_RATE_HZ: u64 = 100;

/// Arguments of `lidarflow sim`.
#[derive(clap::Args)]
#[command(after_help = "\
With --rig two-lidars the drive is seen by two sensors on one robot: a VLP-16 on the \
roof (xyz_m = [0, 0, 1.9], level) and an OS1-64 1024x10 at the front bumper \
(xyz_m = [3.6, 0, 0.6], rpy_deg = [0, 5, 0]: pitched 5 degrees down). It writes \
DIR/roof/ (capture.pcap, labels.lfgt, trajectory.tum), DIR/front/ (capture.pcap, \
metadata.json, trajectory.tum), each trajectory that sensor's own path; \
DIR/trajectory.tum, the robot base's path (origin on the road under the drive's path, \
x forward, y left, z up); and DIR/rig.toml, the two sensors as graph nodes with their \
mount = { xyz_m, rpy_deg }: decoded with those mounts, both sensors' points are in the \
base frame, and posed by DIR/trajectory.tum in the world. Both captures start at the \
same time.")]
pub struct SimArgs {
    /// Sensor model to simulate: VLP-16, or an Ouster OS0/OS1/OS2 with 16, 32, 64 or
    /// 128 channels (OS1-64, OS2-128, ...; the metadata says OS-1-N whichever).
    #[arg(long, default_value = "VLP-16")]
    pub model: String,
    /// Ouster lidar mode, COLUMNSxRATE: 512x10, 512x20, 1024x10, 1024x20 or 2048x10.
    #[arg(long, default_value = "1024x10", value_name = "WxHZ")]
    pub mode: String,
    /// Simulate a rig of several sensors on one robot instead of one sensor: two-lidars
    /// (a VLP-16 on the roof, an OS1-64 at the front bumper; see below). Replaces
    /// --model and --mode; --rpm sets the VLP-16's.
    #[arg(long, value_name = "RIG", conflicts_with_all = ["model", "mode"])]
    pub rig: Option<String>,
    /// Scene: street or room.
    #[arg(long, default_value = "street")]
    pub scene: String,
    /// Simulated seconds.
    #[arg(long, default_value_t = 20.0)]
    pub seconds: f64,
    /// Rotation rate, rpm (300 to 1200).
    #[arg(long, default_value_t = 600)]
    pub rpm: u32,
    /// Seed of the scene, noise and dropouts.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Street: start at rest and accelerate to 5 m/s at 1 m/s² (a recorded drive's
    /// start), instead of driving at 5 m/s from the first packet.
    #[arg(long)]
    pub from_rest: bool,
    /// Street: where the drive starts, metres along the street (the layout repeats
    /// every 300 m), e.g. to localise a second drive in the first one's map.
    #[arg(long, default_value_t = 0.0)]
    pub start_x_m: f64,
    /// Folder for capture.pcap, trajectory.tum and labels.lfgt (OS1-64: capture.pcap,
    /// metadata.json and trajectory.tum; --rig: one folder per sensor, the robot's
    /// trajectory.tum and rig.toml).
    #[arg(long)]
    pub out: PathBuf,
}

/// Simulates the drive and writes the capture and the ground truth.
pub fn simulate(args: &SimArgs) -> anyhow::Result<ExitCode> {
    if let Some(rig) = &args.rig {
        return simulate_rig(args, rig);
    }
    let model = args.model.to_ascii_uppercase().replace(['-', ' ', '_'], "");
    let ouster = if model == "VLP16" {
        None
    } else {
        Some(ouster_layout(&model, &args.mode).ok_or_else(|| {
            ConfigError(format!(
                "--model {} --mode {}: the simulator encodes VLP-16, or OS0/OS1/OS2-16/32/64/128 \
                 in 512x10, 512x20, 1024x10, 1024x20 or 2048x10",
                args.model, args.mode
            ))
        })?)
    };
    if ouster.is_none() && args.mode != "1024x10" {
        return Err(ConfigError("--mode applies to the Ouster simulator only".to_string()).into());
    }
    let scene = checked_scene_and_numbers(args)?;
    if let Some(layout) = ouster {
        if args.from_rest || args.start_x_m != 0.0 || args.rpm != 600 {
            return Err(ConfigError(
                "--from-rest, --start-x-m and --rpm apply to the VLP-16 simulator only".to_string(),
            )
            .into());
        }
        return simulate_ouster(args, scene, layout);
    }
    let mut simulator = vlp16_simulator(
        scene,
        args.seed,
        args.rpm,
        realtime_ns(),
        StreetStart {
            from_rest: args.from_rest,
            start_x_m: args.start_x_m,
        },
    )
    .map_err(|e| ConfigError(format!("simulator configuration: {e}")))?;
    let started = Instant::now();
    let packets = write_vlp16(&args.out, &mut simulator, args.seconds)?;
    println!(
        "simulated {:.1} s of {} at {} rpm: {packets} data packets in {:.1} s -> {}/capture.pcap, trajectory.tum, labels.lfgt",
        args.seconds,
        args.scene,
        args.rpm,
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// The scene `--scene` names, after checking `--start-x-m` and `--seconds`.
fn checked_scene_and_numbers(args: &SimArgs) -> anyhow::Result<SimScene> {
    let scene = match args.scene.as_str() {
        "street" => SimScene::Street,
        "room" => SimScene::Room,
        other => {
            return Err(ConfigError(format!("--scene {other}: expected street or room")).into())
        }
    };
    if !args.start_x_m.is_finite() {
        return Err(
            ConfigError(format!("--start-x-m {}: expected a number", args.start_x_m)).into(),
        );
    }
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        return Err(ConfigError(format!(
            "--seconds {}: expected a positive number",
            args.seconds
        ))
        .into());
    }
    Ok(scene)
}

/// A buffered new file `name` in `dir`.
fn create(dir: &Path, name: &str) -> anyhow::Result<BufWriter<File>> {
    let path = dir.join(name);
    Ok(BufWriter::new(File::create(&path).with_context(|| {
        format!("cannot create {}", path.display())
    })?))
}

/// Writes `seconds` of the VLP-16 `simulator` into `out` (created if missing):
/// capture.pcap (data packets, and a position packet every second), trajectory.tum
/// (the sensor pose at each packet's first firing) and labels.lfgt. Returns the data
/// packets written.
fn write_vlp16(out: &Path, simulator: &mut PacketSimulator, seconds: f64) -> anyhow::Result<u64> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let create = |name: &str| create(out, name);
    let mut pcap = Writer::new(create("capture.pcap")?).context("cannot write capture.pcap")?;
    let mut tum = create("trajectory.tum")?;
    let mut labels = create("labels.lfgt")?;
    writeln!(tum, "{}", lidarflow_sim::TUM_HEADER)?;
    lidarflow_sim::write_labels_header(&mut labels)?;

    let mut packet = [0u8; lidarflow_sim::DATA_PACKET_BYTES];
    let mut position = [0u8; lidarflow_sim::POSITION_PACKET_BYTES];
    let mut truth = [lidarflow_sim::GroundTruth::default(); lidarflow_sim::RETURNS_PER_PACKET];
    let start_ns = simulator.config().start_epoch_ns;
    let end_ns = start_ns + (seconds * 1e9) as u64;
    let (mut packets, mut next_position_ns) = (0u64, start_ns);
    loop {
        let stamp = simulator.next_packet(&mut packet, &mut truth);
        if stamp.capture_ns > end_ns {
            break;
        }
        pcap.write_udp(
            stamp.capture_ns,
            SENSOR_ADDR,
            SocketAddrV4::new(HOST_IP, DATA_PORT),
            &packet,
        )?;
        lidarflow_sim::write_labels_packet(&mut labels, &stamp, &truth)?;
        let pose = simulator.pose_at_ns(stamp.first_firing_ns);
        lidarflow_sim::write_tum_pose(&mut tum, stamp.first_firing_ns, &pose)?;
        if stamp.capture_ns >= next_position_ns {
            simulator.position_packet(stamp.capture_ns, &mut position);
            pcap.write_udp(
                stamp.capture_ns,
                SocketAddrV4::new(*SENSOR_ADDR.ip(), POSITION_PORT),
                SocketAddrV4::new(HOST_IP, POSITION_PORT),
                &position,
            )?;
            next_position_ns += 1_000_000_000;
        }
        packets += 1;
    }
    pcap.flush()?;
    tum.flush()?;
    labels.flush()?;
    Ok(packets)
}

/// Address the simulated Ouster sends from (a typical link-local sensor address).
const OUSTER_SENSOR_ADDR: SocketAddrV4 =
    SocketAddrV4::new(Ipv4Addr::new(169, 254, 0, 64), OUSTER_LIDAR_PORT);
/// Address it sends to (the host, as `udp_dest` would set it).
const OUSTER_HOST_ADDR: SocketAddrV4 =
    SocketAddrV4::new(Ipv4Addr::new(169, 254, 0, 1), OUSTER_LIDAR_PORT);

/// Where it sends IMU packets to (the host, port 7503).
const OUSTER_IMU_HOST_ADDR: SocketAddrV4 = SocketAddrV4::new(
    Ipv4Addr::new(169, 254, 0, 1),
    lidarflow_sim::OUSTER_IMU_PORT,
);

/// `lidarflow sim --model OS1-64`: lidar packets to port 7502 (and IMU packets, 100 Hz,
/// to 7503) (one pcap record per
/// datagram: the writer and reader take up to 65507-byte payloads), the metadata that
/// decodes them, and the true trajectory (one pose per packet).
fn simulate_ouster(
    args: &SimArgs,
    scene: SimScene,
    layout: OusterSimLayout,
) -> anyhow::Result<ExitCode> {
    let mut simulator = new_ouster_simulator(scene, args.seed, realtime_ns(), layout)
        .map_err(|e| ConfigError(format!("{e:#}")))?;
    let started = Instant::now();
    let packets = write_ouster(&args.out, &mut simulator, args.seconds)?;
    println!(
        "simulated {:.1} s of {} with an {} {}: {packets} lidar packets (and 100 Hz IMU packets) in {:.1} s -> {}/capture.pcap, metadata.json, trajectory.tum",
        args.seconds,
        args.scene,
        args.model,
        args.mode,
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// Writes `seconds` of the Ouster `simulator` into `out` (created if missing):
/// metadata.json, capture.pcap (lidar packets to port 7502, IMU packets to 7503) and trajectory.tum (the
/// sensor pose at each packet's first column). Returns the packets written.
fn write_ouster(out: &Path, simulator: &mut OusterSimulator, seconds: f64) -> anyhow::Result<u64> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let create = |name: &str| create(out, name);
    let mut metadata = create("metadata.json")?;
    metadata.write_all(simulator.metadata_json().as_bytes())?;
    metadata.flush()?;
    let mut pcap = Writer::new(create("capture.pcap")?).context("cannot write capture.pcap")?;
    let mut tum = create("trajectory.tum")?;
    writeln!(tum, "{}", lidarflow_sim::TUM_HEADER)?;
    let mut packet = vec![0u8; simulator.packet_bytes()];
    let mut truth = vec![lidarflow_sim::GroundTruth::default(); simulator.pixels_per_packet()];
    let end_ns = simulator.config().start_epoch_ns + (seconds * 1e9) as u64;
    let mut packets = 0u64;
    let mut imu = [0u8; lidarflow_sim::OUSTER_IMU_PACKET_BYTES];
    let mut imu_index = 0u64;
    loop {
        let stamp = simulator
            .next_packet(&mut packet, &mut truth)
            .context("the simulator's packet buffer")?;
        if stamp.capture_ns > end_ns {
            break;
        }
        // The IMU's packets (100 Hz, port 7503) in time order between the lidar's.
        while simulator.imu_time_ns(imu_index) <= stamp.capture_ns {
            let imu_ns = simulator.imu_time_ns(imu_index);
            simulator.imu_packet(imu_ns, &mut imu);
            pcap.write_udp(imu_ns, OUSTER_SENSOR_ADDR, OUSTER_IMU_HOST_ADDR, &imu)?;
            imu_index += 1;
        }
        pcap.write_udp(
            stamp.capture_ns,
            OUSTER_SENSOR_ADDR,
            OUSTER_HOST_ADDR,
            &packet,
        )?;
        let pose = simulator.pose_at_ns(stamp.first_firing_ns);
        lidarflow_sim::write_tum_pose(&mut tum, stamp.first_firing_ns, &pose)?;
        packets += 1;
    }
    pcap.flush()?;
    tum.flush()?;
    Ok(packets)
}

/// `lidarflow sim --rig NAME`: one folder per sensor (its capture and its own
/// trajectory), the base's trajectory, and rig.toml with each sensor as a graph node at
/// its mount. All sensors share the drive (scene, seed, start) and the start time.
fn simulate_rig(args: &SimArgs, name: &str) -> anyhow::Result<ExitCode> {
    let rig = Rig::named(name).ok_or_else(|| {
        ConfigError(format!(
            "--rig {name}: expected one of {}",
            lidarflow_sim::RIG_NAMES.join(", ")
        ))
    })?;
    let scene = checked_scene_and_numbers(args)?;
    if scene != SimScene::Street {
        return Err(ConfigError(format!(
            "--rig {name} --scene {}: a rig drives the street only (its front sensor \
             would stand inside the room's boxes)",
            args.scene
        ))
        .into());
    }
    let start = StreetStart {
        from_rest: args.from_rest,
        start_x_m: args.start_x_m,
    };
    let start_epoch_ns = realtime_ns();
    let started = Instant::now();
    let mut written = Vec::new();
    for sensor in &rig.sensors {
        let simulator =
            lidarflow_sim::rig_simulator(sensor, scene, args.seed, args.rpm, start_epoch_ns, start)
                .map_err(|e| ConfigError(format!("--rig {name}, sensor {}: {e}", sensor.name)))?;
        let dir = args.out.join(&sensor.name);
        let packets = match simulator {
            RigSimulator::Vlp16(mut sim) => write_vlp16(&dir, &mut sim, args.seconds)?,
            RigSimulator::Ouster(mut sim) => write_ouster(&dir, &mut sim, args.seconds)?,
        };
        written.push(format!(
            "{}/ ({} {packets} packets)",
            sensor.name,
            sensor.model.name()
        ));
    }
    let (_, base) = lidarflow_sim::rig_scene_and_base_trajectory(scene, args.seed, start);
    let mut tum = create(&args.out, "trajectory.tum")?;
    writeln!(tum, "{}", lidarflow_sim::TUM_HEADER)?;
    let step_ns = 1_000_000_000 / BASE_TRAJECTORY_RATE_HZ;
    let end_ns = start_epoch_ns + (args.seconds * 1e9) as u64;
    for time_ns in (start_epoch_ns..=end_ns).step_by(step_ns as usize) {
        let pose = base.pose_at((time_ns - start_epoch_ns) as f64 * 1e-9);
        lidarflow_sim::write_tum_pose(&mut tum, time_ns, &pose)?;
    }
    tum.flush()?;
    let mut toml = create(&args.out, "rig.toml")?;
    toml.write_all(rig_toml(&rig, args).as_bytes())?;
    toml.flush()?;
    println!(
        "simulated {:.1} s of {} with rig {name} in {:.1} s -> {}/: {}, trajectory.tum (robot base), rig.toml (mounts)",
        args.seconds,
        args.scene,
        started.elapsed().as_secs_f64(),
        args.out.display(),
        written.join(", ")
    );
    Ok(ExitCode::SUCCESS)
}

/// rig.toml: the rig's sensors as graph nodes (kind, model, the capture in the sensor's
/// folder, metadata, and `mount` in the graph syntax), paths relative to the file; a
/// graph `lidarflow check` reads, whose nodes a graph can copy.
fn rig_toml(rig: &Rig, args: &SimArgs) -> String {
    let mut out = format!(
        "# Written by `lidarflow sim --rig {} --scene {} --seconds {} --seed {}`.\n\
         # Each sensor of the rig as a graph node, with its mount on the robot: decoded with\n\
         # it, a sensor's points are in the robot's base frame (origin on the road under the\n\
         # drive's path, x forward, y left, z up; REP 103), whose path in the world is\n\
         # trajectory.tum beside this file. Each sensor's folder holds its own path\n\
         # (trajectory.tum, world_from_sensor). Paths here are relative to this file.\n\
         name = \"rig-{}\"\n",
        rig.name, args.scene, args.seconds, args.seed, rig.name
    );
    for sensor in &rig.sensors {
        let name = &sensor.name;
        out.push_str(&format!("\n[nodes.{name}]\n"));
        match sensor.model {
            RigModel::Vlp16 => out.push_str(&format!(
                "kind = \"velodyne\"\nmodel = \"VLP-16\"\nsource = \"pcap://{name}/capture.pcap\"\n"
            )),
            RigModel::Ouster { .. } => out.push_str(&format!(
                "kind = \"ouster\"\nsource = \"pcap://{name}/capture.pcap\"\nmetadata = \"{name}/metadata.json\"\n"
            )),
        }
        out.push_str(&sensor.mount_toml());
        out.push('\n');
    }
    out
}

/// The layout of an Ouster `model` (`OS1128`: upper case, separators removed) in
/// lidar `mode` (`2048x10`), if the simulator encodes it.
fn ouster_layout(model: &str, mode: &str) -> Option<OusterSimLayout> {
    // "OS128" (OS-128) must not read as an OS1 with 28 channels.
    let channels: u16 = ["OS0", "OS1", "OS2", "OS"]
        .iter()
        .filter_map(|p| model.strip_prefix(p)?.parse().ok())
        .find(|n| matches!(n, 16 | 32 | 64 | 128))?;
    let (columns, rate) = mode
        .to_ascii_lowercase()
        .split_once('x')
        .map(|(c, r)| (c.trim().parse::<u16>().ok(), r.trim().parse::<u16>().ok()))?;
    let layout = OusterSimLayout {
        channels,
        columns_per_frame: columns?,
        frames_per_second: rate?,
    };
    let valid = matches!(
        (layout.columns_per_frame, layout.frames_per_second),
        (512 | 1024, 10 | 20) | (2048, 10)
    );
    valid.then_some(layout)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn ouster_models_and_modes_map_to_layouts() {
        let layout = ouster_layout("OS2128", "2048x10").unwrap();
        assert_eq!(
            (
                layout.channels,
                layout.columns_per_frame,
                layout.frames_per_second
            ),
            (128, 2048, 10)
        );
        assert_eq!(
            ouster_layout("OS164", "1024x10"),
            Some(OusterSimLayout::default())
        );
        assert_eq!(ouster_layout("OS032", "512X20").unwrap().channels, 32);
        assert!(ouster_layout("OS1128", "2048x20").is_none());
        assert!(ouster_layout("OS148", "1024x10").is_none());
        assert_eq!(ouster_layout("OS128", "1024x10").unwrap().channels, 128);
        assert!(ouster_layout("HDL32", "1024x10").is_none());
        assert!(ouster_layout("OS164", "1024").is_none());
    }
}
