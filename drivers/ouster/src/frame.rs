//! Per-frame field images (RANGE, REFLECTIVITY, SIGNAL, NEAR_IR, …) and column headers,
//! kept as the packets' pixel bytes as they arrive, read in ouster-sdk's staggered layout.

use crate::format::Profile;
use crate::metadata::SensorInfo;

/// A per-pixel field of the frame image (ouster-sdk `ChanField` names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Field {
    /// First return range, mm (u32).
    Range,
    /// First return reflectivity (u8).
    Reflectivity,
    /// First return signal, photons (u16).
    Signal,
    /// Ambient near-infrared, photons (u16).
    NearIr,
    /// First return flags (u8).
    Flags,
    /// Second return range, mm (u32).
    Range2,
    /// Second return reflectivity (u8).
    Reflectivity2,
    /// Second return signal (u16).
    Signal2,
    /// Second return flags (u8).
    Flags2,
}

impl Field {
    /// Every field.
    pub const ALL: [Field; 9] = [
        Field::Range,
        Field::Reflectivity,
        Field::Signal,
        Field::NearIr,
        Field::Flags,
        Field::Range2,
        Field::Reflectivity2,
        Field::Signal2,
        Field::Flags2,
    ];

    /// ouster-sdk's name ("RANGE", "NEAR_IR", …).
    pub fn name(self) -> &'static str {
        match self {
            Field::Range => "RANGE",
            Field::Reflectivity => "REFLECTIVITY",
            Field::Signal => "SIGNAL",
            Field::NearIr => "NEAR_IR",
            Field::Flags => "FLAGS",
            Field::Range2 => "RANGE2",
            Field::Reflectivity2 => "REFLECTIVITY2",
            Field::Signal2 => "SIGNAL2",
            Field::Flags2 => "FLAGS2",
        }
    }

    /// Bytes per value in ouster-sdk's array (u32 ranges, u16 signal/near-IR, u8 others).
    pub fn value_bytes(self) -> usize {
        match self {
            Field::Range | Field::Range2 => 4,
            Field::Signal | Field::Signal2 | Field::NearIr => 2,
            Field::Reflectivity | Field::Reflectivity2 | Field::Flags | Field::Flags2 => 1,
        }
    }

    /// Whether packets of `profile` carry this field.
    pub fn in_profile(self, profile: Profile) -> bool {
        match self {
            Field::Range | Field::Reflectivity | Field::Flags | Field::NearIr => true,
            Field::Signal => profile.has_signal(),
            Field::Range2 | Field::Reflectivity2 | Field::Flags2 => profile.is_dual(),
            Field::Signal2 => profile == Profile::Rng19Rfl8Sig16Nir16Dual,
        }
    }
}

/// One frame's images: H × W staggered pixels and W column headers. Columns that never
/// arrived (or arrived invalid) read as zero, as in ouster-sdk's `LidarFrame`.
///
/// Pixels are kept as the packets' raw pixel bytes, column-major (`col * H + row`, one
/// packet column is one contiguous copy) and decoded when read ([`Self::value`]): a
/// column arrives as one `memcpy` instead of five scattered stores per pixel, and the
/// points are decoded from the same bytes in one pass when the frame closes. The
/// `write_*_row_major_le` methods produce ouster-sdk's row-major bytes.
#[derive(Debug, Clone)]
pub struct FrameFields {
    rows: usize,
    columns: usize,
    profile: Profile,
    pixel_shift_by_row: Vec<i32>,
    /// Raw pixel bytes, `(col * H + row) * pixel_bytes`.
    pub(crate) pixels: Vec<u8>,
    pub(crate) timestamp_ns: Vec<u64>,
    pub(crate) measurement_id: Vec<u16>,
    pub(crate) status: Vec<u32>,
    /// Column holds a valid measurement of this frame.
    pub(crate) filled: Vec<bool>,
}

impl FrameFields {
    /// Zeroed images for the sensor's geometry and profile.
    pub fn new(info: &SensorInfo) -> FrameFields {
        let rows = usize::from(info.pixels_per_column);
        let columns = usize::from(info.columns_per_frame);
        let profile = info.profile;
        FrameFields {
            rows,
            columns,
            profile,
            pixel_shift_by_row: info.pixel_shift_by_row.clone(),
            pixels: vec![0; rows * columns * profile.pixel_bytes()],
            timestamp_ns: vec![0; columns],
            measurement_id: vec![0; columns],
            status: vec![0; columns],
            filled: vec![false; columns],
        }
    }

    /// Rows (H, channels).
    pub fn height(&self) -> usize {
        self.rows
    }

    /// Columns (W).
    pub fn width(&self) -> usize {
        self.columns
    }

    /// Packet profile the frame was decoded from.
    pub fn profile(&self) -> Profile {
        self.profile
    }

    /// Whether this profile carries `field`.
    pub fn has(&self, field: Field) -> bool {
        field.in_profile(self.profile)
    }

