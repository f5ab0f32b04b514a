//! The passes and the headless renderer. Knows nothing about windows.
//!
//! Every pass shares one binding table (`glsl/common.glsl`):
//!
//! | binding | resource |
//! | --- | --- |
//! | 0 | the volume, R8_UNORM or R16_UNORM 3D texture |
//! | 1 | linear clamp-to-edge sampler |
//! | 2 | transfer-function LUT, 256 x RGBA32F 1D texture |
//! | 3 | output storage image, RGBA8 or RGBA32F |
//! | 4 | samples taken per pixel (u32 storage buffer) |
//! | 5 | [`params::Params`] uniform buffer |
//! | 8 | pre-integration table, 256² x RGBA32F 2D texture ([`preint`]) |
//!
//! Choosing a mode picks a pipeline, never a branch inside one shader.

mod interactive;
pub mod params;
mod preint;
pub mod shaders;
pub mod skipping;
mod target;

use std::sync::Arc;

use ash::vk;

use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::scene::{Mode, Scene};
use crate::transfer::Lut;
use crate::vk::{
    Buffer, BufferDesc, CommandPool, ComputePipeline, DescriptorSet, Device, Image, ImageDesc,
    ImageKind, MemoryLocation, Sampler, SetLayout, TimestampPool, cmd_image_barrier,
};
use crate::volume::{Volume, Voxels};
use params::Params;
use skipping::{BrickGrid, MaskKey};
use target::Target;

/// A compute pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Pass {
    /// Direct volume rendering.
    Dvr,
    /// Maximum intensity projection.
    Mip,
    /// First-hit isosurface with Phong lighting (SPEC §6).
    Iso,
    /// The sampling ceiling: the DVR rays' samples and nothing else.
    Ceiling,
    /// Direct volume rendering with pre-integrated classification (SPEC §4).
    DvrPreint,
}

impl Pass {
    /// The pass for a scene's mode.
    ///
    /// # Errors
    /// None today: every mode has a pass (the `Result` stays for modes still to come).
    pub fn for_mode(mode: Mode) -> Result<Pass> {
        match mode {
            Mode::Dvr => Ok(Pass::Dvr),
            Mode::Mip => Ok(Pass::Mip),
            Mode::Iso => Ok(Pass::Iso),
        }
    }

    /// The pass for a scene: its mode's, or the pre-integrated DVR pass when
    /// `render.preintegrated` is on.
    ///
    /// # Errors
    /// As [`Pass::for_mode`].
    pub fn for_scene(scene: &Scene) -> Result<Pass> {
        match Pass::for_mode(scene.render.mode)? {
            Pass::Dvr if scene.render.preintegrated => Ok(Pass::DvrPreint),
            pass => Ok(pass),
        }
    }

    /// The shader's file stem.
    pub fn name(self) -> &'static str {
        match self {
            Pass::Dvr => "dvr",
            Pass::Mip => "mip",
            Pass::Iso => "iso",
            Pass::Ceiling => "ceiling",
            Pass::DvrPreint => "dvr_preint",
        }
    }

    /// Whether the pass can skip empty bricks. The ceiling samples everything by definition;
    /// pre-integration reads segments that may reach from a visible brick into an empty one.
    pub fn skips(self) -> bool {
        matches!(self, Pass::Dvr | Pass::Mip | Pass::Iso)
    }

    const ALL: [Pass; 5] = [
        Pass::Dvr,
        Pass::Mip,
        Pass::Iso,
        Pass::Ceiling,
        Pass::DvrPreint,
    ];
}

/// The output image's format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum OutputFormat {
    /// RGBA8_UNORM: display and PNG.
    Rgba8,
    /// RGBA32_SFLOAT: accuracy work.
    Rgba32f,
}

