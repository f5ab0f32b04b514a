//! The passes and the headless renderer. Knows nothing about windows, and calls no Vulkan
//! function itself: it records through [`crate::vk::Cmd`]. It names Vulkan's enums, flags and
//! plain structs (formats, layouts, usage, descriptor types) through [`crate::vk::raw`];
//! the handles it passes (`image.raw`, `image.view`, `buffer.raw`) belong to `vk/`'s wrappers,
//! which create and destroy them, and go back into `vk/`'s calls. No `unsafe` here.
//!
//! A frame is two steps: `prepare` uploads what the pass reads (parameters, LUT, masks, the
//! pre-integration table) and sizes the target, then [`Renderer::cmd_render`] records the
//! pass, with the barriers it needs, into a command buffer the caller owns. The headless
//! renderer records one frame into its own buffer and submits it once (`render`, `time_pass`,
//! `render_iso_hits`); the viewer records it at the head of its frame, before the blit and the
//! overlay ([`Renderer::prepare_for_target`], [`Renderer::cmd_render_to_target`]). The brick and
//! gradient builders and the uploads are recording functions too, each submitted and waited on
//! where the data is first needed.
//!
//! Every pass shares one binding table (bindings 0 to 7 and 11 to 13 declared in `glsl/common.glsl`, 8
//! to 10 by the shaders that use them; `binding_table.rs` holds this table and `BINDINGS` to what
//! the shaders declare):
//!
//! | binding | resource |
//! | --- | --- |
//! | 0 | the volume, R8_UNORM or R16_UNORM 3D texture ([`VolumeLayout::Texture3D`]) |
//! | 1 | linear clamp-to-edge sampler |
//! | 2 | transfer-function LUT, 256 x RGBA32F 1D texture |
//! | 3 | output storage image, RGBA8 or RGBA32F |
//! | 4 | samples taken per pixel (u32 storage buffer) |
//! | 5 | [`params::Params`] uniform buffer |
//! | 6 | per brick (min, max, neighbour slope, -) of the voxel values, written by `minmax.comp` |
//! | 7 | per brick (variation, slope) or [`skipping::EMPTY`], and its largest value: RGBA32F 3D texture over the brick grid, written by the host ([`skipping`]) |
//! | 8 | pre-integration table, RGBA32F 2D texture ([`preint`]) |
//! | 9 | precomputed gradients, RGBA16F 3D texture (shaded DVR, `-shade_volume`) |
//! | 10 | the same image as a storage image, written by `gradients.comp` |
//! | 11 | the volume as slice pairs, RG8 or RG16 2D array ([`VolumeLayout::SlicePairs`]), or the brick pool as them ([`VolumeLayout::PagedPairs`]) |
//! | 12 | the blue-noise tile, R32_SFLOAT 64 x 64 2D texture ([`crate::scene::jitter`]) |
//! | 13 | the volume as corner texels, RGBA16UI or RGBA32UI 3D texture ([`VolumeLayout::Corners`]) |
//! | 14 | paging parameters (uniform buffer, `-paged` modules; `paged.rs`) |
//! | 15 | page tables: per brick of every level, missing / empty / its slot (storage buffer) |
//! | 16 | per ray, the bricks it asked for this pass (storage buffer, read by the host) |
//! | 17 | per pool slot, the last pass that read it (storage buffer, the host's LRU) |
//! | 18 | per ray, its state between passes (storage buffer) |
//!
//! A volume is uploaded in one layout; the bindings of the others name placeholders, and every
//! pass is built for each (`-pairs` modules read binding 11, `-corners` binding 13). A paged
//! volume (`-paged` modules of DVR, MIP and iso) puts its brick pool at binding 0 (in slice
//! pairs, `-paged_pairs`, at 11) and its tables at 14 to 18.
//!
//! Choosing a mode picks a pipeline, never a branch inside one shader; so does choosing a feature
//! inside DVR ([`Variant`]), and so do the scene's `FLAG_*` bits (a specialization constant,
//! one pipeline per flag set): on a SIMD CPU driver both sides of a branch run.