    /// Value of `field` at (`row`, `col`) of the staggered image; 0 if the profile lacks
    /// the field or the pixel is outside the image.
    pub fn value(&self, field: Field, row: usize, col: usize) -> u32 {
        if row >= self.rows || col >= self.columns || !self.has(field) {
            return 0;
        }
        let size = self.profile.pixel_bytes();
        let at = (col * self.rows + row) * size;
        let Some(bytes) = self.pixels.get(at..at + size) else {
            return 0;
        };
        let p = self.profile.decode_pixel(bytes);
        match field {
            Field::Range => p.range_mm,
            Field::Reflectivity => u32::from(p.reflectivity),
            Field::Signal => u32::from(p.signal),
            Field::NearIr => u32::from(p.near_ir),
            Field::Flags => u32::from(p.flags),
            Field::Range2 => p.range2_mm,
            Field::Reflectivity2 => u32::from(p.reflectivity2),
            Field::Signal2 => u32::from(p.signal2),
            Field::Flags2 => u32::from(p.flags2),
        }
    }

    /// Append `field` as ouster-sdk's staggered H × W row-major array of little-endian
    /// values ([`Field::value_bytes`] each) to `out`; `false` (nothing written) if the
    /// profile lacks the field.
    pub fn write_row_major_le(&self, field: Field, out: &mut Vec<u8>) -> bool {
        self.write_le(field, out, |_, col| col)
    }

    /// As [`write_row_major_le`](Self::write_row_major_le), destaggered: pixel (row, c) of
    /// the output is staggered column `(c − pixel_shift_by_row[row]) mod W` (`np.roll`).
    pub fn write_destaggered_row_major_le(&self, field: Field, out: &mut Vec<u8>) -> bool {
        self.write_le(field, out, |row, col| self.staggered_column(row, col))
    }

    fn write_le(
        &self,
        field: Field,
        out: &mut Vec<u8>,
        source_col: impl Fn(usize, usize) -> usize,
    ) -> bool {
        if !self.has(field) {
            return false;
        }
        out.reserve(self.rows * self.columns * field.value_bytes());
        for row in 0..self.rows {
            for col in 0..self.columns {
                let v = self.value(field, row, source_col(row, col));
                out.extend_from_slice(&v.to_le_bytes()[..field.value_bytes()]);
            }
        }
        true
    }

    /// The staggered column shown at destaggered column `col` of `row`.
    pub fn staggered_column(&self, row: usize, col: usize) -> usize {
        let w = self.columns as i64;
        if w == 0 {
            return 0;
        }
        let shift = i64::from(self.pixel_shift_by_row.get(row).copied().unwrap_or(0));
        (col as i64 - shift).rem_euclid(w) as usize
    }

    /// Column timestamps, ns (0 for columns that did not arrive).
    pub fn timestamps_ns(&self) -> &[u64] {
        &self.timestamp_ns
    }

    /// Column measurement ids (0 for columns that did not arrive).
    pub fn measurement_ids(&self) -> &[u16] {
        &self.measurement_id
    }

    /// Column status words (0 for columns that did not arrive); ouster-sdk's STATUS.
    pub fn statuses(&self) -> &[u32] {
        &self.status
    }

    /// Whether column `col` holds a valid measurement of this frame.
    pub fn column_filled(&self, col: usize) -> bool {
        self.filled.get(col).copied().unwrap_or(false)
    }

    /// Mark every column empty, ready for a new frame (pixels are zeroed at the end).
    pub(crate) fn reset(&mut self) {
        self.filled.fill(false);
    }

    /// Zero the pixels and headers of every column not filled (after the last packet).
    pub(crate) fn zero_unfilled(&mut self) {
        let column_bytes = self.rows * self.profile.pixel_bytes();
        for col in 0..self.columns {
            if self.filled[col] {
                continue;
            }
            self.timestamp_ns[col] = 0;
            self.measurement_id[col] = 0;
            self.status[col] = 0;
            if let Some(s) = self
                .pixels
                .get_mut(col * column_bytes..(col + 1) * column_bytes)
            {
                s.fill(0);
            }
        }
    }

    /// One column's raw pixel bytes (H × pixel_bytes; empty for `col ≥ W`).
    pub(crate) fn column_pixels(&self, col: usize) -> &[u8] {
        let column_bytes = self.rows * self.profile.pixel_bytes();
        self.pixels
            .get(col * column_bytes..(col + 1) * column_bytes)
            .unwrap_or(&[])
    }

    /// Store one valid column's pixel bytes as column `col` (`col < W`, `pixels`
    /// exactly H × pixel_bytes long: the caller checked both).
    pub(crate) fn write_column(
        &mut self,
        col: usize,
        timestamp_ns: u64,
        status: u32,
        pixels: &[u8],
    ) {
        let column_bytes = self.rows * self.profile.pixel_bytes();
        self.timestamp_ns[col] = timestamp_ns;
        self.measurement_id[col] = col as u16;
        self.status[col] = status;
        self.filled[col] = true;
        if let Some(dst) = self
            .pixels
            .get_mut(col * column_bytes..(col + 1) * column_bytes)
        {
            if dst.len() == pixels.len() {
                dst.copy_from_slice(pixels);
            }
        }
    }
}
