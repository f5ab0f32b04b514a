//! Uploads: the volume (a 3D texture or slice pairs, [`VolumeLayout`]) and its occupancy grid,
//! the transfer-function LUT, the brick info (binding 7, an RGBA32F 3D texture over the grid),
//! the precomputed gradient volume. Each image upload and each builder (`cmd_minmax`,
//! `cmd_build_gradients`) is recorded through [`Cmd`] and submitted and waited on where it is
//! needed, so staging buffers drop safely.

use std::sync::Arc;

use crate::vk::raw as vk;

use super::params::{Params, VolumeShape};
use super::skipping::{self, BrickGrid, MaskKey};
use super::{Pass, Renderer, VolumeLayout, shaders};
use crate::error::{Error, Result};
use crate::scene::Scene;
use crate::vk::{
    Buffer, BufferDesc, Cmd, CommandPool, ComputePipeline, DescriptorSet, Device, Image, ImageDesc,
    ImageKind, MemoryLocation, access,
};
use crate::volume::{Volume, Voxels};

/// The volume texture on the GPU.
pub(super) struct GpuVolume {
    /// Owned here; the descriptor set points at its view (binding 0 or 11, by layout).
    _image: Image,
    pub(super) layout: VolumeLayout,
    pub(super) dims: [u32; 3],
    pub(super) extent: [f64; 3],
    /// 8 or 16: the data's precision.
    pub(super) voxel_bits: u32,
    bricks: Bricks,
    /// The precomputed gradient volume (bindings 9 and 10), built when a scene first asks.
    gradients: Option<Image>,
}

impl GpuVolume {
    /// What the parameters need of it.
    pub(super) fn shape(&self) -> VolumeShape {
        VolumeShape {
            dims: self.dims,
            extent: self.extent,
            voxel_bits: self.voxel_bits,
        }
    }
}

/// What the current brick info says about a frame.
pub(super) struct MaskStats {
    /// The fraction of bricks marked empty.
    pub(super) empty_fraction: f64,
    /// The fraction of the non-empty bricks that hold a density whose samples add nothing.
    pub(super) clear_fraction: f64,
    /// The fraction of the bricks that are empty cavities ([`BrickGrid::enclosed_fraction`]).
    pub(super) enclosed_fraction: f64,
    /// Whether the scene asks for adaptive steps and they can pay ([`skipping::adaptive_pays`]),
    /// whatever the renderer's policy.
    pub(super) adaptive_pays: bool,
}

/// The volume's occupancy grid and the current empty-brick mask.
struct Bricks {
    grid: BrickGrid,
    /// Owned here; binding 6, written by `minmax.comp`.
    _ranges: Buffer,
    /// Binding 7, written by the host: per brick (info, the brick's largest voxel value), RGBA32F over the grid.
    mask: Image,
    /// What the mask in `mask` was built for.
    key: Option<MaskKey>,
    /// The fraction of bricks that info marks empty (with few, skipping could only cost time).
    empty_fraction: f64,
    /// The fraction of the others whose smallest density adds nothing (`params::clear_below`).
    clear_fraction: f64,
    /// The fraction of all bricks that are empty and enclosed by non-empty ones.
    enclosed_fraction: f64,
    /// The info in `mask`, kept to judge whether adaptive steps pay.
    info: Vec<[f32; 2]>,
}

