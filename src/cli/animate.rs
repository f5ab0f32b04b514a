//! `vkvol render --turntable N` and `--sweep-clip N`: N frames of one scene with one volume
//! upload (or, for a paged volume, one brick pool that keeps its bricks from frame to frame:
//! `render/paged.rs`), a progress bar, and either one GIF or a numbered file per frame
//! (`frames/%03d.png`).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};

use vkvol::frame::Frame;
use vkvol::output::{self, ImageKind, OutputDesc};
use vkvol::render::{OutputFormat, Renderer};
use vkvol::scene::{Scene, camera};
use vkvol::vk::Device;
use vkvol::volume::Volume;

use super::{check_validation, progress};

/// The most frames one animation may have.
pub const MAX_FRAMES: usize = 3600;

/// Which animation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Animation {
    /// N views at equal steps around the target, about the camera's up axis.
    Turntable(usize),
    /// N positions of the clip plane, from nothing hidden to almost everything hidden.
    SweepClip(usize),
}

impl Animation {
    /// The frame count.
    pub fn frames(self) -> usize {
        match self {
            Animation::Turntable(n) | Animation::SweepClip(n) => n,
        }
    }

    /// The flag that asked for it.
    pub fn flag(self) -> &'static str {
        match self {
            Animation::Turntable(_) => "--turntable",
            Animation::SweepClip(_) => "--sweep-clip",
        }
    }

    /// The scene of frame `i`.
    pub fn scene(self, scene: &Scene, i: usize) -> Scene {
        let mut s = scene.clone();
        match self {
            Animation::Turntable(n) => {
                // Cannot fail: a pure azimuth turn keeps the elevation, which the scene's
                // validation already keeps off the up axis.
                let _ = camera::orbit(&mut s.camera, 360.0 * i as f64 / n as f64, 0.0, 1.0);
            }
            Animation::SweepClip(n) => {
                let [a, b, c, _] = if scene.clip.enabled {
                    scene.clip.plane
                } else {
                    [0.0, 0.0, 1.0, 0.0]
                };
                // a x + b y + c z over the unit cube spans [-reach, reach]: from d = -reach
                // nothing is hidden, towards d = +reach everything is.
                let reach = a.abs() + b.abs() + c.abs();
                let d = -reach + 2.0 * reach * i as f64 / n as f64;
                s.clip.enabled = true;
                s.clip.plane = [a, b, c, d];
            }
        }
        s
    }
}

/// Checks an animation's `--out`: a `.gif`, or a `%d` pattern of `.png` / `.exr` files whose
/// folder exists.
///
/// # Errors
/// A message naming `--out` and the forms it takes.
pub fn check_out(out: &Path, animation: Animation) -> Result<()> {
    let first = output::frame_path(out, 0);
    let kind = output::image_kind(first.as_deref().unwrap_or(out))?;
    match (kind, &first) {
        (ImageKind::Gif, None) => {}
        (ImageKind::Png | ImageKind::Exr, Some(_)) => {}
        (ImageKind::Gif, Some(_)) => bail!("--out: a GIF is one file: drop the %d pattern"),
        _ => bail!(
            "--out {}: {} writes an animation: use a .gif (spin.gif) or a numbered pattern \
             (frames/%03d.png)",
            out.display(),
            animation.flag()
        ),
    }
    output::check_writable(first.as_deref().unwrap_or(out))?;
    Ok(())
}

/// Renders and writes the animation of a volume held whole, on `device`, or on the CPU
/// reference without one.
pub fn run(
    device: Option<Arc<Device>>,
    scene: &Scene,
    volume: &Volume,
    animation: Animation,
    out: &Path,
    desc: &OutputDesc,
    frame_ms: u32,
) -> Result<()> {
    let Some(device) = device else {
        let mut draw = |s: &Scene, _: OutputFormat| Ok(vkvol::reference::render(s, volume));
        return write(
            &mut draw,
            scene,
            animation,
            out,
            desc,
            frame_ms,
            ", CPU reference",
        );
    };
    let mut renderer = Renderer::new(&device)?;
    // The one upload: every frame reuses the volume on the GPU.
    renderer.upload_volume(volume)?;
    let mut draw = |s: &Scene, format| Ok(renderer.render(s, format)?.frame);
    write(&mut draw, scene, animation, out, desc, frame_ms, "")?;
    drop(renderer);
    check_validation(device)
}

