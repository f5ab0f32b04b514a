//! The paged march's segments across several bricks (glsl/paging_march.glsl): one lookup skips
//! the bricks that add nothing, and the run after them starts at the first sample past them.

mod common;

use std::path::PathBuf;
use std::sync::Arc;

use common::{assert_validation_silent, drew, max_diff, renderer};
use vkvol::render::{OutputFormat, PagedMode, PoolBudget};
use vkvol::scene::Scene;
use vkvol::volume::bricks::MemoryPyramid;

/// 96 x 32 x 32 voxels (three bricks of 32 along x): 0 up to voxel 64, 255 from voxel 65 on.
/// The first two bricks add nothing (the second's cells, judged with their one-voxel apron, end
/// at voxel 64), and the samples of the third's first voxel (texel coordinates 64 to 65) lerp
/// into the bright slab: a ray looking along +x sees the slab from the first sample the skip
/// loop hands to the third brick.
fn slab_volume() -> vkvol::volume::Volume {
    let dims = [96u32, 32, 32];
    let mut data = Vec::with_capacity(96 * 32 * 32);
    for _z in 0..dims[2] {
        for _y in 0..dims[1] {
            for x in 0..dims[0] {
                data.push(if x >= 65 { 255 } else { 0 });
            }
        }
    }
    common::u8_volume("slab", dims, data)
}

/// Paged against unpaged in a plain 3D texture: the same image (within check_equal's tolerance
/// in tests/gpu_paged.rs). A skip loop that lost the first sample past the bricks it skipped
/// misses the slab's faint front on rays whose first such sample lies within its first voxel
/// (planted, `k = paged_skip_to + 1`: max diff 0.24).
#[test]
fn the_run_after_skipped_bricks_starts_at_their_exit() {
    let Some(mut r) = renderer() else { return };
    let scene = Scene::from_json(
        r#"{"volume": {"synthetic": {"kind": "marschner_lobb", "n": 8}},
            "camera": {"eye": [-3.0, 0.07, 0.04], "width": 64, "height": 48},
            "render": {"step": 0.03},
            "transfer_function": {"points": [
                {"d": 0.0, "rgba": [0, 0, 0, 0]}, {"d": 0.02, "rgba": [1, 1, 1, 0.3]},
                {"d": 1.0, "rgba": [1, 0.8, 0.2, 0.3]}]}}"#,
        PathBuf::from("."),
    )
    .expect("test scene parses");
    let volume = slab_volume();
    let filter = r.pool_filter_layout();
    r.set_volume_layout(Some(filter));
    r.upload_volume(&volume).expect("upload");
    let want = r.render(&scene, OutputFormat::Rgba32f).expect("render");
    r.set_volume_layout(None);
    assert_validation_silent(r.device());
    assert!(drew(&want.frame), "the unpaged image is empty");
    let source = Arc::new(MemoryPyramid::new("slab", Arc::new(volume)));
    let slot = r.pool_slot_bytes(vkvol::volume::bricks::Precision::U8);
    let budget = PoolBudget {
        gpu_bytes: 64 * slot + (1 << 20),
    };
    r.upload_paged(source, budget).expect("paged upload");
    let got = r
        .render_paged(
            &scene,
            OutputFormat::Rgba32f,
            PagedMode::Exact { max_passes: 100 },
        )
        .expect("paged render");
    assert_validation_silent(r.device());
    let d = max_diff(&got.rendered.frame, &want.frame);
    eprintln!(
        "slab: {} passes, {} samples paged, {} unpaged, max diff {d:.2e}",
        got.passes, got.rendered.samples, want.samples
    );
    assert!(
        d <= 2.0 / 255.0,
        "paged differs from unpaged behind skipped bricks: {d}"
    );
}