impl Renderer {
    /// Uploads `volume` in its own precision (R8 or R16), replacing any other: as slice pairs
    /// where the renderer's layout says so and the volume fits the device's 2D-array limits
    /// with a filterable RG format, else as a 3D texture.
    ///
    /// # Errors
    /// [`Error::MissingFeature`] when a dimension passes `maxImageDimension3D` or the format
    /// cannot be filtered, [`Error::Allocation`] when it does not fit in memory.
    pub fn upload_volume(&mut self, volume: &Volume) -> Result<()> {
        let layout = self.layout_for(volume);
        let info = &self.device.info;
        let limit = info.max_image_dimension_3d;
        let bytes_needed = volume.gpu_bytes() * layout.bytes_per_voxel_byte();
        if layout == VolumeLayout::Texture3D && volume.dims.iter().any(|&d| d > limit) {
            return Err(Error::MissingFeature {
                device: info.name.clone(),
                feature: format!(
                    "3D images of {}x{}x{} (maxImageDimension3D is {limit}); downsample on load",
                    volume.dims[0], volume.dims[1], volume.dims[2]
                ),
            });
        }
        if bytes_needed > info.device_local_bytes {
            return Err(Error::Allocation {
                what: format!("volume texture ({bytes_needed} bytes)"),
                reason: format!(
                    "larger than the device's memory ({} bytes); downsample on load",
                    info.device_local_bytes
                ),
            });
        }
        // The old texture goes first so peak GPU memory is one volume.
        self.volume = None;
        self.paged = None;
        self.paging_placeholders.bind(&self.set);
        self.stride_choice = None;
        self.point_gradients_at_placeholder();
        let image = match layout {
            // layout_for never gives a pool (upload_paged holds bricks instead).
            VolumeLayout::Texture3D | VolumeLayout::Paged | VolumeLayout::PagedPairs => {
                upload_3d(&self.device, &mut self.commands, volume)?
            }
            VolumeLayout::SlicePairs => upload_pairs(&self.device, &mut self.commands, volume)?,
            VolumeLayout::Corners => upload_corners(&self.device, &mut self.commands, volume)?,
        };
        // The layouts not in use name their placeholders.
        let bindings = [
            (0, VolumeLayout::Texture3D),
            (11, VolumeLayout::SlicePairs),
            (13, VolumeLayout::Corners),
        ];
        for ((b, l), placeholder) in bindings.into_iter().zip(&self.volume_placeholders) {
            let view = if l == layout {
                image.view
            } else {
                placeholder.view
            };
            self.set.write_image(
                b,
                vk::DescriptorType::SAMPLED_IMAGE,
                view,
                vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
            );
        }
        let voxel_bits = voxel_bits(volume);
        let bricks = self.build_bricks(volume.dims, layout, voxel_bits)?;
        self.volume = Some(GpuVolume {
            _image: image,
            layout,
            dims: volume.dims,
            extent: volume.extent(),
            voxel_bits,
            bricks,
            gradients: None,
        });
        Ok(())
    }

    /// The layout `volume` goes up in: the renderer's where set and the volume fits it, else
    /// the device's own choice. A GPU takes a 3D texture. A CPU device takes corner texels
    /// while they take at most [`CORNERS_MAX_BYTES`] (they stay in its cache), else slice
    /// pairs. Either falls back to the next (corners, pairs, 3D) where the volume does not fit.
    fn layout_for(&self, volume: &Volume) -> VolumeLayout {
        let wanted = self.layout.unwrap_or_else(|| {
            let corner_bytes = volume.gpu_bytes() * VolumeLayout::Corners.bytes_per_voxel_byte();
            if !self.device.info.is_cpu {
                VolumeLayout::Texture3D
            } else if corner_bytes <= CORNERS_MAX_BYTES {
                VolumeLayout::Corners
            } else {
                VolumeLayout::SlicePairs
            }
        });
        match wanted {
            VolumeLayout::Corners if self.corners_fit(volume) => VolumeLayout::Corners,
            VolumeLayout::Corners | VolumeLayout::SlicePairs if self.pairs_fit(volume) => {
                VolumeLayout::SlicePairs
            }
            _ => VolumeLayout::Texture3D,
        }
    }

    /// Whether `volume` fits the corner-texel layout on this device: within
    /// `maxImageDimension3D`, in memory, and its RGBA integer format sampled.
    fn corners_fit(&self, volume: &Volume) -> bool {
        let info = &self.device.info;
        let bytes = volume.gpu_bytes() * VolumeLayout::Corners.bytes_per_voxel_byte();
        volume
            .dims
            .iter()
            .all(|&d| d <= info.max_image_dimension_3d)
            && bytes <= info.device_local_bytes
            && self
                .device
                .require_format(corners_format(volume), CORNERS_FEATURES, "")
                .is_ok()
    }

