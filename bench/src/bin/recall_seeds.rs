//! `recall_seeds`: object recall of a graph file's obstacle chain (its filter, ground
//! and cluster nodes) on many seeded street layouts, cars and pedestrians apart, with
//! the worst layout of each class: how the shipped settings do on streets they were not
//! tuned on (they were tuned on seed 7, and looked at on 8 and 11).
//!
//! Scoring is `lidarflow-simeval`'s, as `crates/cluster/tests/recall.rs` and
//! `bench/cluster` score: every `--every`-th frame of `--seconds` of simulated VLP-16
//! street drive, objects and clusters within 30 m, a cluster finds the object whose
//! centroid is within 0.5 m of its own. A missed car (with at least the cluster's
//! `min_points` points) is counted by where most of its points went: into no cluster,
//! into a cluster mostly of other objects (merged), or into its own cluster whose
//! centroid is still more than 0.5 m off (split in pieces, or offset).

use std::path::PathBuf;

use clap::Parser;
use lidarflow_simeval::objects::{Matching, ObjectScore};
use lidarflow_simeval::{street_frames_every, Chain};

#[derive(Parser)]
#[command(about = "Object recall of a graph's obstacle chain on many street layouts")]
struct Args {
    /// Graph file whose filter, ground and cluster nodes are scored.
    #[arg(long, default_value = "graphs/vlp16.toml")]
    graph: PathBuf,
    /// First street layout seed.
    #[arg(long, default_value_t = 101)]
    first_seed: u64,
    /// Street layouts (seeds first_seed, first_seed + 1, ...).
    #[arg(long, default_value_t = 10)]
    layouts: u64,
    /// Seconds of street per layout (10 frames per second).
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Score every N-th frame.
    #[arg(long, default_value_t = 5)]
    every: usize,
    /// Describe each missed object on stderr (its points, the clusters they went to).
    #[arg(long)]
    explain: bool,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let mut chain = Chain::from_graph(&args.graph)?;
    let min_points = chain.cluster.method.min_points();
    println!(
        "{}: {} layouts (seeds {}..={}), {} s each, every {}th frame scored",
        args.graph.display(),
        args.layouts,
        args.first_seed,
        args.first_seed + args.layouts - 1,
        args.seconds,
        args.every
    );
    println!(
        "{:>6} {:>7} | {:>11} {:>9} {:>9} {:>22} | {:>11} {:>9} {:>9}",
        "seed",
        "frames",
        "car recall",
        "found",
        "precision",
        "missed: none/merged/off",
        "ped recall",
        "found",
        "precision"
    );
    let matching = Matching {
        explain_misses: args.explain,
        ..Matching::default()
    };
    let mut scores = Vec::new();
    for seed in args.first_seed..args.first_seed + args.layouts {
        let mut score = ObjectScore::default();
        for frame in street_frames_every(args.seconds, seed, args.every)? {
            let (grounded, out, boxes) = chain.run(&frame)?;
            score.add_frame(&grounded, out, boxes, min_points, &matching);
        }
        println!(
            "{seed:>6} {:>7} | {:>11.3} {:>9} {:>9.3} {:>22} | {:>11.3} {:>9} {:>9.3}",
            score.frames,
            score.car.recall(),
            format!("{}/{}", score.car.found, score.car.objects),
            score.car.precision(),
            format!(
                "{}/{}/{}",
                score.car.missed_unclustered, score.car.missed_merged, score.car.missed_offset
            ),
            score.pedestrian.recall(),
            format!("{}/{}", score.pedestrian.found, score.pedestrian.objects),
            score.pedestrian.precision(),
        );
        scores.push((seed, score));
    }
    let worst = |recall: fn(&ObjectScore) -> f64| {
        scores
            .iter()
            .map(|(seed, s)| (*seed, recall(s)))
            .filter(|(_, r)| r.is_finite())
            .min_by(|a, b| a.1.total_cmp(&b.1))
    };
    let pooled = |class: fn(&ObjectScore) -> (u64, u64)| {
        let (found, objects) = scores.iter().fold((0, 0), |(f, o), (_, s)| {
            let (sf, so) = class(s);
            (f + sf, o + so)
        });
        found as f64 / objects.max(1) as f64
    };
    if let (Some((car_seed, car)), Some((ped_seed, ped))) =
        (worst(|s| s.car.recall()), worst(|s| s.pedestrian.recall()))
    {
        println!(
            "worst layout: cars {car:.3} (seed {car_seed}), pedestrians {ped:.3} (seed {ped_seed}); \
             pooled over the layouts: cars {:.3}, pedestrians {:.3}",
            pooled(|s| (s.car.found, s.car.objects)),
            pooled(|s| (s.pedestrian.found, s.pedestrian.objects)),
        );
    }
    // Objects with fewer points than the smallest cluster cannot be found by any
    // setting of the clusterer; how much of the gap to 1.0 they are.
    if let (Some((car_seed, car)), Some((ped_seed, ped))) = (
        worst(|s| s.car.recall_dense()),
        worst(|s| s.pedestrian.recall_dense()),
    ) {
        println!(
            "objects with >= {min_points} points only: worst cars {car:.3} (seed {car_seed}), \
             pedestrians {ped:.3} (seed {ped_seed}); pooled cars {:.3}, pedestrians {:.3}",
            pooled(|s| (s.car.found_dense, s.car.objects_dense)),
            pooled(|s| (s.pedestrian.found_dense, s.pedestrian.objects_dense)),
        );
    }
    // A clusterer that splits too eagerly shows here: more clusters of other things.
    let sum = |count: fn(&ObjectScore) -> u64| scores.iter().map(|(_, s)| count(s)).sum::<u64>();
    println!(
        "clusters within range: {}, of them mostly other things (buildings, poles, trees) {}, \
         mostly ground {}",
        sum(|s| s.clusters_in_range),
        sum(|s| s.clusters_other),
        sum(|s| s.clusters_ground),
    );
    Ok(())
}
