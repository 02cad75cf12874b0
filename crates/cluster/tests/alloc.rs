//! After warm-up, clustering (every method, both fits) and normal estimation allocate
//! nothing per frame.
#![allow(unsafe_code)]
#![allow(clippy::unwrap_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use lidarflow_cloud::{label, ClusterBox, Point};
use lidarflow_cluster::{
    cluster, estimate_normals, BoxFit, DbscanParams, EuclideanParams, Method, NormalWorkspace,
    ObjectMergeParams, RingBridgingParams, RingNeighbourParams, WallSplitParams, Workspace,
};

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

/// Counts allocations made by this thread (tests run on several threads).
struct Counting;

// SAFETY: forwards every call unchanged to the system allocator; the counter is a
// thread-local Cell with a const initialiser, which never allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        // SAFETY: the caller upholds `alloc`'s contract, passed through as is.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        // SAFETY: the caller upholds `realloc`'s contract, passed through as is.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

/// A frame: a few boxes, end-on cars, a person before a facade and a wall of points,
/// slightly different each time.
fn frame(seed: u32) -> Vec<Point> {
    let mut pts = Vec::new();
    for obj in 0..30u32 {
        let (cx, cy) = ((obj % 6) as f32 * 4.0 - 10.0, (obj / 6) as f32 * 4.0 - 8.0);
        for k in 0..(60 + (obj * 7 + seed) % 40) {
            let t = k as f32 * 0.37 + seed as f32 * 0.01;
            let mut p = Point::at(
                cx + t.sin(),
                cy + (t * 1.7).cos() * 0.8,
                (t * 0.3).sin() + 1.0,
            );
            p.label = label::NOT_GROUND;
            pts.push(p);
        }
    }
    // End-on cars 20-30 m out: a body face and, 1.5 m behind, a cabin slice.
    for car in 0..(3 + seed % 3) {
        let x = 20.0 + 3.0 * car as f32 + seed as f32 * 0.1;
        for (dx, z, half) in [(0.0, -1.33, 0.9), (0.0, -1.03, 0.9), (1.5, -0.43, 0.8)] {
            for k in 0..=(half * 40.0) as u32 {
                let mut p = Point::at(x + dx, -half + 0.05 * k as f32, z);
                p.label = label::NOT_GROUND;
                pts.push(p);
            }
        }
    }
    // A facade 25 m out (4 m tall) and a person 0.25 m before it, for the wall split.
    let shift = seed as f32 * 0.01;
    for (i, j) in (0..60u32).flat_map(|i| (0..42u32).map(move |j| (i, j))) {
        let mut p = Point::at(-3.0 + 0.1 * i as f32 + shift, 25.0, -1.7 + 0.1 * j as f32);
        p.label = label::NOT_GROUND;
        pts.push(p);
        if (-0.25..=0.25).contains(&(p.x - shift)) && p.z <= 0.0 {
            p.y -= 0.25;
            pts.push(p);
        }
    }
    for k in 0..500u32 {
        let mut p = Point::at(k as f32 * 0.05, 15.0, (k % 10) as f32 * 0.1);
        p.label = if k % 3 == 0 {
            label::GROUND
        } else {
            label::NOT_GROUND
        };
        pts.push(p);
    }
    pts
}

#[test]
fn no_allocation_per_frame_after_warm_up() {
    let methods = [
        Method::Dbscan(DbscanParams {
            eps_m: 0.5,
            min_points: 5,
        }),
        Method::Euclidean(EuclideanParams {
            tolerance_m: 0.4,
            min_points: 3,
            max_points: 10_000,
        }),
        Method::RingBridging(RingBridgingParams::default()),
        // With ring neighbours, the wall split (the person of `frame` splits off) and
        // the object merge (the end-on cars of `frame` are joined by it).
        Method::RingBridging(RingBridgingParams {
            tolerance_m: 0.34,
            ring_neighbours: Some(RingNeighbourParams::default()),
            wall_split: Some(WallSplitParams::default()),
            object_merge: Some(ObjectMergeParams::default()),
            ..RingBridgingParams::default()
        }),
    ];
    let frames: Vec<Vec<Point>> = (0..6).map(frame).collect();
    // The merge and split paths are exercised: they join and split clusters here.
    {
        let (mut out, mut boxes) = (vec![Point::default(); 10_000], [ClusterBox::default(); 99]);
        let mut ws = Workspace::new();
        let mut count = |m: &Method| {
            let r = cluster(m, BoxFit::Pca, &frames[0], &mut out, &mut boxes, &mut ws).unwrap();
            r.clusters + r.truncated_clusters + r.rejected_clusters
        };
        let Method::RingBridging(merging) = methods[3] else {
            unreachable!()
        };
        let plain = Method::RingBridging(RingBridgingParams {
            object_merge: None,
            ..merging
        });
        let (a, b) = (count(&methods[3]), count(&plain));
        assert!(a < b, "{a} {b}");
        let unsplit = Method::RingBridging(RingBridgingParams {
            wall_split: None,
            ..merging
        });
        let c = count(&unsplit);
        assert_eq!(a, c + 1, "the person splits off: {a} {c}");
    }
    let mut out = vec![Point::default(); 10_000];
    let mut boxes = vec![ClusterBox::default(); 20];
    let mut normals = vec![[0.0f32; 3]; 10_000];
    let mut ws = Workspace::new();
    let mut nws = NormalWorkspace::new();
    let mut run = |f: &[Point], ws: &mut Workspace, nws: &mut NormalWorkspace| {
        let mut clusters = 0;
        for m in &methods {
            for fit in [BoxFit::LShape, BoxFit::Pca] {
                clusters += cluster(m, fit, f, &mut out, &mut boxes, ws)
                    .unwrap()
                    .clusters;
            }
        }
        clusters
            + estimate_normals(f, 15, 0.8, &mut normals, nws)
                .unwrap()
                .estimated
    };
    // Warm-up on every frame: the buffers grow to the largest.
    for f in &frames {
        run(f, &mut ws, &mut nws);
    }
    let before = allocations();
    let mut work = 0;
    for _ in 0..3 {
        for f in &frames {
            work += run(f, &mut ws, &mut nws);
        }
    }
    assert_eq!(allocations() - before, 0);
    assert!(work > 0);
}