    /// Whether `volume` fits the slice-pair layout on this device: its slices within
    /// `maxImageDimension2D`, its depth within `maxImageArrayLayers`, and the RG format
    /// filterable.
    fn pairs_fit(&self, volume: &Volume) -> bool {
        let info = &self.device.info;
        let [nx, ny, nz] = volume.dims;
        let format = pairs_format(volume);
        nx.max(ny) <= info.max_image_dimension_2d
            && nz <= info.max_image_array_layers
            && self
                .device
                .require_format(format, VOLUME_FEATURES, "")
                .is_ok()
    }

    /// Runs `minmax.comp` over the just-uploaded volume (laid out as `layout`) and reads the
    /// grid back.
    fn build_bricks(
        &mut self,
        dims: [u32; 3],
        layout: VolumeLayout,
        voxel_bits: u32,
    ) -> Result<Bricks> {
        let minmax = self.pipeline_named(shaders::utility_name("minmax", layout), 0)?;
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
        // Per brick (min, max, slope, unused) in f32.
        let ranges = storage("brick ranges", 16 * bricks, MemoryLocation::GpuToCpu)?;
        let [gx, gy, gz] = grid_dims;
        let mask = Image::new(
            &self.device,
            &ImageDesc {
                name: "brick info",
                kind: ImageKind::D3(gx, gy, gz),
                format: BRICK_INFO_FORMAT,
                usage: vk::ImageUsageFlags::SAMPLED | vk::ImageUsageFlags::TRANSFER_DST,
            },
        )?;
        // Nothing is empty until a scene says what is visible (zeros: no variation).
        upload_image(
            &self.device,
            &mut self.commands,
            &mask,
            &vec![0u8; 16 * bricks as usize],
        )?;
        self.set
            .write_buffer(6, vk::DescriptorType::STORAGE_BUFFER, ranges.raw);
        self.set.write_image(
            7,
            vk::DescriptorType::SAMPLED_IMAGE,
            mask.view,
            vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
        );
        let mut params = <Params as bytemuck::Zeroable>::zeroed();
        params.volume_size = [dims[0] as f32, dims[1] as f32, dims[2] as f32, 0.0];
        params.voxel_bits = voxel_bits;
        params.brick_grid = [
            grid_dims[0],
            grid_dims[1],
            grid_dims[2],
            skipping::BRICK_SIDE,
        ];
        self.params.write(bytemuck::bytes_of(&params))?;
        let groups = brick_groups(grid_dims);
        self.commands.submit_and_wait(|cmd| {
            cmd_minmax(cmd, &self.pipelines[minmax].1, &self.set, groups);
            Ok(())
        })?;
        let bytes = ranges.mapped().ok_or_else(|| Error::Allocation {
            what: "brick ranges".into(),
            reason: "not host visible".into(),
        })?;
        let floats: Vec<f32> = bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let ranges_host = floats.chunks_exact(4).map(|c| [c[0], c[1]]).collect();
        let slopes = floats.chunks_exact(4).map(|c| c[2]).collect();
        Ok(Bricks {
            grid: BrickGrid {
                dims: grid_dims,
                ranges: ranges_host,
                slopes,
            },
            _ranges: ranges,
            mask,
            key: None,
            empty_fraction: 0.0,
            clear_fraction: 0.0,
            enclosed_fraction: 0.0,
            info: Vec::new(),
        })
    }

