//! Any bytes as a point cloud file of any format (the first byte picks it): reading
//! must return points or an error, never panic or allocate what the header merely
//! claims; points read must write back in the same format and read again.
#![no_main]

use libfuzzer_sys::fuzz_target;
use lidarflow_files::{read_points, write_points, Format};

fuzz_target!(|data: &[u8]| {
    let Some((&selector, file)) = data.split_first() else {
        return;
    };
    let format = Format::ALL[usize::from(selector) % Format::ALL.len()];
    let Ok(points) = read_points(file, format) else {
        return;
    };
    let mut written = Vec::new();
    write_points(&mut written, format, &points).expect("points read must write back");
    let again = read_points(written.as_slice(), format).expect("a written file must read back");
    assert_eq!(again.len(), points.len(), "{format:?}");
});
