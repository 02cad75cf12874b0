//! The simulated Ouster's IMU packets, decoded by `lidarflow-ouster`: gravity and the
//! trajectory's motion, in the sensor frame.

// Tests may panic on the unexpected: the workspace warns on unwrap outside tests only.
#![allow(clippy::unwrap_used)]

use lidarflow_ouster::{decode_imu, ImuPacket, ImuSample, SensorInfo};
use lidarflow_sim::{
    OusterConfig, OusterSimulator, Pose, RoadPlane, Scene, StreetDrive, Trajectory,
    OUSTER_IMU_PERIOD_NS, STREET_ROAD,
};

#[global_allocator]
static GLOBAL: lidarflow_testkit::CountingAllocator = lidarflow_testkit::CountingAllocator;

const G: f64 = 9.80665;

fn simulator(trajectory: Trajectory) -> OusterSimulator {
    OusterSimulator::new(Scene::street(7), trajectory, OusterConfig::default()).unwrap()
}

/// IMU packet `index` of `sim`, decoded.
fn sample(sim: &OusterSimulator, index: u64) -> ImuSample {
    let mut packet = [0u8; 48];
    sim.imu_packet(sim.imu_time_ns(index), &mut packet);
    decode_imu(&packet).unwrap()
}

fn f64s(v: [f32; 3]) -> [f64; 3] {
    v.map(f64::from)
}

fn straight(road: RoadPlane) -> Trajectory {
    Trajectory::Street(StreetDrive {
        weave_amplitude_m: 0.0,
        road,
        ..StreetDrive::default()
    })
}

#[test]
fn packets_carry_the_time_and_decode_with_the_simulated_metadata() {
    let sim = simulator(Trajectory::street());
    let info = SensorInfo::from_json(&sim.metadata_json()).unwrap();
    assert_eq!(info.udp_port_imu, Some(lidarflow_sim::OUSTER_IMU_PORT));
    // The metadata's IMU rotation is the identity: IMU axes are the sensor's.
    let t = info.imu_to_sensor_transform;
    assert_eq!(
        [t[0], t[1], t[2], t[4], t[5], t[6], t[8], t[9], t[10]],
        [1., 0., 0., 0., 1., 0., 0., 0., 1.]
    );
    let time_ns = sim.imu_time_ns(7);
    assert_eq!(
        time_ns,
        sim.config().start_epoch_ns + 7 * OUSTER_IMU_PERIOD_NS
    );
    let mut packet = [0u8; 48];
    sim.imu_packet(time_ns, &mut packet);
    let raw = ImuPacket::parse(&packet).unwrap();
    assert_eq!(
        (raw.sys_ns, raw.accel_ns, raw.gyro_ns),
        (time_ns, time_ns, time_ns)
    );
    let s = decode_imu(&packet).unwrap();
    assert_eq!((s.stamp_ns, s.gyro_stamp_ns), (time_ns, time_ns));
    // A pure function of the time.
    let mut again = [0u8; 48];
    sim.imu_packet(time_ns, &mut again);
    assert_eq!(packet, again);
}

#[test]
fn at_constant_speed_on_a_level_straight_the_imu_reads_one_g_up_and_no_rotation() {
    let sim = simulator(straight(RoadPlane {
        slope: 0.0,
        crossfall: 0.0,
    }));
    for index in (0..1000).step_by(37) {
        let s = sample(&sim, index);
        let a = f64s(s.accel_mps2);
        for (got, want) in a.iter().zip([0.0, 0.0, G]) {
            assert!((got - want).abs() < 1e-3, "packet {index}: accel {a:?}");
        }
        assert!(
            s.gyro_radps.iter().all(|w| w.abs() < 1e-6),
            "{:?}",
            s.gyro_radps
        );
    }
}

#[test]
fn on_the_sloped_street_straight_the_imu_reads_gravity_tilted_by_the_road() {
    // The street's road rises 1 % along x and 2 % to the left, and the sensor's axes lie
    // in it: gravity's reaction (0, 0, g) seen along the sensor's forward, left and up
    // axes. Forward h = (1, 0, s)/|.|, up n = (-s, -c, 1)/|.|, left = n × h.
    let (s, c) = (STREET_ROAD.slope, STREET_ROAD.crossfall);
    let forward_z = s / (1.0 + s * s).sqrt();
    let up_z = 1.0 / (1.0 + s * s + c * c).sqrt();
    let n = [-s, -c, 1.0].map(|v| v * up_z);
    let h = [1.0, 0.0, s].map(|v| v / (1.0 + s * s).sqrt());
    let left_z = n[0] * h[1] - n[1] * h[0];
    let expected = [G * forward_z, G * left_z, G * up_z];
    println!("sloped straight: expected specific force {expected:?} m/s²");
    let sim = simulator(straight(STREET_ROAD));
    for index in (0..1000).step_by(37) {
        let smp = sample(&sim, index);
        let a = f64s(smp.accel_mps2);
        for (got, want) in a.iter().zip(expected) {
            assert!(
                (got - want).abs() < 1e-3,
                "packet {index}: {a:?} vs {expected:?}"
            );
        }
        // Within 0.1 m/s² of (0, 0, g) along x and z; y is off by the crossfall's 0.196.
        assert!(a[0].abs() < 0.1 && (a[2] - G).abs() < 0.1, "{a:?}");
        assert!((a[1] - 0.196).abs() < 0.001, "{a:?}");
        assert!(smp.gyro_radps.iter().all(|w| w.abs() < 1e-6));
    }
}