    /// Rebuilds the brick info when what decides it changed (TF, window, threshold,
    /// classification, shading, pass). Returns what it says about the frame ([`MaskStats`]).
    pub(super) fn update_mask(&mut self, scene: &Scene, pass: Pass) -> Result<MaskStats> {
        let none = MaskStats {
            empty_fraction: 0.0,
            clear_fraction: 0.0,
            enclosed_fraction: 0.0,
            adaptive_pays: false,
        };
        let Some(lut) = self.lut_baked.as_ref() else {
            return Ok(none);
        };
        let Some(volume) = self.volume.as_mut() else {
            return Ok(none);
        };
        let key = MaskKey::new(scene, pass, lut, volume.dims, volume.extent);
        let bricks = &mut volume.bricks;
        if bricks.key.as_ref() != Some(&key) {
            let info = bricks.grid.brick_info(&key);
            // The info beside each brick's largest value (MIP judges a brick by it).
            let texels: Vec<[f32; 4]> = info
                .iter()
                .zip(&bricks.grid.ranges)
                .map(|(&[a, b], &[_, max])| [a, b, max, 0.0])
                .collect();
            upload_image(
                &self.device,
                &mut self.commands,
                &bricks.mask,
                bytemuck::cast_slice(&texels),
            )?;
            let empty = info.iter().filter(|&&v| v == skipping::EMPTY).count();
            bricks.empty_fraction = empty as f64 / info.len().max(1) as f64;
            bricks.clear_fraction = bricks.grid.clear_fraction(
                &info,
                scene.volume.window,
                super::params::clear_below(scene, lut),
            );
            bricks.enclosed_fraction = bricks.grid.enclosed_fraction(&info);
            bricks.info = info;
            bricks.key = Some(key);
        }
        let e = scene.render.adaptive_error;
        Ok(MaskStats {
            empty_fraction: bricks.empty_fraction,
            clear_fraction: bricks.clear_fraction,
            enclosed_fraction: bricks.enclosed_fraction,
            adaptive_pays: pass == Pass::Dvr
                && e > 0.0
                && skipping::adaptive_pays(
                    &bricks.info,
                    e * skipping::BUDGET_PER_ERROR,
                    bricks.key.as_ref().map_or(1, MaskKey::samples_per_brick),
                ),
        })
    }

    /// Points bindings 9 and 10 at the placeholder (at creation, and after a gradient volume
    /// was dropped).
    pub(super) fn point_gradients_at_placeholder(&self) {
        if let Some(image) = &self.gradient_placeholder {
            self.set.write_image(
                9,
                vk::DescriptorType::SAMPLED_IMAGE,
                image.view,
                vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
            );
            self.set.write_image(
                10,
                vk::DescriptorType::STORAGE_IMAGE,
                image.view,
                vk::ImageLayout::GENERAL,
            );
        }
    }

    /// Builds the precomputed gradient volume of the uploaded volume unless it exists:
    /// `gradients.comp` writes it (RGBA16F, 8 bytes a voxel) once per volume.
    ///
    /// # Errors
    /// [`Error::MissingFeature`] when RGBA16F cannot be a filtered 3D storage image; Vulkan and
    /// allocation errors.
    pub(super) fn ensure_gradients(&mut self) -> Result<()> {
        let Some(volume) = self.volume.as_ref() else {
            return Ok(());
        };
        if volume.gradients.is_some() {
            return Ok(());
        }
        let format = GRADIENT_FORMAT;
        self.device.require_format(
            format,
            vk::FormatFeatureFlags::STORAGE_IMAGE
                | vk::FormatFeatureFlags::SAMPLED_IMAGE
                | vk::FormatFeatureFlags::SAMPLED_IMAGE_FILTER_LINEAR,
            "the precomputed gradient volume (render.shading.gradients = precomputed)",
        )?;
        let (dims, layout, voxel_bits) = (volume.dims, volume.layout, volume.voxel_bits);
        let builder = self.pipeline_named(shaders::utility_name("gradients", layout), 0)?;
        let image = Image::new(
            &self.device,
            &ImageDesc {
                name: "gradient volume",
                kind: ImageKind::D3(dims[0], dims[1], dims[2]),
                format,
                usage: vk::ImageUsageFlags::STORAGE | vk::ImageUsageFlags::SAMPLED,
            },
        )?;
        self.set.write_image(
            10,
            vk::DescriptorType::STORAGE_IMAGE,
            image.view,
            vk::ImageLayout::GENERAL,
        );
        self.set.write_image(
            9,
            vk::DescriptorType::SAMPLED_IMAGE,
            image.view,
            vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
        );
        let mut params = <Params as bytemuck::Zeroable>::zeroed();
        params.volume_size = [dims[0] as f32, dims[1] as f32, dims[2] as f32, 0.0];
        params.voxel_bits = voxel_bits;
        self.params.write(bytemuck::bytes_of(&params))?;
        self.commands.submit_and_wait(|cmd| {
            cmd_build_gradients(cmd, &self.pipelines[builder].1, &self.set, &image, dims);
            Ok(())
        })?;
        if let Some(v) = self.volume.as_mut() {
            v.gradients = Some(image);
        }
        Ok(())
    }

