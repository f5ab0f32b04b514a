//! Image files the renderer writes: PNG (8- or 16-bit, with the colour-space choice written
//! into the file), OpenEXR (32-bit float) and animated GIF. Every file is written to a
//! temporary name beside the target and renamed, so a failed write never leaves a partial
//! file; [`check_output`] tells before any GPU work whether a path can be written at all.
//! No Vulkan.
//!
//! Colour space: the bytes are `round(255 v)` of the linear render values (SPEC §4), and the
//! viewer shows exactly these bytes on a UNORM swapchain, that is, the display treats them as
//! sRGB. So PNGs carry an `sRGB` chunk by default ([`ColorSpace::Srgb`]): other tools then show
//! them as the viewer does. [`ColorSpace::Linear`] writes `gAMA` 1.0 instead, for tools that
//! should treat the values as linear light. EXR files hold the float values as rendered.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::frame::Frame;

/// What an output file's extension asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageKind {
    /// `.png`.
    Png,
    /// `.exr`.
    Exr,
    /// `.gif` (animations only).
    Gif,
}

/// The colour space a PNG declares.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ColorSpace {
    /// An `sRGB` chunk: show the bytes as they are (as the viewer does).
    #[default]
    Srgb,
    /// `gAMA` 1.0: the bytes are linear light.
    Linear,
}

/// How frames are written.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OutputDesc {
    /// PNG: 16 bits per channel instead of 8.
    pub bits16: bool,
    /// Alpha is the accumulated opacity A (the frame must have been rendered on a black
    /// background: its colour is then premultiplied, and PNG gets it divided by A); otherwise
    /// alpha is written opaque.
    pub transparent: bool,
    /// What the PNG declares.
    pub color_space: ColorSpace,
}

/// The kind of image `path` names by its extension.
///
/// # Errors
/// [`Error::Image`] for any other extension.
pub fn image_kind(path: &Path) -> Result<ImageKind> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "png" => Ok(ImageKind::Png),
        "exr" => Ok(ImageKind::Exr),
        "gif" => Ok(ImageKind::Gif),
        _ => Err(Error::Image {
            path: path.to_path_buf(),
            reason: if ext.is_empty() {
                "has no extension: use .png, .exr (float) or .gif (animations)".into()
            } else {
                format!(
                    "unknown image format `.{ext}`: use .png, .exr (float) or .gif (animations)"
                )
            },
        }),
    }
}

/// Checks that `path` can be written: its folder exists and takes a new file. Creates and
/// removes a temporary file there; does not touch `path` itself.
///
/// # Errors
/// [`Error::Io`] naming the folder when it is missing, not a folder or not writable.
pub fn check_writable(path: &Path) -> Result<()> {
    let dir = folder_of(path);
    match std::fs::metadata(&dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(Error::io(
                &dir,
                std::io::Error::other("the output folder does not exist"),
            ));
        }
        Err(e) => return Err(Error::io(&dir, e)),
        Ok(m) if !m.is_dir() => {
            return Err(Error::io(
                &dir,
                std::io::Error::other("the output's folder is not a folder"),
            ));
        }
        Ok(_) => {}
    }
    if path.is_dir() {
        return Err(Error::io(
            path,
            std::io::Error::other("is a folder, not a file to write"),
        ));
    }
    let probe = temp_name(path);
    std::fs::File::create(&probe).map_err(|e| Error::io(&dir, e))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// [`check_writable`] and a known image extension (`gif` only when `animation`).
///
/// # Errors
/// As [`check_writable`] and [`image_kind`].
pub fn check_output(path: &Path, animation: bool) -> Result<ImageKind> {
    let kind = image_kind(path)?;
    if kind == ImageKind::Gif && !animation {
        return Err(Error::Image {
            path: path.to_path_buf(),
            reason: "a .gif holds an animation: add --turntable N or --sweep-clip N, or write \
                     .png or .exr"
                .into(),
        });
    }
    check_writable(path)?;
    Ok(kind)
}