#[cfg(test)]
mod binding_table;
mod dispatch;
mod integral;
mod interactive;
mod paged;
mod paged_frame;
mod paged_load;
mod paged_stream;
pub mod params;
pub mod pool;
mod preint;
pub mod shaders;
mod target;
mod timing;
mod upload;

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::frame::Frame;
pub use crate::policy::pass::Pass;
/// The pure policies the reference also follows, at their old paths.
pub use crate::policy::{skipping, stride};
use crate::scene::Scene;
use crate::scene::jitter::{self, FrameOffset};
use crate::transfer::Lut;
use crate::vk::{
    Buffer, BufferDesc, CommandPool, ComputePipeline, DescriptorSet, Device, Image, ImageDesc,
    ImageKind, MemoryLocation, Sampler, SetLayout, TimestampPool, raw as vk,
};
pub use dispatch::{Finish, Prepared, same_but_camera};
pub use paged::{
    MIN_FREE_SLOTS, PAGED_BYTES_PER_PIXEL, PagedStats, PoolBudget, pool_layout, pool_max_dim,
    pool_slot_bytes, pool_slots,
};
pub use paged_frame::{PagedMode, PagedRendered, paged_form};
pub use paged_stream::{StreamFrame, StreamOptions, StreamStats, Streamer};
use params::Params;
use target::Target;
pub use timing::{Timing, percentile};
pub use upload::CORNERS_MAX_BYTES;
use upload::GpuVolume;

/// How a pass's opacity is taken per sample: the specializations of the DVR loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Opacity {
    /// The TF's alpha as is (no correction, or a correction exponent of exactly 1).
    Lattice,
    /// `1 - (1 - alpha)^(step / reference_step)` (SPEC §4).
    Corrected,
    /// Corrected for each sample's own step length (SPEC §3b).
    Adaptive,
}

/// How the volume's voxels sit on the device. Each holds the data in its own precision; every
/// pass is built for each (`build.rs`'s `LAYOUTS`), and a sample is SPEC 2's trilinear value in
/// each.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum VolumeLayout {
    /// One 3D texture (R8 or R16), read by the sampler's trilinear filter: one voxel's bytes
    /// per voxel. The layout for GPUs, whose texture units filter 3D textures in hardware.
    Texture3D,
    /// An RG 2D array (RG8 or RG16) whose layer z holds slice z beside slice z + 1: a sample is
    /// one bilinear read and a lerp along z. Twice the memory, half the texel fetches: on
    /// lavapipe, which filters in code, the sampling ceiling rises from 98 to 165 M samples/s
    /// on VisMale (`docs/perf.md` §7). The layout for CPU devices, of volumes past
    /// [`CORNERS_MAX_BYTES`] as corner texels.
    SlicePairs,
    /// An RGBA16UI (8-bit data) or RGBA32UI (16-bit) 3D texture whose texel holds the eight
    /// voxels of the cell from its voxel: a sample is one fetch and seven f32 lerps, with exact
    /// weights where lavapipe's filter has 8 fractional bits. Eight times the memory: on
    /// lavapipe faster than slice pairs while the texture stays in the CPU's cache (Bucky MIP
    /// 19% fewer instructions, 23% less time), slower past it (`docs/perf.md` §10). The layout
    /// for CPU devices, of volumes up to [`CORNERS_MAX_BYTES`] of corner texels.
    Corners,
    /// Bricks of a level pyramid in a pool (a plain 3D texture of R8 or R16 slots with aprons)
    /// behind page tables (SPEC §8, `glsl/paging.glsl`): for volumes larger than the device, or
    /// on request. Never chosen for a whole volume: [`Renderer::upload_paged`] makes it. The
    /// pool of GPUs (their texture units filter 3D textures).
    Paged,
    /// The brick pool as slice pairs (an RG8 or RG16 2D array of slots, each layer a slot's
    /// slice beside its next, as [`VolumeLayout::SlicePairs`]): the pool of CPU devices, where
    /// it halves the texel fetches of every read for twice the bytes a slot (`docs/perf.md`
    /// §13, sixth round). [`Renderer::upload_paged`] makes it.
    PagedPairs,
}