    /// Uploads the scene's LUT unless the same one is already there.
    pub(super) fn update_lut(&mut self, scene: &Scene) -> Result<()> {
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

/// The gradient volume's format.
const GRADIENT_FORMAT: vk::Format = vk::Format::R16G16B16A16_SFLOAT;

/// What bindings 0, 11 and 13 name while another layout is in use: a 1x1x1 R8 3D texture, a
/// one-layer 1x1 RG8 2D array and a 1x1x1 RGBA16UI 3D texture. Never read (no pipeline of the
/// layout in use declares the others' bindings).
pub(super) fn volume_placeholders(device: &Arc<Device>) -> Result<[Image; 3]> {
    let placeholder = |name, kind, format| {
        Image::new(
            device,
            &ImageDesc {
                name,
                kind,
                format,
                usage: vk::ImageUsageFlags::SAMPLED,
            },
        )
    };
    Ok([
        placeholder(
            "volume placeholder (3D)",
            ImageKind::D3(1, 1, 1),
            vk::Format::R8_UNORM,
        )?,
        placeholder(
            "volume placeholder (slice pairs)",
            ImageKind::D2Array(1, 1, 1),
            vk::Format::R8G8_UNORM,
        )?,
        placeholder(
            "volume placeholder (corners)",
            ImageKind::D3(1, 1, 1),
            vk::Format::R16G16B16A16_UINT,
        )?,
    ])
}

/// A 1x1x1 gradient image that bindings 9 and 10 name while no gradient volume exists, or
/// `None` where the format cannot be a storage image (then precomputed gradients are refused).
pub(super) fn gradient_placeholder(device: &Arc<Device>) -> Result<Option<Image>> {
    let needed = vk::FormatFeatureFlags::STORAGE_IMAGE | vk::FormatFeatureFlags::SAMPLED_IMAGE;
    if device.require_format(GRADIENT_FORMAT, needed, "").is_err() {
        return Ok(None);
    }
    Image::new(
        device,
        &ImageDesc {
            name: "gradient placeholder",
            kind: ImageKind::D3(1, 1, 1),
            format: GRADIENT_FORMAT,
            usage: vk::ImageUsageFlags::STORAGE | vk::ImageUsageFlags::SAMPLED,
        },
    )
    .map(Some)
}

/// The brick info's format: f32, as the host computes it.
const BRICK_INFO_FORMAT: vk::Format = vk::Format::R32G32B32A32_SFLOAT;

/// What the volume's format must support, in either layout.
const VOLUME_FEATURES: vk::FormatFeatureFlags = vk::FormatFeatureFlags::from_raw(
    vk::FormatFeatureFlags::SAMPLED_IMAGE.as_raw()
        | vk::FormatFeatureFlags::SAMPLED_IMAGE_FILTER_LINEAR.as_raw()
        | vk::FormatFeatureFlags::TRANSFER_DST.as_raw(),
);

/// A 3D image of `dims` texels that shaders sample and uploads fill.
fn volume_image(
    device: &Arc<Device>,
    name: &str,
    dims: [u32; 3],
    format: vk::Format,
) -> Result<Image> {
    let [nx, ny, nz] = dims;
    Image::new(
        device,
        &ImageDesc {
            name,
            kind: ImageKind::D3(nx, ny, nz),
            format,
            usage: vk::ImageUsageFlags::SAMPLED | vk::ImageUsageFlags::TRANSFER_DST,
        },
    )
}

/// Uploads `volume` as a 3D texture (R8 or R16).
fn upload_3d(device: &Arc<Device>, commands: &mut CommandPool, volume: &Volume) -> Result<Image> {
    let format = match volume.voxels {
        Voxels::U8(_) => vk::Format::R8_UNORM,
        Voxels::U16(_) => vk::Format::R16_UNORM,
    };
    device.require_format(
        format,
        VOLUME_FEATURES,
        "the volume texture with linear filtering",
    )?;
    let image = volume_image(device, "volume", volume.dims, format)?;
    let bytes: &[u8] = match &volume.voxels {
        Voxels::U8(v) => v,
        // Vulkan reads buffer data in host byte order; u16 in memory is what R16 expects.
        Voxels::U16(v) => bytemuck::cast_slice(v),
    };
    upload_image(device, commands, &image, bytes)?;
    Ok(image)
}

/// The slice-pair format of `volume`: RG in its precision.
fn pairs_format(volume: &Volume) -> vk::Format {
    match volume.voxels {
        Voxels::U8(_) => vk::Format::R8G8_UNORM,
        Voxels::U16(_) => vk::Format::R16G16_UNORM,
    }
}

/// `voxels` (x fastest, `slice` voxels a slice) with each voxel followed by the one a slice
/// further on, the last slice's by itself: layer z of the slice-pair layout.
fn slice_pairs<T: Copy + Default>(voxels: &[T], slice: usize) -> Vec<T> {
    let mut out = vec![T::default(); voxels.len() * 2];
    write_slice_pairs(voxels, slice, &mut out);
    out
}

/// [`slice_pairs`] into `out` (twice `voxels`' length): a pool slot's pairs go straight into
/// the staging buffer.
pub(super) fn write_slice_pairs<T: Copy>(voxels: &[T], slice: usize, out: &mut [T]) {
    let slices: Vec<&[T]> = voxels.chunks_exact(slice).collect();
    for (z, pairs) in out.chunks_exact_mut(2 * slice).enumerate() {
        let next = slices[(z + 1).min(slices.len() - 1)];
        for ((pair, &v), &w) in pairs.chunks_exact_mut(2).zip(slices[z]).zip(next) {
            pair[0] = v;
            pair[1] = w;
        }
    }
}

/// Uploads `volume` as slice pairs: an RG 2D array (RG8 or RG16) whose layer z holds slice z
/// and slice z + 1 (the last slice twice), so the bilinear read at layer z gives both slices'
/// values and a trilinear sample is one filtered read and a lerp along z.
fn upload_pairs(
    device: &Arc<Device>,
    commands: &mut CommandPool,
    volume: &Volume,
) -> Result<Image> {
    let [nx, ny, nz] = volume.dims;
    let slice = nx as usize * ny as usize;
    let format = pairs_format(volume);
    let bytes: Vec<u8> = match &volume.voxels {
        Voxels::U8(v) => slice_pairs(v, slice),
        // Host byte order, as for R16.
        Voxels::U16(v) => bytemuck::cast_slice(&slice_pairs(v, slice)).to_vec(),
    };
    let image = Image::new(
        device,
        &ImageDesc {
            name: "volume pairs",
            kind: ImageKind::D2Array(nx, ny, nz),
            format,
            usage: vk::ImageUsageFlags::SAMPLED | vk::ImageUsageFlags::TRANSFER_DST,
        },
    )?;
    upload_image(device, commands, &image, &bytes)?;
    Ok(image)
}

/// The corner-texel layout takes a volume this large at most where the device chooses: on
/// lavapipe it beat slice pairs while it stayed in the CPU's cache and lost once it did not
/// (MIP: 1M voxels, 8 MiB, 18% faster; 2M, 16 MiB, 14%; 8.4M, 67 MiB, 20% slower; docs/perf.md
/// §10).
pub const CORNERS_MAX_BYTES: u64 = 16 << 20;

/// What the corner texels' format must support: fetched, never filtered.
const CORNERS_FEATURES: vk::FormatFeatureFlags = vk::FormatFeatureFlags::from_raw(
    vk::FormatFeatureFlags::SAMPLED_IMAGE.as_raw() | vk::FormatFeatureFlags::TRANSFER_DST.as_raw(),
);

/// The corner-texel format of `volume`: four channels, each two voxels in its precision.
fn corners_format(volume: &Volume) -> vk::Format {
    match volume.voxels {
        Voxels::U8(_) => vk::Format::R16G16B16A16_UINT,
        Voxels::U16(_) => vk::Format::R32G32B32A32_UINT,
    }
}

/// 8 or 16.
fn voxel_bits(volume: &Volume) -> u32 {
    8 * volume.voxels.bytes_per_voxel() as u32
}

/// Per voxel (x fastest) the four channels of its corner texel: the voxel and its +x neighbour
/// (low, high half) at (y, z), (y + 1, z), (y, z + 1), (y + 1, z + 1), indices clamped to the
/// volume as the sampler clamps to edge. `W` holds two `T`s: `wide(a, b) = a | b << bits`.
///
/// # Errors
/// [`Error::Allocation`] when the host has no room for them (four `W`s a voxel).
fn corner_texels<T: Copy, W>(v: &[T], dims: [u32; 3], wide: impl Fn(T, T) -> W) -> Result<Vec<W>> {
    let [nx, ny, nz] = dims.map(|n| n as usize);
    let at =
        |x: usize, y: usize, z: usize| v[(z.min(nz - 1) * ny + y.min(ny - 1)) * nx + x.min(nx - 1)];
    let mut out = Vec::new();
    out.try_reserve_exact(4 * v.len())
        .map_err(|e| Error::Allocation {
            what: format!("corner texels ({} bytes)", 4 * v.len() * size_of::<W>()),
            reason: e.to_string(),
        })?;
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                for (dy, dz) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    out.push(wide(at(x, y + dy, z + dz), at(x + 1, y + dy, z + dz)));
                }
            }
        }
    }
    Ok(out)
}