impl OutputFormat {
    /// The format's name in shader file names.
    pub fn name(self) -> &'static str {
        match self {
            OutputFormat::Rgba8 => "rgba8",
            OutputFormat::Rgba32f => "rgba32f",
        }
    }

    /// The Vulkan format.
    pub fn vk(self) -> vk::Format {
        match self {
            OutputFormat::Rgba8 => vk::Format::R8G8B8A8_UNORM,
            OutputFormat::Rgba32f => vk::Format::R32G32B32A32_SFLOAT,
        }
    }

    const ALL: [OutputFormat; 2] = [OutputFormat::Rgba8, OutputFormat::Rgba32f];
}

/// What one rendered frame gives back.
#[derive(Clone, Debug)]
pub struct Rendered {
    /// The image.
    pub frame: Frame,
    /// Samples taken, over all pixels.
    pub samples: u64,
    /// GPU time of the pass, milliseconds (from timestamp queries).
    pub gpu_ms: f64,
}

/// The volume texture on the GPU.
struct GpuVolume {
    /// Owned here; the descriptor set points at its view.
    _image: Image,
    dims: [u32; 3],
    extent: [f64; 3],
    bricks: Bricks,
}

/// The volume's occupancy grid and the current empty-brick mask.
struct Bricks {
    grid: BrickGrid,
    /// Owned here; binding 6, written by `minmax.comp`.
    _ranges: Buffer,
    /// Binding 7, written by the host.
    mask: Buffer,
    /// What the mask in `mask` was built for.
    key: Option<MaskKey>,
}

/// The headless renderer: pipelines, the volume, the LUT, the output target.
///
/// Field order is drop order: resources first, the command pool after them, the device root
/// last (each wrapper also holds an `Arc` to it).
pub struct Renderer {
    pipelines: Vec<((Pass, OutputFormat), ComputePipeline)>,
    minmax: ComputePipeline,
    set: DescriptorSet,
    /// Owned here; the set and the pipelines were made from it.
    _set_layout: SetLayout,
    volume: Option<GpuVolume>,
    lut: Image,
    lut_baked: Option<Lut>,
    preint: preint::PreintTexture,
    params: Buffer,
    target: Option<Target>,
    /// Owned here; the descriptor set points at it.
    _sampler: Sampler,
    timestamps: TimestampPool,
    commands: CommandPool,
    device: Arc<Device>,
}

/// The binding table every pass declares.
const BINDINGS: [(u32, vk::DescriptorType); 9] = [
    (0, vk::DescriptorType::SAMPLED_IMAGE),
    (1, vk::DescriptorType::SAMPLER),
    (2, vk::DescriptorType::SAMPLED_IMAGE),
    (3, vk::DescriptorType::STORAGE_IMAGE),
    (4, vk::DescriptorType::STORAGE_BUFFER),
    (5, vk::DescriptorType::UNIFORM_BUFFER),
    (6, vk::DescriptorType::STORAGE_BUFFER),
    (7, vk::DescriptorType::STORAGE_BUFFER),
    (8, vk::DescriptorType::SAMPLED_IMAGE),
];

const LUT_FORMAT: vk::Format = vk::Format::R32G32B32A32_SFLOAT;

