//! PNG output of rendered images (and reading PNGs back, for golden-image tests).
//!
//! Invariant: a PNG that goes to a new path or over a regular file is written to a temporary file
//! beside it and renamed into place, so a reader never sees a half-written image; one that goes to
//! a character device or a pipe (`/dev/null`, `/dev/stdout`) is written into it in place, every
//! write error reported; anything else (a directory, a block device, a socket) is refused. A
//! device node is never replaced.

use std::io::Write;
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

/// Writes raw 8-bit pixels as PNG: atomically over a regular file or to a new path, in place into
/// a character device or a pipe, refused anywhere else.
pub fn write_png_bytes(
    path: &Path,
    width: u32,
    height: u32,
    data: &[u8],
    color: png::ColorType,
) -> Result<(), ImageError> {
    let pngerr = |e: png::EncodingError| ImageError::Png { path: path.to_path_buf(), what: e.to_string() };
    let mut encoded = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut encoded, width, height);
        enc.set_color(color);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(pngerr)?;
        w.write_image_data(data).map_err(pngerr)?;
        w.finish().map_err(pngerr)?;
    }
    write_output(path, &encoded)
}

/// Writes `bytes` to `path` as [`write_png_bytes`] does: atomically to a new path or over a
/// regular file (through a symlink, over its target), in place into a character device or a FIFO,
/// refused for anything else.
pub fn write_output(path: &Path, bytes: &[u8]) -> Result<(), ImageError> {
    let io = |source| ImageError::Io { path: path.to_path_buf(), source };
    match std::fs::metadata(path) {
        Ok(meta) if meta.is_file() => {
            // Replace the file the path resolves to, so a symlink keeps pointing at the image.
            let target = path.canonicalize().map_err(io)?;
            crate::common::write_atomic(&target, bytes).map_err(io)
        }
        Ok(meta) => write_special(path, meta.file_type(), bytes),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => crate::common::write_atomic(path, bytes).map_err(io),
        Err(e) => Err(io(e)),
    }
}

/// Writes into an existing path that is not a regular file: a character device or a FIFO in
/// place; a directory, block device or socket is refused.
fn write_special(path: &Path, ft: std::fs::FileType, bytes: &[u8]) -> Result<(), ImageError> {
    let io = |source| ImageError::Io { path: path.to_path_buf(), source };
    let refuse = |what: &str| {
        io(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("is {what}; write the image to a regular file, a character device or a pipe"),
        ))
    };
    if ft.is_dir() {
        return Err(refuse("a directory"));
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
        if !(ft.is_char_device() || ft.is_fifo()) {
            return Err(refuse(if ft.is_block_device() { "a block device" } else { "a socket" }));
        }
        // Opened without blocking, so a FIFO nobody reads fails at once (ENXIO) instead of
        // hanging; once open, writes block again as they should.
        let mut file = std::fs::OpenOptions::new().write(true).custom_flags(libc::O_NONBLOCK).open(path).map_err(io)?;
        set_blocking(&file).map_err(io)?;
        file.write_all(bytes).and_then(|()| file.flush()).map_err(io)
    }
    #[cfg(not(unix))]
    {
        let _ = bytes;
        Err(refuse("not a regular file"))
    }
}

/// Clears `O_NONBLOCK` on an open file.
#[cfg(unix)]
fn set_blocking(file: &std::fs::File) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    let fd = file.as_raw_fd();
    // SAFETY: fcntl with F_GETFL/F_SETFL on a descriptor this function borrows open; no memory is
    // passed.
    let flags = unsafe { libc::fcntl(fd, libc::F_GETFL) };
    if flags < 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: as above.
    if unsafe { libc::fcntl(fd, libc::F_SETFL, flags & !libc::O_NONBLOCK) } < 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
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