fn folder_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// A hidden temporary name beside `path`, unique to this process.
fn temp_name(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
    folder_of(path).join(format!(".{name}.{}.tmp", std::process::id()))
}

/// Writes `bytes` to `path` through a temporary file and a rename.
///
/// # Errors
/// [`Error::Io`] when the file cannot be written (nothing is left behind).
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    write_with(path, |file| {
        file.write_all(bytes)
            .map_err(|e| Error::io(path, e).to_string())
    })
}

/// Creates a temporary file beside `path`, lets `write` fill it, then renames it to `path`;
/// on any failure the temporary file is removed.
fn write_with(
    path: &Path,
    write: impl FnOnce(&mut std::fs::File) -> std::result::Result<(), String>,
) -> Result<()> {
    let tmp = temp_name(path);
    let result = (|| {
        let mut file = std::fs::File::create(&tmp).map_err(|e| Error::io(path, e))?;
        write(&mut file).map_err(|reason| Error::Image {
            path: path.to_path_buf(),
            reason,
        })?;
        file.sync_all().map_err(|e| Error::io(path, e))?;
        drop(file);
        std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// The frame's RGBA values as they go into a file: opaque, or with straight (PNG) or
/// premultiplied (EXR) colour and alpha A.
fn pixels_for(frame: &Frame, transparent: bool, straight: bool) -> Vec<[f32; 4]> {
    frame
        .pixels
        .iter()
        .map(|&[r, g, b, a]| {
            if !transparent {
                [r, g, b, 1.0]
            } else if straight && a > 0.0 {
                let s = |v: f32| (v / a).clamp(0.0, 1.0);
                [s(r), s(g), s(b), a]
            } else {
                [r, g, b, a]
            }
        })
        .collect()
}

/// Writes `frame` to `path` in the format its extension names (`.png` or `.exr`).
///
/// # Errors
/// [`Error::Image`] for an unknown extension or an encoder error, [`Error::Io`] when the file
/// cannot be written.
pub fn save_frame(frame: &Frame, path: &Path, desc: &OutputDesc) -> Result<()> {
    match image_kind(path)? {
        ImageKind::Png => save_png(frame, path, desc),
        ImageKind::Exr => save_exr(frame, path, desc.transparent),
        ImageKind::Gif => save_gif(std::slice::from_ref(frame), path, 100, desc.transparent),
    }
}

fn save_png(frame: &Frame, path: &Path, desc: &OutputDesc) -> Result<()> {
    let pixels = pixels_for(frame, desc.transparent, true);
    let bytes: Vec<u8> = if desc.bits16 {
        pixels
            .iter()
            .flatten()
            .flat_map(|v| ((65535.0 * v.clamp(0.0, 1.0)).round() as u16).to_be_bytes())
            .collect()
    } else {
        pixels
            .iter()
            .flatten()
            .map(|v| (255.0 * v.clamp(0.0, 1.0)).round() as u8)
            .collect()
    };
    write_with(path, |file| {
        let mut encoder =
            png::Encoder::new(std::io::BufWriter::new(file), frame.width, frame.height);
        encoder.set_color(png::ColorType::Rgba);
        encoder.set_depth(if desc.bits16 {
            png::BitDepth::Sixteen
        } else {
            png::BitDepth::Eight
        });
        match desc.color_space {
            ColorSpace::Srgb => encoder.set_source_srgb(png::SrgbRenderingIntent::Perceptual),
            ColorSpace::Linear => encoder.set_source_gamma(png::ScaledFloat::new(1.0)),
        }
        let mut writer = encoder.write_header().map_err(|e| e.to_string())?;
        writer.write_image_data(&bytes).map_err(|e| e.to_string())?;
        writer.finish().map_err(|e| e.to_string())
    })
}

fn save_exr(frame: &Frame, path: &Path, transparent: bool) -> Result<()> {
    let pixels = pixels_for(frame, transparent, false);
    let data: Vec<f32> = pixels.into_iter().flatten().collect();
    let image =
        image::Rgba32FImage::from_raw(frame.width, frame.height, data).ok_or_else(|| {
            Error::Image {
                path: path.to_path_buf(),
                reason: "frame size does not match its pixels".into(),
            }
        })?;
    write_with(path, |file| {
        image::DynamicImage::ImageRgba32F(image)
            .write_to(file, image::ImageFormat::OpenExr)
            .map_err(|e| e.to_string())
    })
}

/// Writes `frames` as a looping GIF, `delay_ms` per frame (GIF keeps hundredths of a second).
/// GIF has no partial alpha: with `transparent`, pixels with A < 0.5 are transparent.
///
/// # Errors
/// [`Error::Image`] for frames of different sizes or an encoder error, [`Error::Io`] when the
/// file cannot be written.
pub fn save_gif(frames: &[Frame], path: &Path, delay_ms: u32, transparent: bool) -> Result<()> {
    use image::codecs::gif::{GifEncoder, Repeat};
    let first = frames.first().ok_or_else(|| Error::Image {
        path: path.to_path_buf(),
        reason: "no frames".into(),
    })?;
    if frames
        .iter()
        .any(|f| (f.width, f.height) != (first.width, first.height))
    {
        return Err(Error::Image {
            path: path.to_path_buf(),
            reason: "frames differ in size".into(),
        });
    }
    write_with(path, |file| {
        // Speed 10 of 1..30: NeuQuant's palettes are good enough for renders and fast.
        let mut encoder = GifEncoder::new_with_speed(std::io::BufWriter::new(file), 10);
        encoder
            .set_repeat(Repeat::Infinite)
            .map_err(|e| e.to_string())?;
        for frame in frames {
            let bytes: Vec<u8> = pixels_for(frame, transparent, true)
                .iter()
                .flat_map(|p| {
                    let a = if transparent && p[3] < 0.5 { 0 } else { 255 };
                    let c = |v: f32| (255.0 * v.clamp(0.0, 1.0)).round() as u8;
                    [c(p[0]), c(p[1]), c(p[2]), a]
                })
                .collect();
            let rgba = image::RgbaImage::from_raw(frame.width, frame.height, bytes)
                .ok_or("frame size does not match its pixels")?;
            let delay = image::Delay::from_numer_denom_ms(delay_ms, 1);
            encoder
                .encode_frame(image::Frame::from_parts(rgba, 0, 0, delay))
                .map_err(|e| e.to_string())?;
        }
        Ok(())
    })
}

/// Expands a frame pattern: `frames/%03d.png` with `i` = 7 gives `frames/007.png`; `%d` and
/// `%0Nd` are understood. `None` when the pattern has no such field.
pub fn frame_path(pattern: &Path, i: usize) -> Option<PathBuf> {
    let text = pattern.to_string_lossy();
    let start = text.find('%')?;
    let rest = &text[start + 1..];
    let end = rest.find('d')?;
    let spec = &rest[..end];
    let width: usize = if spec.is_empty() {
        0
    } else {
        spec.strip_prefix('0').unwrap_or(spec).parse().ok()?
    };
    Some(PathBuf::from(format!(
        "{}{i:0width$}{}",
        &text[..start],
        &rest[end + 1..]
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_and_kinds() {
        assert_eq!(
            frame_path(Path::new("frames/%03d.png"), 7),
            Some(PathBuf::from("frames/007.png"))
        );
        assert_eq!(
            frame_path(Path::new("f%d.png"), 12),
            Some(PathBuf::from("f12.png"))
        );
        assert_eq!(frame_path(Path::new("spin.gif"), 1), None);
        assert_eq!(image_kind(Path::new("a.PNG")).unwrap(), ImageKind::Png);
        let e = image_kind(Path::new("a.jpg")).unwrap_err().to_string();
        assert!(e.contains(".jpg") && e.contains(".png"), "{e}");
    }
}