/// Uploads `volume` as corner texels (RGBA16UI for 8-bit data, RGBA32UI for 16-bit).
fn upload_corners(
    device: &Arc<Device>,
    commands: &mut CommandPool,
    volume: &Volume,
) -> Result<Image> {
    // The device's image first: where it has no room, nothing is packed on the host.
    let image = volume_image(
        device,
        "volume corners",
        volume.dims,
        corners_format(volume),
    )?;
    match &volume.voxels {
        Voxels::U8(v) => {
            let texels = corner_texels(v, volume.dims, |a, b| u16::from(a) | u16::from(b) << 8)?;
            upload_image(device, commands, &image, bytemuck::cast_slice(&texels))?;
        }
        Voxels::U16(v) => {
            let texels = corner_texels(v, volume.dims, |a, b| u32::from(a) | u32::from(b) << 16)?;
            upload_image(device, commands, &image, bytemuck::cast_slice(&texels))?;
        }
    }
    Ok(image)
}

/// Copies `bytes` into `image` through a staging buffer and leaves it shader-readable.
pub(super) fn upload_image(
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
    commands.submit_and_wait(|cmd| {
        cmd_upload_image(cmd, &staging, image);
        Ok(())
    })
    // The staging buffer drops here, after the wait.
}

/// One invocation per brick, in groups of the shaders' workgroup size.
fn brick_groups(grid_dims: [u32; 3]) -> [u32; 3] {
    let [wx, wy, wz] = super::params::WORKGROUP_SIZE;
    [
        grid_dims[0].div_ceil(wx),
        grid_dims[1].div_ceil(wy),
        grid_dims[2].div_ceil(wz),
    ]
}