impl Renderer {
    /// Builds every pipeline and the fixed resources on `device`.
    ///
    /// # Errors
    /// [`Error::MissingFeature`] when the LUT or output formats lack a capability we use,
    /// [`Error::Vulkan`] and [`Error::Allocation`] otherwise.
    pub fn new(device: &Arc<Device>) -> Result<Renderer> {
        device.require_format(
            LUT_FORMAT,
            vk::FormatFeatureFlags::SAMPLED_IMAGE
                | vk::FormatFeatureFlags::SAMPLED_IMAGE_FILTER_LINEAR
                | vk::FormatFeatureFlags::TRANSFER_DST,
            "the transfer-function LUT with linear filtering",
        )?;
        for format in OutputFormat::ALL {
            device.require_format(
                format.vk(),
                vk::FormatFeatureFlags::STORAGE_IMAGE
                    | vk::FormatFeatureFlags::TRANSFER_SRC
                    | vk::FormatFeatureFlags::TRANSFER_DST,
                "the output storage image",
            )?;
        }
        let set_layout = SetLayout::new(device, "pass bindings", &BINDINGS)?;
        let mut pipelines = Vec::new();
        for pass in Pass::ALL {
            for format in OutputFormat::ALL {
                let name = format!("{} ({})", pass.name(), format.name());
                let spirv = shaders::spirv(pass, format);
                pipelines.push((
                    (pass, format),
                    ComputePipeline::new(device, &name, spirv, &set_layout)?,
                ));
            }
        }
        let minmax = ComputePipeline::new(device, "minmax", shaders::MINMAX, &set_layout)?;
        let set = DescriptorSet::new(device, &set_layout)?;
        let sampler = Sampler::linear_clamp(device)?;
        let lut = Image::new(
            device,
            &ImageDesc {
                name: "transfer function LUT",
                kind: ImageKind::D1(crate::transfer::LUT_SIZE as u32),
                format: LUT_FORMAT,
                usage: vk::ImageUsageFlags::SAMPLED | vk::ImageUsageFlags::TRANSFER_DST,
            },
        )?;
        let params = Buffer::new(
            device,
            &BufferDesc {
                name: "params",
                size: std::mem::size_of::<Params>() as u64,
                usage: vk::BufferUsageFlags::UNIFORM_BUFFER,
                location: MemoryLocation::CpuToGpu,
            },
        )?;
        set.write_sampler(1, sampler.raw);
        set.write_image(
            2,
            vk::DescriptorType::SAMPLED_IMAGE,
            lut.view,
            vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
        );
        set.write_buffer(5, vk::DescriptorType::UNIFORM_BUFFER, params.raw);
        let preint = preint::PreintTexture::new(device, &set)?;
        Ok(Renderer {
            pipelines,
            minmax,
            set,
            _set_layout: set_layout,
            volume: None,
            lut,
            lut_baked: None,
            preint,
            params,
            target: None,
            _sampler: sampler,
            timestamps: TimestampPool::new(device, 2)?,
            commands: CommandPool::new(device, "renderer commands")?,
            device: device.clone(),
        })
    }

    /// The device this renderer runs on.
    pub fn device(&self) -> &Arc<Device> {
        &self.device
    }

    /// Uploads `volume` as a 3D texture in its own precision (R8 or R16), replacing any other.
    ///
    /// # Errors
    /// [`Error::MissingFeature`] when a dimension passes `maxImageDimension3D` or the format
    /// cannot be filtered, [`Error::Allocation`] when it does not fit in memory.
    pub fn upload_volume(&mut self, volume: &Volume) -> Result<()> {
        let info = &self.device.info;
        let limit = info.max_image_dimension_3d;
        if volume.dims.iter().any(|&d| d > limit) {
            return Err(Error::MissingFeature {
                device: info.name.clone(),
                feature: format!(
                    "3D images of {}x{}x{} (maxImageDimension3D is {limit}); downsample on load",
                    volume.dims[0], volume.dims[1], volume.dims[2]
                ),
            });
        }
        if volume.gpu_bytes() > info.device_local_bytes {
            return Err(Error::Allocation {
                what: format!("volume texture ({} bytes)", volume.gpu_bytes()),
                reason: format!(
                    "larger than the device's memory ({} bytes); downsample on load",
                    info.device_local_bytes
                ),
            });
        }
        let format = match volume.voxels {
            Voxels::U8(_) => vk::Format::R8_UNORM,
            Voxels::U16(_) => vk::Format::R16_UNORM,
        };
        self.device.require_format(
            format,
            vk::FormatFeatureFlags::SAMPLED_IMAGE
                | vk::FormatFeatureFlags::SAMPLED_IMAGE_FILTER_LINEAR
                | vk::FormatFeatureFlags::TRANSFER_DST,
            "the volume texture with linear filtering",
        )?;
        // The old texture goes first so peak GPU memory is one volume.
        self.volume = None;
        let [nx, ny, nz] = volume.dims;
        let image = Image::new(
            &self.device,
            &ImageDesc {
                name: "volume",
                kind: ImageKind::D3(nx, ny, nz),
                format,
                usage: vk::ImageUsageFlags::SAMPLED | vk::ImageUsageFlags::TRANSFER_DST,
            },
        )?;
        let bytes: &[u8] = match &volume.voxels {
            Voxels::U8(v) => v,
            // Vulkan reads buffer data in host byte order; u16 in memory is what R16 expects.
            Voxels::U16(v) => bytemuck::cast_slice(v),
        };
        upload_image(&self.device, &mut self.commands, &image, bytes)?;
        self.set.write_image(
            0,
            vk::DescriptorType::SAMPLED_IMAGE,
            image.view,
            vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
        );
        let bricks = self.build_bricks(volume.dims)?;
        self.volume = Some(GpuVolume {
            _image: image,
            dims: volume.dims,
            extent: volume.extent(),
            bricks,
        });
        Ok(())
    }

