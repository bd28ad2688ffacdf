//! Frame buffers and the one RGB → gray conversion used for network input.

use std::path::Path;

use crate::events::SensorSize;

/// The gray value of an RGB pixel: ITU-R BT.601 luma, `0.299 R + 0.587 G + 0.114 B`,
/// scaled to [0, 1] (what OpenCV's `cvtColor(RGB2GRAY)` computes). Every gray input to
/// the network goes through this function.
#[inline]
pub fn luma(r: u8, g: u8, b: u8) -> f32 {
    (0.299 * r as f32 + 0.587 * g as f32 + 0.114 * b as f32) / 255.0
}

/// A single-channel frame with values in [0, 1], row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct GrayFrame {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `width * height` values, row by row.
    pub data: Vec<f32>,
}

impl GrayFrame {
    /// The frame's size.
    pub fn size(&self) -> SensorSize {
        SensorSize::new(self.width as u16, self.height as u16)
    }

    /// A frame of zeros the size of `sensor`.
    pub fn zeros(sensor: SensorSize) -> Self {
        Self::filled(sensor, 0.0)
    }

    /// A frame the size of `sensor` with every pixel `v`.
    pub fn filled(sensor: SensorSize, v: f32) -> Self {
        let (width, height) = (sensor.width as usize, sensor.height as usize);
        Self { width, height, data: vec![v; width * height] }
    }

    /// The value at `(x, y)`.
    #[inline]
    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// 8-bit gray pixels (values clamped to [0, 1], rounded).
    pub fn to_u8(&self) -> Vec<u8> {
        self.data.iter().map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect()
    }

    /// Writes an 8-bit gray PNG.
    pub fn save_png(&self, path: &Path) -> Result<(), image::ImageError> {
        image::save_buffer(path, &self.to_u8(), self.width as u32, self.height as u32, image::ColorType::L8)
    }
}

/// A three-channel 8-bit frame, row-major RGB.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RgbFrame {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `3 * width * height` bytes: R, G, B for each pixel, row by row.
    pub data: Vec<u8>,
}

impl RgbFrame {
    /// A black frame the size of `sensor`.
    pub fn black(sensor: SensorSize) -> Self {
        let (width, height) = (sensor.width as usize, sensor.height as usize);
        Self { width, height, data: vec![0; 3 * width * height] }
    }

    /// The pixel at `(x, y)`.
    pub fn at(&self, x: usize, y: usize) -> [u8; 3] {
        let i = 3 * (y * self.width + x);
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    /// The gray frame [`luma`] gives.
    pub fn to_gray(&self) -> GrayFrame {
        let data = self.data.chunks_exact(3).map(|p| luma(p[0], p[1], p[2])).collect();
        GrayFrame { width: self.width, height: self.height, data }
    }

    /// Writes an RGB PNG.
    pub fn save_png(&self, path: &Path) -> Result<(), image::ImageError> {
        image::save_buffer(path, &self.data, self.width as u32, self.height as u32, image::ColorType::Rgb8)
    }
}
