//! A rendered image read back from the GPU, and its PNG or JPEG encoding.

use std::io::Cursor;

use crate::RenderError;

/// Tightly packed RGBA8 pixels (sRGB), top row first.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width · height · 4` bytes.
    pub rgba: Vec<u8>,
}

/// The encodings a render can return.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Encoding {
    /// PNG (lossless).
    #[default]
    Png,
    /// JPEG at a quality 1..=100 (no alpha).
    Jpeg(u8),
    /// The raw RGBA8 bytes.
    Rgba8,
}

impl Image {
    /// The image encoded.
    ///
    /// # Errors
    /// [`RenderError::Encode`].
    pub fn encode(&self, encoding: Encoding) -> Result<Vec<u8>, RenderError> {
        match encoding {
            Encoding::Rgba8 => Ok(self.rgba.clone()),
            Encoding::Png => {
                let mut out = Vec::new();
                image::codecs::png::PngEncoder::new_with_quality(
                    &mut out,
                    image::codecs::png::CompressionType::Fast,
                    image::codecs::png::FilterType::Adaptive,
                )
                .write_image_rgba(self)?;
                Ok(out)
            }
            Encoding::Jpeg(q) => {
                let rgb: Vec<u8> = self
                    .rgba
                    .chunks_exact(4)
                    .flat_map(|p| [p[0], p[1], p[2]])
                    .collect();
                let mut out = Cursor::new(Vec::new());
                image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, q.clamp(1, 100))
                    .encode(
                        &rgb,
                        self.width,
                        self.height,
                        image::ExtendedColorType::Rgb8,
                    )
                    .map_err(|e| RenderError::Encode(e.to_string()))?;
                Ok(out.into_inner())
            }
        }
    }

    /// Decodes a PNG (for golden images and tests).
    ///
    /// # Errors
    /// [`RenderError::Encode`] when the bytes are not a PNG.
    pub fn from_png(bytes: &[u8]) -> Result<Self, RenderError> {
        let img = image::load_from_memory_with_format(bytes, image::ImageFormat::Png)
            .map_err(|e| RenderError::Encode(e.to_string()))?
            .to_rgba8();
        Ok(Self {
            width: img.width(),
            height: img.height(),
            rgba: img.into_raw(),
        })
    }

    /// Pixel `(x, y)` as RGBA.
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 4] {
        let i = ((y * self.width + x) * 4) as usize;
        [
            self.rgba[i],
            self.rgba[i + 1],
            self.rgba[i + 2],
            self.rgba[i + 3],
        ]
    }
}

trait WriteRgba {
    fn write_image_rgba(self, img: &Image) -> Result<(), RenderError>;
}

impl<W: std::io::Write> WriteRgba for image::codecs::png::PngEncoder<W> {
    fn write_image_rgba(self, img: &Image) -> Result<(), RenderError> {
        use image::ImageEncoder;
        self.write_image(
            &img.rgba,
            img.width,
            img.height,
            image::ExtendedColorType::Rgba8,
        )
        .map_err(|e| RenderError::Encode(e.to_string()))
    }
}

/// How two images differ: per-pixel mean absolute difference over RGB (0..255) and its
/// 99th percentile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageDiff {
    /// Mean over pixels of the mean absolute RGB difference.
    pub mean: f32,
    /// 99th percentile of the same.
    pub p99: f32,
}

/// Compares two images of the same size.
///
/// # Errors
/// [`RenderError::BadRequest`] when the sizes differ.
pub fn diff(a: &Image, b: &Image) -> Result<ImageDiff, RenderError> {
    if (a.width, a.height) != (b.width, b.height) {
        return Err(RenderError::BadRequest(format!(
            "images differ in size: {}×{} vs {}×{}",
            a.width, a.height, b.width, b.height
        )));
    }
    let mut d: Vec<f32> = a
        .rgba
        .chunks_exact(4)
        .zip(b.rgba.chunks_exact(4))
        .map(|(p, q)| {
            (0..3)
                .map(|i| (p[i] as f32 - q[i] as f32).abs())
                .sum::<f32>()
                / 3.0
        })
        .collect();
    let mean = d.iter().sum::<f32>() / d.len().max(1) as f32;
    d.sort_by(f32::total_cmp);
    let p99 = d
        .get((d.len() as f32 * 0.99) as usize)
        .copied()
        .unwrap_or(0.0);
    Ok(ImageDiff { mean, p99 })
}