    /// Runs `minmax.comp` over the just-uploaded volume (binding 0) and reads the grid back.
    fn build_bricks(&mut self, dims: [u32; 3]) -> Result<Bricks> {
        let grid_dims = skipping::grid_dims(dims);
        let bricks = grid_dims.iter().map(|&g| u64::from(g)).product::<u64>();
        let storage = |name: &str, size: u64, location| {
            Buffer::new(
                &self.device,
                &BufferDesc {
                    name,
                    size,
                    usage: vk::BufferUsageFlags::STORAGE_BUFFER,
                    location,
                },
            )
        };
        let ranges = storage("brick ranges", 8 * bricks, MemoryLocation::GpuToCpu)?;
        let mut mask = storage("brick mask", 4 * bricks, MemoryLocation::CpuToGpu)?;
        // Nothing is empty until a scene says what is visible.
        mask.write(&vec![0u8; 4 * bricks as usize])?;
        self.set
            .write_buffer(6, vk::DescriptorType::STORAGE_BUFFER, ranges.raw);
        self.set
            .write_buffer(7, vk::DescriptorType::STORAGE_BUFFER, mask.raw);
        let mut params = <Params as bytemuck::Zeroable>::zeroed();
        params.volume_size = [dims[0] as f32, dims[1] as f32, dims[2] as f32, 0.0];
        params.brick_grid = [
            grid_dims[0],
            grid_dims[1],
            grid_dims[2],
            skipping::BRICK_SIDE,
        ];
        self.params.write(bytemuck::bytes_of(&params))?;
        let (pipeline, layout, set) = (self.minmax.raw, self.minmax.layout, self.set.raw);
        self.commands.submit_and_wait(|dev, cmd| {
            // SAFETY: recording; the pipeline and a set with bindings 0, 5 and 6 are live.
            unsafe {
                dev.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, pipeline);
                dev.cmd_bind_descriptor_sets(
                    cmd,
                    vk::PipelineBindPoint::COMPUTE,
                    layout,
                    0,
                    &[set],
                    &[],
                );
                dev.cmd_dispatch(
                    cmd,
                    grid_dims[0].div_ceil(8),
                    grid_dims[1].div_ceil(8),
                    grid_dims[2],
                );
            }
            // The shader's writes must be visible to the host's read after the fence.
            cmd_memory_barrier(
                dev,
                cmd,
                (
                    vk::PipelineStageFlags::COMPUTE_SHADER,
                    vk::AccessFlags::SHADER_WRITE,
                ),
                (vk::PipelineStageFlags::HOST, vk::AccessFlags::HOST_READ),
            );
            Ok(())
        })?;
        let bytes = ranges.mapped().ok_or_else(|| Error::Allocation {
            what: "brick ranges".into(),
            reason: "not host visible".into(),
        })?;
        let ranges_host = bytes
            .chunks_exact(8)
            .map(|c| {
                [
                    f32::from_le_bytes([c[0], c[1], c[2], c[3]]),
                    f32::from_le_bytes([c[4], c[5], c[6], c[7]]),
                ]
            })
            .collect();
        Ok(Bricks {
            grid: BrickGrid {
                dims: grid_dims,
                ranges: ranges_host,
            },
            _ranges: ranges,
            mask,
            key: None,
        })
    }

    /// Rebuilds the empty-brick mask when what decides it changed (TF, window, threshold,
    /// classification, pass).
    fn update_mask(&mut self, scene: &Scene, pass: Pass) -> Result<()> {
        let Some(lut) = self.lut_baked.as_ref() else {
            return Ok(());
        };
        let key = MaskKey::new(scene, pass, lut);
        let Some(bricks) = self.volume.as_mut().map(|v| &mut v.bricks) else {
            return Ok(());
        };
        if bricks.key.as_ref() == Some(&key) {
            return Ok(());
        }
        let mask = bricks.grid.empty_mask(&key);
        bricks.mask.write(bytemuck::cast_slice(&mask))?;
        bricks.key = Some(key);
        Ok(())
    }

    /// Uploads the scene's LUT unless the same one is already there.
    fn update_lut(&mut self, scene: &Scene) -> Result<()> {
        let lut = scene.transfer_function.bake();
        if self.lut_baked.as_ref() == Some(&lut) {
            return Ok(());
        }
        let texels = lut.to_f32();
        upload_image(
            &self.device,
            &mut self.commands,
            &self.lut,
            bytemuck::cast_slice(&texels),
        )?;
        self.lut_baked = Some(lut);
        Ok(())
    }
}