impl VolumeLayout {
    /// The layout `VKVOL_VOLUME_LAYOUT` (`3d`, `pairs` or `corners`) fixes, or `None` (unset):
    /// the device chooses per volume (a 3D texture on a GPU; corner texels or slice pairs by
    /// size on a CPU device).
    ///
    /// # Errors
    /// [`Error::Environment`] when the variable holds anything else.
    pub fn from_env() -> Result<Option<VolumeLayout>> {
        match std::env::var("VKVOL_VOLUME_LAYOUT").ok().as_deref() {
            None | Some("") => Ok(None),
            Some("3d") => Ok(Some(VolumeLayout::Texture3D)),
            Some("pairs") => Ok(Some(VolumeLayout::SlicePairs)),
            Some("corners") => Ok(Some(VolumeLayout::Corners)),
            Some(other) => Err(Error::Environment {
                variable: "VKVOL_VOLUME_LAYOUT".into(),
                reason: format!("is `{other}`; it must be `3d`, `pairs` or `corners` (or unset)"),
            }),
        }
    }

    /// The module-name suffix `build.rs` gives this layout.
    pub fn suffix(self) -> &'static str {
        match self {
            VolumeLayout::Texture3D => "",
            VolumeLayout::SlicePairs => "-pairs",
            VolumeLayout::Corners => "-corners",
            VolumeLayout::Paged => "-paged",
            VolumeLayout::PagedPairs => "-paged_pairs",
        }
    }

    /// Bytes on the device per voxel byte.
    pub fn bytes_per_voxel_byte(self) -> u64 {
        match self {
            VolumeLayout::Texture3D => 1,
            VolumeLayout::SlicePairs => 2,
            VolumeLayout::Corners => 8,
            VolumeLayout::Paged => 1,
            VolumeLayout::PagedPairs => 2,
        }
    }

    /// How the voxels sit, in words (a pool as its slots do).
    pub fn describe(self) -> &'static str {
        match self {
            VolumeLayout::Texture3D | VolumeLayout::Paged => "a 3D texture",
            VolumeLayout::SlicePairs | VolumeLayout::PagedPairs => "slice pairs",
            VolumeLayout::Corners => "corner texels",
        }
    }
}

/// A pass's compile-time specialization: the features a scene uses, each compiled in only
/// when used (`build.rs` builds every combination for DVR; the other passes have one), and the
/// volume's layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Variant {
    /// DVR: how opacity is taken.
    pub opacity: Opacity,
    /// DVR: shading on (SPEC §4b), with gradients from this path.
    pub shade: Option<ShadePath>,
    /// How the volume the pass reads is laid out.
    pub layout: VolumeLayout,
}

/// Where shaded DVR takes its gradients from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ShadePath {
    /// Six central-difference reads on the fly: the sampler's, or eight fetched texels each
    /// with f32 weights, by `iso.gradient_filter` (`FLAG_EXACT_GRADIENT`, fixed per pipeline).
    OnTheFly,
    /// One filtered read of the precomputed gradient volume.
    Volume,
}

impl Variant {
    /// The specialization `pass` needs for `scene` over a volume laid out as `layout`.
    pub fn for_scene(scene: &Scene, pass: Pass, layout: VolumeLayout) -> Variant {
        if pass != Pass::Dvr {
            return Variant {
                opacity: Opacity::Lattice,
                shade: None,
                layout,
            };
        }
        let r = &scene.render;
        let opacity = if r.adaptive_error > 0.0 {
            Opacity::Adaptive
        } else if r.step / r.absorption_reference_step() != 1.0 {
            Opacity::Corrected
        } else {
            // No correction, or step == reference_step: alpha' = alpha exactly.
            Opacity::Lattice
        };
        Variant {
            opacity,
            layout,
            shade: r.shading.as_ref().map(|sh| match sh.gradients {
                crate::scene::GradientSource::Precomputed => ShadePath::Volume,
                crate::scene::GradientSource::OnTheFly => ShadePath::OnTheFly,
            }),
        }
    }