/// Records the brick builder (`minmax.comp`, `groups` workgroups) and makes its writes visible
/// to the host after the fence.
fn cmd_minmax(cmd: Cmd<'_>, minmax: &ComputePipeline, set: &DescriptorSet, groups: [u32; 3]) {
    // The set holds the volume (0), the parameters (5) and the ranges (6).
    cmd.bind_compute(minmax, set);
    cmd.dispatch(groups);
    // The shader's writes must be visible to the host's read after the fence.
    cmd.memory_barrier(access::COMPUTE_WRITE, access::HOST_READ);
}

/// Records the gradient builder (`gradients.comp`) writing `image`, a volume of `dims` voxels,
/// and leaves it ready for the passes to sample.
fn cmd_build_gradients(
    cmd: Cmd<'_>,
    builder: &ComputePipeline,
    set: &DescriptorSet,
    image: &Image,
    dims: [u32; 3],
) {
    // Nothing before: every texel is written.
    cmd.image_barrier(
        image.raw,
        (vk::ImageLayout::UNDEFINED, vk::ImageLayout::GENERAL),
        access::NONE,
        access::COMPUTE_WRITE,
    );
    // The set holds the volume (0), the sampler (1), the parameters (5), the output (10).
    cmd.bind_compute(builder, set);
    cmd.dispatch(brick_groups(dims));
    // The builder's writes must finish before the passes sample the volume.
    cmd.image_barrier(
        image.raw,
        (
            vk::ImageLayout::GENERAL,
            vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
        ),
        access::COMPUTE_WRITE,
        access::COMPUTE_READ,
    );
}