/// Copies `bytes` into `image` through a staging buffer and leaves it shader-readable.
fn upload_image(
    device: &Arc<Device>,
    commands: &mut CommandPool,
    image: &Image,
    bytes: &[u8],
) -> Result<()> {
    let mut staging = Buffer::new(
        device,
        &BufferDesc {
            name: "upload staging",
            size: bytes.len() as u64,
            usage: vk::BufferUsageFlags::TRANSFER_SRC,
            location: MemoryLocation::CpuToGpu,
        },
    )?;
    staging.write(bytes)?;
    let (raw_image, extent, staging_raw) = (image.raw, image.extent(), staging.raw);
    commands.submit_and_wait(|dev, cmd| {
        // Nothing before: the whole image is overwritten, its old contents discarded.
        cmd_image_barrier(
            dev,
            cmd,
            raw_image,
            (
                vk::ImageLayout::UNDEFINED,
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
            ),
            (
                vk::PipelineStageFlags::TOP_OF_PIPE,
                vk::AccessFlags::empty(),
            ),
            (
                vk::PipelineStageFlags::TRANSFER,
                vk::AccessFlags::TRANSFER_WRITE,
            ),
        );
        let region = vk::BufferImageCopy::default()
            .image_subresource(vk::ImageSubresourceLayers {
                aspect_mask: vk::ImageAspectFlags::COLOR,
                mip_level: 0,
                base_array_layer: 0,
                layer_count: 1,
            })
            .image_extent(extent);
        // SAFETY: recording; the buffer holds exactly the image's texels, tightly packed.
        unsafe {
            dev.cmd_copy_buffer_to_image(
                cmd,
                staging_raw,
                raw_image,
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                &[region],
            )
        };
        // The copy must finish before any compute pass samples the image.
        cmd_image_barrier(
            dev,
            cmd,
            raw_image,
            (
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
            ),
            (
                vk::PipelineStageFlags::TRANSFER,
                vk::AccessFlags::TRANSFER_WRITE,
            ),
            (
                vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::AccessFlags::SHADER_READ,
            ),
        );
        Ok(())
    })
    // The staging buffer drops here, after the wait.
}

/// GPU timings of repeated dispatches of one pass.
#[derive(Clone, Debug)]
pub struct Timing {
    /// Milliseconds per dispatch, in the order they ran (warm-up excluded).
    pub ms: Vec<f64>,
    /// Samples one dispatch takes, over all pixels.
    pub samples: u64,
}

impl Timing {
    /// The median of `ms`.
    pub fn median_ms(&self) -> f64 {
        percentile(&self.ms, 0.5)
    }

    /// The 10th percentile of `ms` (the spread's low end).
    pub fn p10_ms(&self) -> f64 {
        percentile(&self.ms, 0.1)
    }