    /// The module-name suffix `build.rs` gives this specialization.
    pub fn suffix(self) -> String {
        let opacity = match self.opacity {
            Opacity::Lattice => "",
            Opacity::Corrected => "-oc",
            Opacity::Adaptive => "-adaptive",
        };
        let shade = match self.shade {
            None => "",
            Some(ShadePath::OnTheFly) => "-shade",
            Some(ShadePath::Volume) => "-shade_volume",
        };
        format!("{opacity}{shade}{}", self.layout.suffix())
    }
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
    /// The flags the pass ran with (`params::FLAG_*`): which specializations drew it.
    pub flags: u32,
}

/// The headless renderer: pipelines, the volume, the LUT, the output target.
///
/// Field order is drop order: resources first, the command pool after them, the device root
/// last (each wrapper also holds an `Arc` to it).
pub struct Renderer {
    /// Built on first use, by module name and flags (lavapipe compiles each in tens of
    /// milliseconds when its shader cache has it, under a second when not).
    /// Includes the builders of the occupancy grid (`minmax.comp`) and of the precomputed
    /// gradient volume (`gradients.comp`).
    pipelines: Vec<((String, u32, bool), ComputePipeline)>,
    /// The layout volumes are uploaded in where they fit it (`VKVOL_VOLUME_LAYOUT`,
    /// [`Renderer::set_volume_layout`]); `None`: the device chooses per volume.
    layout: Option<VolumeLayout>,
    /// Where adaptive steps run.
    adaptive_policy: skipping::AdaptivePolicy,
    /// Where DVR votes ([`Renderer::set_vote_policy`]).
    vote_policy: skipping::VotePolicy,
    /// What the bindings of the layouts not in use point at (0 and 13: 1x1x1 3D textures, 11:
    /// a one-layer 2D array), for the same reason as `gradient_placeholder`.
    volume_placeholders: [Image; 3],
    /// What bindings 9 and 10 point at while no gradient volume exists (a descriptor must not
    /// name a destroyed view, even one no bound pipeline reads: lavapipe reads every binding of
    /// a set it binds). `None` where RGBA16F cannot be a storage image.
    gradient_placeholder: Option<Image>,
    set: DescriptorSet,
    /// Owned here; the set and the pipelines were made from it.
    _set_layout: SetLayout,
    volume: Option<GpuVolume>,
    /// A paged volume, where one is uploaded instead of `volume` ([`Renderer::upload_paged`]).
    paged: Option<paged::PagedVolume>,
    /// What bindings 14 to 18 name without a paged volume.
    paging_placeholders: paged::PagingPlaceholders,
    lut: Image,
    lut_baked: Option<Lut>,
    /// Binding 12: the blue-noise tile, uploaded once.
    blue_noise: Image,
    /// Where the next frames read their noise ([`Renderer::set_frame_offset`]).
    frame_offset: FrameOffset,
    preint: preint::PreintTexture,
    params: Buffer,
    target: Option<Target>,
    /// Where adaptive steps' probes draw ([`Renderer::adaptive_stride`]).
    probe_target: Option<Target>,
    /// Set while a paged probe draws: the height of the frame it probes, whose pixels pick
    /// `"auto"`'s levels (SPEC §8) in place of the probe's own, so that a probe at a fraction
    /// of the frame's size reads the levels the frame reads.
    probe_lod_height: Option<u32>,
    /// The last DVR scene users' adaptive steps were decided for, and the decision
    /// (`None`: the per-brick scheme; else the stride, 1 for the lattice).
    stride_choice: Option<(Scene, Option<f64>)>,
    /// The last scene `render.integral_error` chose a step for, and the choice
    /// ([`Renderer::integral_choice`]).
    integral_choice: Option<(Scene, crate::policy::integral::Choice)>,
    /// Host bytes one load of the paged exact render may hold: the bricks read and their
    /// staging copy ([`Renderer::set_paged_host_bytes`]; `u64::MAX`: no bound).
    paged_host_bytes: u64,
    /// Set while the viewer prepares a frame of a moving view ([`Renderer::prepare_for_target`]
    /// without counts): `stride_choice` then holds for any camera on its scene.
    view_moving: bool,
    /// Owned here; the descriptor set points at it.
    _sampler: Sampler,
    timestamps: TimestampPool,
    commands: CommandPool,
    device: Arc<Device>,
}

