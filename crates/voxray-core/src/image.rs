//! Rendered images, the image-error metric of eq. 4.2 and difference images (Fig. 4.10b).
//!
//! Invariant: pixels are linear RGB plus accumulated opacity, finite, row 0 at the top.

/// An RGBA image of `f32`: colour with the background composited, alpha = accumulated opacity.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    width: usize,
    height: usize,
    pixels: Vec<[f32; 4]>,
}

impl Image {
    /// A black transparent image.
    pub fn new(width: usize, height: usize) -> Image {
        Image { width, height, pixels: vec![[0.0; 4]; width * height] }
    }
    /// An image of one colour.
    pub fn filled(width: usize, height: usize, pixel: [f32; 4]) -> Image {
        Image { width, height, pixels: vec![pixel; width * height] }
    }
    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }
    /// Pixels, row-major from the top row.
    pub fn pixels(&self) -> &[[f32; 4]] {
        &self.pixels
    }
    /// Mutable pixels.
    pub fn pixels_mut(&mut self) -> &mut [[f32; 4]] {
        &mut self.pixels
    }
    /// Pixel at column `x`, row `y`.
    pub fn get(&self, x: usize, y: usize) -> [f32; 4] {
        self.pixels[y * self.width + x]
    }
    /// 8-bit RGB, rounded and clamped.
    pub fn to_rgb8(&self) -> Vec<u8> {
        self.pixels.iter().flat_map(|p| [to8(p[0]), to8(p[1]), to8(p[2])]).collect()
    }
    /// 8-bit gray (Rec. 709 luminance), rounded and clamped.
    pub fn to_gray8(&self) -> Vec<u8> {
        self.pixels.iter().map(|p| to8(luminance(p))).collect()
    }
}

fn to8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// Rec. 709 luminance of a pixel.
pub fn luminance(p: &[f32; 4]) -> f32 {
    0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2]
}

/// Image error of eq. 4.2, in percent: `Σ|I_r − I| / Σ I_r × 100`, summed over the RGB channels.
/// Returns 0 when both images are black, and infinity when only the reference is.
pub fn error_percent(reference: &Image, image: &Image) -> f64 {
    assert_eq!((reference.width, reference.height), (image.width, image.height), "image sizes differ");
    let (mut diff, mut sum) = (0.0f64, 0.0f64);
    for (r, i) in reference.pixels.iter().zip(&image.pixels) {
        for c in 0..3 {
            diff += (r[c] as f64 - i[c] as f64).abs();
            sum += r[c].abs() as f64;
        }
    }
    if sum == 0.0 {
        return if diff == 0.0 { 0.0 } else { f64::INFINITY };
    }
    diff / sum * 100.0
}

/// |a − b| per channel, multiplied by `gain` (Fig. 4.10b amplifies the error to make it visible).
pub fn difference(a: &Image, b: &Image, gain: f32) -> Image {
    assert_eq!((a.width, a.height), (b.width, b.height), "image sizes differ");
    let pixels = a
        .pixels
        .iter()
        .zip(&b.pixels)
        .map(|(p, q)| {
            let d = |c: usize| ((p[c] - q[c]).abs() * gain).min(1.0);
            [d(0), d(1), d(2), 1.0]
        })
        .collect();
    Image { width: a.width, height: a.height, pixels }
}

/// Largest per-channel difference between two images.
pub fn max_abs_difference(a: &Image, b: &Image) -> f32 {
    a.pixels.iter().zip(&b.pixels).flat_map(|(p, q)| (0..4).map(move |c| (p[c] - q[c]).abs())).fold(0.0, f32::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_metric_is_relative_to_the_reference() {
        let mut r = Image::new(2, 1);
        r.pixels_mut()[0] = [0.5, 0.5, 0.5, 1.0];
        let mut i = r.clone();
        i.pixels_mut()[0][0] = 0.35;
        assert!((error_percent(&r, &i) - 10.0).abs() < 1e-4);
        assert_eq!(error_percent(&r, &r), 0.0);
        let d = difference(&r, &i, 4.0);
        assert!((d.get(0, 0)[0] - 0.6).abs() < 1e-5);
    }
}