    /// The 90th percentile of `ms` (the spread's high end).
    pub fn p90_ms(&self) -> f64 {
        percentile(&self.ms, 0.9)
    }

    /// Samples per second at the median time.
    pub fn samples_per_second(&self) -> f64 {
        self.samples as f64 / (self.median_ms() / 1e3)
    }
}

/// The `q` quantile (0..=1) of `values` by linear interpolation; NaN when empty.
pub fn percentile(values: &[f64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let x = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (i, w) = (x.floor() as usize, x - x.floor());
    let j = (i + 1).min(v.len() - 1);
    v[i] + w * (v[j] - v[i])
}

impl Renderer {
    /// Renders `scene` with the pass its mode selects.
    ///
    /// # Errors
    /// [`Error::Scene`] for modes without a GPU pass or without an uploaded volume; Vulkan and
    /// allocation errors.
    pub fn render(&mut self, scene: &Scene, format: OutputFormat) -> Result<Rendered> {
        let pass = Pass::for_scene(scene)?;
        self.render_pass(scene, pass, format)
    }

    /// Renders `scene` with `pass` and reads the image and sample counts back.
    ///
    /// # Errors
    /// As [`Renderer::render`].
    pub fn render_pass(
        &mut self,
        scene: &Scene,
        pass: Pass,
        format: OutputFormat,
    ) -> Result<Rendered> {
        self.prepare(scene, pass, format, 0)?;
        let gpu_ms = self.run(pass, format, Finish::ReadBack)?;
        let target = self.target.as_ref().ok_or_else(no_target)?;
        let samples = target.counts()?.iter().map(|&c| u64::from(c)).sum();
        Ok(Rendered {
            frame: target.frame()?,
            samples,
            gpu_ms,
        })
    }

    /// The isosurface pass's hits instead of its colours, for tests: each pixel is
    /// `(t_hit, d_hit, 0, 1)` (world distance and density at the refined hit), or the background
    /// with alpha 0 where the ray hits nothing. RGBA32F, so `t` is not clamped.
    ///
    /// # Errors
    /// As [`Renderer::render`].
    pub fn render_iso_hits(&mut self, scene: &Scene) -> Result<Frame> {
        let format = OutputFormat::Rgba32f;
        self.prepare(scene, Pass::Iso, format, params::FLAG_ISO_DEPTH)?;
        self.run(Pass::Iso, format, Finish::ReadBack)?;
        self.target.as_ref().ok_or_else(no_target)?.frame()
    }

    /// Runs `pass` `warmup + repeats` times and returns the GPU time of the last `repeats`.
    ///
    /// # Errors
    /// As [`Renderer::render`].
    pub fn time_pass(
        &mut self,
        scene: &Scene,
        pass: Pass,
        warmup: usize,
        repeats: usize,
    ) -> Result<Timing> {
        let format = OutputFormat::Rgba8;
        self.prepare(scene, pass, format, 0)?;
        for _ in 0..warmup {
            self.run(pass, format, Finish::Nothing)?;
        }
        let mut ms = Vec::with_capacity(repeats);
        for i in 0..repeats {
            let finish = if i + 1 == repeats {
                Finish::ReadBack
            } else {
                Finish::Nothing
            };
            ms.push(self.run(pass, format, finish)?);
        }
        let target = self.target.as_ref().ok_or_else(no_target)?;
        let samples = target.counts()?.iter().map(|&c| u64::from(c)).sum();
        Ok(Timing { ms, samples })
    }

    /// Uploads the LUT, the empty-brick mask and the parameters (with `extra_flags` set) for
    /// `pass`, and makes sure a target of the right size exists.
    fn prepare(
        &mut self,
        scene: &Scene,
        pass: Pass,
        format: OutputFormat,
        extra_flags: u32,
    ) -> Result<()> {
        let volume = self
            .volume
            .as_ref()
            .ok_or_else(|| Error::scene("volume", "no volume was uploaded to the renderer"))?;
        let mut params = Params::new(scene, volume.dims, volume.extent);
        params.flags |= extra_flags;
        if scene.render.empty_space_skipping && pass.skips() {
            params.flags |= params::FLAG_SKIP;
        }
        self.params.write(bytemuck::bytes_of(&params))?;
        self.update_lut(scene)?;
        self.update_mask(scene, pass)?;
        if pass == Pass::DvrPreint {
            self.update_preint(scene)?;
        }
        let (w, h) = (scene.camera.width, scene.camera.height);
        let fits = self
            .target
            .as_ref()
            .is_some_and(|t| (t.width, t.height, t.format) == (w, h, format));
        if !fits {
            // The old target goes first: no frame is in flight (every run is waited on).
            self.target = None;
            let target = Target::new(&self.device, w, h, format)?;
            self.set.write_image(
                3,
                vk::DescriptorType::STORAGE_IMAGE,
                target.image.view,
                vk::ImageLayout::GENERAL,
            );
            self.set
                .write_buffer(4, vk::DescriptorType::STORAGE_BUFFER, target.counts.raw);
            self.target = Some(target);
        }
        Ok(())
    }

    /// Records and runs one frame of `pass`: poison the output, dispatch between two
    /// timestamps, then what `finish` asks. Returns the GPU milliseconds.
    fn run(&mut self, pass: Pass, format: OutputFormat, finish: Finish) -> Result<f64> {
        let target = self.target.as_ref().ok_or_else(no_target)?;
        let pipeline = self
            .pipelines
            .iter()
            .find(|(key, _)| *key == (pass, format))
            .map(|(_, p)| p)
            .ok_or_else(|| Error::scene("render.mode", format!("no pipeline for {pass:?}")))?;
        let (pipeline, layout, set) = (pipeline.raw, pipeline.layout, self.set.raw);
        let timestamps = &self.timestamps;
        let groups = (target.width.div_ceil(8), target.height.div_ceil(8));
        self.commands.submit_and_wait(|dev, cmd| {
            timestamps.cmd_reset(dev, cmd);
            cmd_poison(dev, cmd, target);
            // SAFETY: recording; pipeline, layout and set are live and the set is complete.
            unsafe {
                dev.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, pipeline);
                dev.cmd_bind_descriptor_sets(
                    cmd,
                    vk::PipelineBindPoint::COMPUTE,
                    layout,
                    0,
                    &[set],
                    &[],
                );
            }
            // BOTTOM_OF_PIPE: written once everything before (the poisoning) has finished.
            timestamps.cmd_write(dev, cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, 0);
            // SAFETY: recording with a compute pipeline bound.
            unsafe { dev.cmd_dispatch(cmd, groups.0, groups.1, 1) };
            timestamps.cmd_write(dev, cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, 1);
            match finish {
                Finish::Nothing => {}
                Finish::ReadBack => cmd_read_back(dev, cmd, target),
                Finish::ForTransfer => interactive::cmd_ready_for_transfer(dev, cmd, target),
            }
            Ok(())
        })?;
        Ok(self.timestamps.read_intervals_ms(2)?[0])
    }
}