/// The binding table every pass declares.
const BINDINGS: [(u32, vk::DescriptorType); 19] = [
    (0, vk::DescriptorType::SAMPLED_IMAGE),
    (1, vk::DescriptorType::SAMPLER),
    (2, vk::DescriptorType::SAMPLED_IMAGE),
    (3, vk::DescriptorType::STORAGE_IMAGE),
    (4, vk::DescriptorType::STORAGE_BUFFER),
    (5, vk::DescriptorType::UNIFORM_BUFFER),
    (6, vk::DescriptorType::STORAGE_BUFFER),
    (7, vk::DescriptorType::SAMPLED_IMAGE),
    (8, vk::DescriptorType::SAMPLED_IMAGE),
    (9, vk::DescriptorType::SAMPLED_IMAGE),
    (10, vk::DescriptorType::STORAGE_IMAGE),
    (11, vk::DescriptorType::SAMPLED_IMAGE),
    (12, vk::DescriptorType::SAMPLED_IMAGE),
    (13, vk::DescriptorType::SAMPLED_IMAGE),
    (14, vk::DescriptorType::UNIFORM_BUFFER),
    (15, vk::DescriptorType::STORAGE_BUFFER),
    (16, vk::DescriptorType::STORAGE_BUFFER),
    (17, vk::DescriptorType::STORAGE_BUFFER),
    (18, vk::DescriptorType::STORAGE_BUFFER),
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
        device.require_format(
            vk::Format::R32_SFLOAT,
            vk::FormatFeatureFlags::SAMPLED_IMAGE | vk::FormatFeatureFlags::TRANSFER_DST,
            "the blue-noise tile",
        )?;
        let set_layout = SetLayout::new(device, "pass bindings", &BINDINGS)?;
        let pipelines = Vec::new();
        let layout = VolumeLayout::from_env()?;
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
        let blue_noise = Image::new(
            device,
            &ImageDesc {
                name: "blue-noise tile",
                kind: ImageKind::D2(jitter::TILE, jitter::TILE),
                format: vk::Format::R32_SFLOAT,
                usage: vk::ImageUsageFlags::SAMPLED | vk::ImageUsageFlags::TRANSFER_DST,
            },
        )?;
        set.write_image(
            12,
            vk::DescriptorType::SAMPLED_IMAGE,
            blue_noise.view,
            vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
        );
        let preint = preint::PreintTexture::new(device, &set)?;
        let gradient_placeholder = upload::gradient_placeholder(device)?;
        let paging_placeholders = paged::PagingPlaceholders::new(device)?;
        paging_placeholders.bind(&set);
        let renderer = Renderer {
            pipelines,
            layout,
            adaptive_policy: skipping::AdaptivePolicy::WherePays,
            vote_policy: skipping::VotePolicy::WherePays,
            volume_placeholders: upload::volume_placeholders(device)?,
            gradient_placeholder,
            set,
            _set_layout: set_layout,
            volume: None,
            paged: None,
            paging_placeholders,
            lut,
            lut_baked: None,
            blue_noise,
            frame_offset: FrameOffset::NONE,
            preint,
            params,
            target: None,
            probe_target: None,
            probe_lod_height: None,
            stride_choice: None,
            integral_choice: None,
            paged_host_bytes: u64::MAX,
            view_moving: false,
            _sampler: sampler,
            timestamps: TimestampPool::new(device, 2)?,
            commands: CommandPool::new(device, "renderer commands")?,
            device: device.clone(),
        };
        renderer.point_gradients_at_placeholder();
        let mut renderer = renderer;
        upload::upload_image(
            &renderer.device,
            &mut renderer.commands,
            &renderer.blue_noise,
            bytemuck::cast_slice(jitter::blue_noise()),
        )?;
        Ok(renderer)
    }

    /// Makes the next frames read their jitter noise as accumulated frame `offset` does
    /// (progressive refinement; [`FrameOffset::NONE`], the default, is the scene's image).
    pub fn set_frame_offset(&mut self, offset: FrameOffset) {
        self.frame_offset = offset;
    }

    /// Runs `f` with the frames reading their noise at `offset`
    /// ([`Renderer::set_frame_offset`]), then back at [`FrameOffset::NONE`].
    pub fn at_frame_offset<T>(
        &mut self,
        offset: FrameOffset,
        f: impl FnOnce(&mut Renderer) -> T,
    ) -> T {
        self.frame_offset = offset;
        let out = f(self);
        self.frame_offset = FrameOffset::NONE;
        out
    }

    /// The device this renderer runs on.
    pub fn device(&self) -> &Arc<Device> {
        &self.device
    }

    /// The index of the pipeline of `pass` specialized as `variant` writing `format`, for the
    /// parameters' `flags`, built on first use.
    ///
    /// # Errors
    /// As [`shaders::spirv`], and Vulkan errors from pipeline creation.
    fn pipeline_index(
        &mut self,
        pass: Pass,
        variant: Variant,
        format: OutputFormat,
        flags: u32,
    ) -> Result<usize> {
        let name = shaders::module_name(pass, variant, format);
        self.pipeline_named(name, flags)
    }

    /// The index of the pipeline of the module `name` (one of `build.rs`'s) with its flags
    /// constant set to `flags`, built on first use. The flags are known when the pipeline is
    /// built, so the code of every feature they leave off is compiled out (see `scene_flags` in
    /// `glsl/common.glsl`); a scene's flags change only with its features, so a session builds
    /// a few pipelines per pass.
    ///
    /// # Errors
    /// As [`shaders::spirv`], and Vulkan errors from pipeline creation.
    fn pipeline_named(&mut self, name: String, flags: u32) -> Result<usize> {
        let votes = self.vote_policy != skipping::VotePolicy::Off && self.device.info.subgroup_vote;
        let key = (name, flags, votes);
        Ok(match self.pipelines.iter().position(|(k, _)| *k == key) {
            Some(i) => i,
            None => {
                let spirv = shaders::spirv_named(&key.0)?;
                let spirv = if key.2 {
                    std::borrow::Cow::Borrowed(spirv)
                } else {
                    std::borrow::Cow::Owned(shaders::without_votes(spirv))
                };
                let pipeline =
                    ComputePipeline::new(&self.device, &key.0, &spirv, &self._set_layout, flags)?;
                self.pipelines.push((key, pipeline));
                self.pipelines.len() - 1
            }
        })
    }

    /// Where the DVR passes vote across a subgroup to read on together through the samples that
    /// add nothing (`glsl/march.glsl`), from the next frame on; the image is the same under
    /// each policy. Users get [`skipping::VotePolicy::WherePays`].
    pub fn set_vote_policy(&mut self, policy: skipping::VotePolicy) {
        self.vote_policy = policy;
    }

    /// Where adaptive steps run from the next frame on (users get
    /// [`skipping::AdaptivePolicy::WherePays`]; `Always` measures and tests the scheme).
    pub fn set_adaptive_policy(&mut self, policy: skipping::AdaptivePolicy) {
        self.adaptive_policy = policy;
    }

    /// The layout volumes are uploaded in where they fit it; `None`: the device's choice per
    /// volume.
    pub fn volume_layout(&self) -> Option<VolumeLayout> {
        self.layout
    }

    /// Uploads later volumes in `layout` where they fit it, or (`None`) as the device chooses
    /// per volume (the one already uploaded stays as it is until the next upload). For
    /// measuring and testing the layouts on one device.
    pub fn set_volume_layout(&mut self, layout: Option<VolumeLayout>) {
        self.layout = layout;
    }

    /// The layout the uploaded volume took, if any.
    pub fn uploaded_layout(&self) -> Option<VolumeLayout> {
        self.volume.as_ref().map(|v| v.layout)
    }
}