/// Renders the animation's frames with `draw` and writes them: one GIF, or a file per frame as
/// it is drawn. `how` ends the summary line (where the frames were drawn).
pub fn write(
    draw: &mut dyn FnMut(&Scene, OutputFormat) -> Result<Frame>,
    scene: &Scene,
    animation: Animation,
    out: &Path,
    desc: &OutputDesc,
    frame_ms: u32,
    how: &str,
) -> Result<()> {
    let n = animation.frames();
    let gif = output::frame_path(out, 0).is_none();
    let format = if desc.bits16 || output::image_kind(out).ok() == Some(ImageKind::Exr) {
        OutputFormat::Rgba32f
    } else {
        OutputFormat::Rgba8
    };
    let started = Instant::now();
    let mut bar = progress(started);
    let mut frames: Vec<Frame> = Vec::new();
    // Numbered frames are written under staging names and renamed once every frame is drawn:
    // an animation that fails part way (a paged volume's file truncated while it renders)
    // leaves the folder as it was.
    let mut staged: Vec<(PathBuf, PathBuf)> = Vec::new();
    let mut draw_all = || -> Result<()> {
        for i in 0..n {
            bar(i, n, animation.flag());
            let frame = draw(&animation.scene(scene, i), format)?;
            if gif {
                frames.push(frame);
            } else if let Some(path) = output::frame_path(out, i) {
                let part = staging_path(&path);
                staged.push((part.clone(), path));
                output::save_frame(&frame, &part, desc)?;
            }
        }
        bar(n, n, animation.flag());
        Ok(())
    };
    if let Err(e) = draw_all() {
        for (part, _) in &staged {
            let _ = std::fs::remove_file(part);
        }
        return Err(e.context(format!("{}: no frame was written", animation.flag())));
    }
    for (part, path) in &staged {
        std::fs::rename(part, path).with_context(|| format!("writing {}", path.display()))?;
    }
    if gif {
        output::save_gif(&frames, out, frame_ms, desc.transparent)?;
    }
    let written = match (output::frame_path(out, 0), output::frame_path(out, n - 1)) {
        (Some(a), Some(b)) => format!("{} .. {}", a.display(), b.display()),
        _ => out.display().to_string(),
    };
    println!(
        "wrote {written} ({n} frames, {}x{}, {:.1} s{how})",
        scene.camera.width,
        scene.camera.height,
        started.elapsed().as_secs_f64(),
    );
    Ok(())
}

/// Where frame `path` is written until the whole animation is drawn: a hidden name beside it,
/// with its extension (which picks the format).
fn staging_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let ext = path
        .extension()
        .map_or_else(String::new, |e| e.to_string_lossy().into_owned());
    path.with_file_name(format!(".{name}.partial.{ext}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use vkvol::output::ColorSpace;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn an_animation_that_fails_part_way_leaves_the_folder_as_it_was() {
        let dir = std::env::temp_dir().join(format!("vkvol-animate-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        // A frame from an earlier run, which the failed one must not replace.
        std::fs::write(dir.join("f1.png"), b"earlier").unwrap();
        let mut scene = Scene::builtin_default();
        scene.camera.width = 4;
        scene.camera.height = 3;
        let desc = OutputDesc {
            bits16: false,
            transparent: false,
            color_space: ColorSpace::Srgb,
        };
        let out = dir.join("f%d.png");
        // Four frames, the one numbered `fail` (if any) failing as a brick read would.
        let turn = |fail: Option<usize>| {
            let mut drawn = 0;
            let mut draw = |s: &Scene, _: OutputFormat| {
                drawn += 1;
                if Some(drawn) == fail {
                    bail!("a brick read failed");
                }
                Ok(Frame::filled(s.camera.width, s.camera.height, [0.5; 4]))
            };
            write(
                &mut draw,
                &scene,
                Animation::Turntable(4),
                &out,
                &desc,
                80,
                "",
            )
        };
        let e = turn(Some(3)).unwrap_err();
        assert!(format!("{e:#}").contains("a brick read failed"), "{e:#}");
        assert_eq!(names(&dir), ["f1.png"], "the failed run left files");
        assert_eq!(std::fs::read(dir.join("f1.png")).unwrap(), b"earlier");

        turn(None).unwrap();
        assert_eq!(names(&dir), ["f0.png", "f1.png", "f2.png", "f3.png"]);
        assert_ne!(std::fs::read(dir.join("f1.png")).unwrap(), b"earlier");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