/// Records the copy of `staging` (exactly the image's texels, tightly packed) into the whole
/// of `image`, and leaves it ready for the passes to sample.
fn cmd_upload_image(cmd: Cmd<'_>, staging: &Buffer, image: &Image) {
    // Nothing before: the whole image is overwritten, its old contents discarded.
    cmd.image_barrier(
        image.raw,
        (
            vk::ImageLayout::UNDEFINED,
            vk::ImageLayout::TRANSFER_DST_OPTIMAL,
        ),
        access::NONE,
        access::TRANSFER_WRITE,
    );
    cmd.copy_buffer_to_image(staging, image);
    // The copy must finish before any compute pass samples the image.
    cmd.image_barrier(
        image.raw,
        (
            vk::ImageLayout::TRANSFER_DST_OPTIMAL,
            vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
        ),
        access::TRANSFER_WRITE,
        access::COMPUTE_READ,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_corner_texel_holds_its_cells_eight_voxels_clamped_at_the_far_faces() {
        // 3 x 2 x 2 voxels, value = 100 z + 10 y + x.
        let dims = [3u32, 2, 2];
        let v: Vec<u16> = (0..12u16)
            .map(|i| 100 * (i / 6) + 10 * (i / 3 % 2) + i % 3)
            .collect();
        let t = corner_texels(&v, dims, |a, b| (a, b)).expect("room");
        assert_eq!(t.len(), 4 * 12);
        // Voxel (0, 0, 0): the whole cell.
        assert_eq!(&t[..4], &[(0, 1), (10, 11), (100, 101), (110, 111)]);
        // Voxel (2, 1, 1), the far corner: every neighbour clamped to itself.
        assert_eq!(&t[44..], &[(112, 112); 4]);
        // Voxel (1, 1, 0): +x in range, +y clamped, +z in range.
        let at = 4 * (3 + 1);
        assert_eq!(
            &t[at..at + 4],
            &[(11, 12), (11, 12), (111, 112), (111, 112)]
        );
    }
}