#[test]
fn accelerating_from_rest_reads_the_push_on_x() {
    let sim = simulator(Trajectory::Street(StreetDrive {
        accel_mps2: 1.0,
        weave_amplitude_m: 0.0,
        road: RoadPlane {
            slope: 0.0,
            crossfall: 0.0,
        },
        ..StreetDrive::default()
    }));
    // 1 m/s² for the first 5 s (0 to 5 m/s), then cruising.
    let during = f64s(sample(&sim, 200).accel_mps2);
    assert!(
        (during[0] - 1.0).abs() < 1e-3 && (during[2] - G).abs() < 1e-3,
        "{during:?}"
    );
    let after = f64s(sample(&sim, 700).accel_mps2);
    assert!(after[0].abs() < 1e-3, "{after:?}");
}

#[test]
fn during_the_weave_the_yaw_rate_is_the_heading_change_rate() {
    let sim = simulator(Trajectory::street());
    let trajectory = *sim.trajectory();
    // The heading's rate by its own central difference (5 ms, not the simulator's 1 ms).
    let yaw_rate = |t: f64| {
        let d = 5e-3;
        let (a, b): (Pose, Pose) = (trajectory.pose_at(t - d), trajectory.pose_at(t + d));
        (b.yaw_rad - a.yaw_rad) / (2.0 * d)
    };
    let mut largest = 0.0f64;
    let mut worst = 0.0f64;
    // One weave wavelength (80 m at 5 m/s: 16 s), a packet every 50 ms.
    for index in (0..1600).step_by(5) {
        let s = sample(&sim, index);
        let t = index as f64 * OUSTER_IMU_PERIOD_NS as f64 * 1e-9;
        let want = yaw_rate(t);
        let got = f64::from(s.gyro_radps[2]);
        worst = worst.max((got - want).abs());
        largest = largest.max(want.abs());
        // The body z axis is tilted 2.2° off vertical: cos of that, and the pitch rate
        // it picks up, stay under 1e-3 of the yaw rate.
        assert!(
            (got - want).abs() < 1e-3 * want.abs() + 1e-6,
            "t = {t} s: gyro z {got} rad/s, heading rate {want} rad/s"
        );
        // Turning about z only, near enough: roll and pitch rates from the tilt.
        assert!(s.gyro_radps[0].abs() < 1e-3 && s.gyro_radps[1].abs() < 1e-3);
    }
    println!("weave: largest yaw rate {largest:.5} rad/s, worst gyro z error {worst:.2e} rad/s");
    // The weave's yaw rate peaks at v A k² = 5 · 1 · (2π/80)² = 0.0308 rad/s.
    assert!((largest - 0.0308).abs() < 0.001, "{largest}");
}

#[test]
fn a_turning_sensor_reads_its_yaw_rate_and_gravity() {
    let sim = simulator(Trajectory::Turning {
        pose: Pose::default(),
        yaw_rate_rad_s: 0.5,
    });
    let s = sample(&sim, 123);
    assert!(
        (f64::from(s.gyro_radps[2]) - 0.5).abs() < 1e-6,
        "{:?}",
        s.gyro_radps
    );
    // The IMU is 13.3 mm off the turning axis: ω² r = 3.3e-3 m/s² of centripetal force.
    let a = f64s(s.accel_mps2);
    assert!(
        a[0].abs() < 5e-3 && a[1].abs() < 5e-3 && (a[2] - G).abs() < 1e-4,
        "{a:?}"
    );
    let centripetal = a[0].hypot(a[1]);
    let r = (6.253f64.hypot(-11.775)) * 1e-3;
    assert!(
        (centripetal - 0.25 * r).abs() < 1e-4,
        "{centripetal} vs {}",
        0.25 * r
    );
}

#[test]
fn making_imu_packets_allocates_nothing() {
    let sim = simulator(Trajectory::street());
    let mut packet = [0u8; 48];
    let mut sum = 0.0f32;
    let allocations = lidarflow_testkit::allocations_in(|| {
        for index in 0..1000 {
            sim.imu_packet(sim.imu_time_ns(index), &mut packet);
            sum += decode_imu(&packet).unwrap().accel_mps2[2];
        }
    });
    assert_eq!(allocations, 0);
    assert!(sum > 9000.0);
}
