//! Object recall of the obstacle chain the README describes, as `graphs/vlp16.toml`
//! ships it (its filter, zone ground and clustering, read from the file), on simulated
//! VLP-16 street drives whose every point knows which car or pedestrian it hit: the
//! README's figures ("cars 0.933, pedestrians 0.937 within 30 m on 60 s of simulated
//! street; on two other street layouts cars 0.930 and 0.939, pedestrians 0.943 and
//! 0.938") are
//! `bench/cluster`'s, and this runs the same scoring (`lidarflow-simeval`) on the same
//! frames of the same three streets.
#![allow(clippy::unwrap_used)]

use std::path::Path;

use lidarflow_simeval::objects::{Matching, ObjectScore};
use lidarflow_simeval::{street_frames_every, Chain};

/// The scores of the chain of `graphs/vlp16.toml` on every 5th frame of `seconds` of
/// the street of `seed` (bench/cluster's frames: 120 of 60 s).
fn chain_scores(seed: u64, seconds: f64) -> ObjectScore {
    let graph = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../graphs/vlp16.toml");
    let mut chain = Chain::from_graph(&graph).unwrap();
    let min_points = chain.cluster.method.min_points();
    let mut score = ObjectScore::default();
    for frame in street_frames_every(seconds, seed, 5).unwrap() {
        let (grounded, out, boxes) = chain.run(&frame).unwrap();
        score.add_frame(&grounded, out, boxes, min_points, &Matching::default());
    }
    score
}

#[test]
fn the_vlp16_chain_finds_cars_and_pedestrians_on_three_streets_as_the_readme_says() {
    // Seed 7 is the README's street; 8 and 11 its "two other street layouts".
    let seeds = [7u64, 8, 11];
    let scores: Vec<ObjectScore> = seeds.iter().map(|&s| chain_scores(s, 60.0)).collect();
    for (seed, s) in seeds.iter().zip(&scores) {
        println!(
            "seed {seed}: {} frames; cars recall {:.3} ({}/{}) precision {:.3}; pedestrians \
             recall {:.3} ({}/{}) precision {:.3}; clusters within 30 m {} ({} mostly other \
             things, {} mostly true ground)",
            s.frames,
            s.car.recall(),
            s.car.found,
            s.car.objects,
            s.car.precision(),
            s.pedestrian.recall(),
            s.pedestrian.found,
            s.pedestrian.objects,
            s.pedestrian.precision(),
            s.clusters_in_range,
            s.clusters_other,
            s.clusters_ground,
        );
    }
    // Measured (this code, these frames; the bench's figures exactly): cars 0.933 /
    // 0.930 / 0.939, pedestrians 0.937 / 0.943 / 0.938; car precision 0.653-0.677 (the
    // unmatched car clusters are mostly second pieces of cars that were found),
    // pedestrian precision 0.992-1.000; 6.0-6.5 clusters per frame mostly of true ground
    // (curb and sidewalk pieces the zone segmenter left), 43.7-44.5 mostly of
    // buildings, poles and trees (43.6-44.3 without the wall split; a split that cut
    // trunks off their crowns and facades under their windows made about 58). The bounds are those less a margin. Without
    // the wall split (pedestrians lost in the facade they stand at) pedestrians were
    // 0.916 / 0.926 / 0.923 and their bounds fail; without ring neighbours (the grazing
    // sides of far cars in pieces) cars were 0.915 / 0.910 / 0.906 and the car bounds
    // fail, as they do without the object merge or with the zone ground's looser
    // continuity of before (0.4 m + 5 % per metre, which took far cars' lowest scan
    // lines for ground).
    for (seed, s) in seeds.iter().zip(&scores) {
        // Enough of both to make a recall mean something.
        assert_eq!(s.frames, 120, "seed {seed}");
        assert!(
            s.car.objects > 1000 && s.pedestrian.objects > 200,
            "seed {seed}: {s:?}"
        );
        assert!(
            s.car.recall() >= 0.92,
            "seed {seed}: car recall {:.3}",
            s.car.recall()
        );
        assert!(
            s.pedestrian.recall() >= 0.93,
            "seed {seed}: pedestrian recall {:.3}",
            s.pedestrian.recall()
        );
        // False positives: a pedestrian-like cluster is a pedestrian; car-like clusters
        // are cars, found or split; few clusters stand on bare ground.
        assert!(
            s.pedestrian.precision() >= 0.97,
            "seed {seed}: pedestrian precision {:.3}",
            s.pedestrian.precision()
        );
        assert!(
            s.car.precision() >= 0.62,
            "seed {seed}: car precision {:.3}",
            s.car.precision()
        );
        let other_per_frame = s.clusters_other as f64 / s.frames as f64;
        assert!(
            other_per_frame <= 46.0,
            "seed {seed}: {other_per_frame:.1} clusters per frame of other things (split too much?)"
        );
        let ground_per_frame = s.clusters_ground as f64 / s.frames as f64;
        assert!(
            ground_per_frame <= 7.0,
            "seed {seed}: {ground_per_frame:.1} clusters per frame on bare ground"
        );
    }
    let pooled = |f: fn(&ObjectScore) -> (u64, u64)| {
        let (found, objects) = scores
            .iter()
            .map(f)
            .fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
        found as f64 / objects as f64
    };
    let cars = pooled(|s| (s.car.found, s.car.objects));
    let pedestrians = pooled(|s| (s.pedestrian.found, s.pedestrian.objects));
    println!("three streets: cars {cars:.3}, pedestrians {pedestrians:.3}");
    // Measured 0.934 and 0.939.
    assert!(cars >= 0.925, "cars {cars:.3} over the three streets");
    assert!(
        pedestrians >= 0.93,
        "pedestrians {pedestrians:.3} over the three streets"
    );
}