/// What a run does after the dispatch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Finish {
    /// Nothing: the image stays in GENERAL (timing runs).
    Nothing,
    /// Copy the image and counts to their host buffers.
    ReadBack,
    /// Leave the image in TRANSFER_SRC_OPTIMAL for a later blit or copy, in another submission.
    ForTransfer,
}

fn no_target() -> Error {
    Error::scene("camera", "no output target (render was not prepared)")
}

/// A global memory dependency between two stages.
fn cmd_memory_barrier(
    dev: &ash::Device,
    cmd: vk::CommandBuffer,
    (src_stage, src_access): (vk::PipelineStageFlags, vk::AccessFlags),
    (dst_stage, dst_access): (vk::PipelineStageFlags, vk::AccessFlags),
) {
    let barrier = vk::MemoryBarrier::default()
        .src_access_mask(src_access)
        .dst_access_mask(dst_access);
    // SAFETY: recording.
    unsafe {
        dev.cmd_pipeline_barrier(
            cmd,
            src_stage,
            dst_stage,
            vk::DependencyFlags::empty(),
            &[barrier],
            &[],
            &[],
        )
    };
}

/// Fills the output with a value no pass writes (NaN, or magenta with alpha 0.5 in RGBA8) and
/// the counts with u32::MAX, so a pass that writes nothing fails every comparison.
fn cmd_poison(dev: &ash::Device, cmd: vk::CommandBuffer, target: &Target) {
    // The previous frame's contents are discarded; its reads finished before the fence.
    cmd_image_barrier(
        dev,
        cmd,
        target.image.raw,
        (
            vk::ImageLayout::UNDEFINED,
            vk::ImageLayout::TRANSFER_DST_OPTIMAL,
        ),
        (
            vk::PipelineStageFlags::TOP_OF_PIPE,
            vk::AccessFlags::empty(),
        ),
        (
            vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::TRANSFER_WRITE,
        ),
    );
    let poison = match target.format {
        OutputFormat::Rgba8 => [1.0, 0.0, 1.0, 0.5],
        OutputFormat::Rgba32f => [f32::NAN; 4],
    };
    let clear = vk::ClearColorValue { float32: poison };
    // SAFETY: recording; the image is in TRANSFER_DST_OPTIMAL and the buffer is live.
    unsafe {
        dev.cmd_clear_color_image(
            cmd,
            target.image.raw,
            vk::ImageLayout::TRANSFER_DST_OPTIMAL,
            &clear,
            &[crate::vk::color_range()],
        );
        dev.cmd_fill_buffer(cmd, target.counts.raw, 0, vk::WHOLE_SIZE, u32::MAX);
    }
    // The poison must land before the pass writes the image (WAW) and the counts.
    cmd_image_barrier(
        dev,
        cmd,
        target.image.raw,
        (
            vk::ImageLayout::TRANSFER_DST_OPTIMAL,
            vk::ImageLayout::GENERAL,
        ),
        (
            vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::TRANSFER_WRITE,
        ),
        (
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::AccessFlags::SHADER_WRITE,
        ),
    );
    cmd_memory_barrier(
        dev,
        cmd,
        (
            vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::TRANSFER_WRITE,
        ),
        (
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::AccessFlags::SHADER_WRITE,
        ),
    );
}

