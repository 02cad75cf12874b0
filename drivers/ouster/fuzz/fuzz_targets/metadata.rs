//! Any bytes (as UTF-8, invalid sequences replaced) through the sensor metadata parser:
//! must return metadata or an error, never panic; metadata it accepts must validate
//! again, and must build a decoder, an XYZ table with finite entries, and frame fields.
#![no_main]

use libfuzzer_sys::fuzz_target;
use lidarflow_ouster::{Decoder, DecoderConfig, FrameFields, SensorInfo, XyzLut};

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let info = match SensorInfo::from_json(&text) {
        Ok(info) => info,
        Err(e) => {
            let _ = e.to_string();
            return;
        }
    };
    assert!(
        info.validate().is_ok(),
        "from_json returned metadata that does not validate"
    );
    let _ = info.fps();
    let _ = format!("{info:?}");
    let lut = XyzLut::new(&info);
    for col in [0, lut.columns() / 2, lut.columns().saturating_sub(1)] {
        for row in 0..lut.rows() {
            for range_mm in [0, 1, 1_000, u32::MAX >> 12] {
                let [x, y, z] = lut.xyz(row, col, range_mm);
                assert!(x.is_finite() && y.is_finite() && z.is_finite());
            }
        }
    }
    let _ = FrameFields::new(&info);
    let _ = Decoder::new(&info, DecoderConfig::default());
});
