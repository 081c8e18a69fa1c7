//! PNG output of rendered images (and reading PNGs back, for golden-image tests).
//!
//! Invariant: a PNG is written to a temporary file beside the target and renamed into place, so a
//! reader never sees a half-written image.

use std::io::BufWriter;
use std::path::Path;

use voxray_core::image::Image;

/// Why an image could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    /// File system error.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// PNG encoding or decoding error.
    #[error("{}: PNG: {what}", .path.display())]
    Png {
        /// The file.
        path: std::path::PathBuf,
        /// What failed.
        what: String,
    },
}

/// Writes `image` as 8-bit RGB (or gray) PNG, atomically.
pub fn write_png(path: &Path, image: &Image, gray: bool) -> Result<(), ImageError> {
    let (data, color) =
        if gray { (image.to_gray8(), png::ColorType::Grayscale) } else { (image.to_rgb8(), png::ColorType::Rgb) };
    write_png_bytes(path, image.width() as u32, image.height() as u32, &data, color)
}

/// Writes raw 8-bit pixels as PNG, atomically.
pub fn write_png_bytes(
    path: &Path,
    width: u32,
    height: u32,
    data: &[u8],
    color: png::ColorType,
) -> Result<(), ImageError> {
    let io = |source| ImageError::Io { path: path.to_path_buf(), source };
    let pngerr = |e: png::EncodingError| ImageError::Png { path: path.to_path_buf(), what: e.to_string() };
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    {
        let file = std::fs::File::create(&tmp).map_err(io)?;
        let mut enc = png::Encoder::new(BufWriter::new(file), width, height);
        enc.set_color(color);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(pngerr)?;
        w.write_image_data(data).map_err(pngerr)?;
        w.finish().map_err(pngerr)?;
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io(e)
    })
}

/// Reads an 8-bit RGB or gray PNG into an [`Image`] (alpha 1).
pub fn read_png(path: &Path) -> Result<Image, ImageError> {
    let pngerr = |e: png::DecodingError| ImageError::Png { path: path.to_path_buf(), what: e.to_string() };
    let file = std::fs::File::open(path).map_err(|source| ImageError::Io { path: path.to_path_buf(), source })?;
    let mut reader = png::Decoder::new(std::io::BufReader::new(file)).read_info().map_err(pngerr)?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| ImageError::Png { path: path.to_path_buf(), what: "image too large".into() })?;
    let mut buf = vec![0; size];
    let info = reader.next_frame(&mut buf).map_err(pngerr)?;
    let channels = match (info.color_type, info.bit_depth) {
        (png::ColorType::Rgb, png::BitDepth::Eight) => 3,
        (png::ColorType::Grayscale, png::BitDepth::Eight) => 1,
        (c, d) => {
            return Err(ImageError::Png { path: path.to_path_buf(), what: format!("unsupported {c:?} {d:?}") });
        }
    };
    let (w, h) = (info.width as usize, info.height as usize);
    let mut img = Image::new(w, h);
    for (i, p) in img.pixels_mut().iter_mut().enumerate() {
        let px = &buf[i * channels..(i + 1) * channels];
        let f = |b: u8| b as f32 / 255.0;
        *p = if channels == 3 { [f(px[0]), f(px[1]), f(px[2]), 1.0] } else { [f(px[0]), f(px[0]), f(px[0]), 1.0] };
    }
    Ok(img)
}