/// Copies the output image and counts to their host-visible buffers.
fn cmd_read_back(dev: &ash::Device, cmd: vk::CommandBuffer, target: &Target) {
    // The pass's writes must finish before the copies read them.
    cmd_image_barrier(
        dev,
        cmd,
        target.image.raw,
        (
            vk::ImageLayout::GENERAL,
            vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
        ),
        (
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::AccessFlags::SHADER_WRITE,
        ),
        (
            vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::TRANSFER_READ,
        ),
    );
    cmd_memory_barrier(
        dev,
        cmd,
        (
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::AccessFlags::SHADER_WRITE,
        ),
        (
            vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::TRANSFER_READ,
        ),
    );
    let region = vk::BufferImageCopy::default()
        .image_subresource(vk::ImageSubresourceLayers {
            aspect_mask: vk::ImageAspectFlags::COLOR,
            mip_level: 0,
            base_array_layer: 0,
            layer_count: 1,
        })
        .image_extent(target.image.extent());
    let whole = vk::BufferCopy::default().size(target.counts.size);
    // SAFETY: recording; sizes match the image and counts exactly.
    unsafe {
        dev.cmd_copy_image_to_buffer(
            cmd,
            target.image.raw,
            vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
            target.image_readback.raw,
            &[region],
        );
        dev.cmd_copy_buffer(cmd, target.counts.raw, target.counts_readback.raw, &[whole]);
    }
    // The copies must finish before the host maps and reads the buffers.
    cmd_memory_barrier(
        dev,
        cmd,
        (
            vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::TRANSFER_WRITE,
        ),
        (vk::PipelineStageFlags::HOST, vk::AccessFlags::HOST_READ),
    );
}
