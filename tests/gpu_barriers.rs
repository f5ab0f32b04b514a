//! The classic barrier path (`vkCmdPipelineBarrier`, for devices without synchronization2),
//! forced on lavapipe (issue 29): the passes that record every kind of barrier we use (uploads,
//! the brick ranges `minmax.comp` writes and the host reads, the gradient volume
//! `gradients.comp` writes and DVR samples, the output image a readback copies) run with
//! synchronization validation on, must give the reference's images, and the layer must say
//! nothing, also when the device is destroyed.

mod common;

use std::sync::Arc;

use common::{TEXTURE_FILTER, assert_close, small_scene};
use vkvol::reference;
use vkvol::render::{OutputFormat, Renderer};
use vkvol::vk::{Device, DeviceDesc};

#[test]
fn classic_barriers_render_the_reference_images_with_validation_silent() {
    if std::env::var("VKVOL_SKIP_GPU").is_ok_and(|v| v == "1") {
        eprintln!("skipping GPU test: VKVOL_SKIP_GPU=1");
        return;
    }
    let device: Arc<Device> = Device::new(&DeviceDesc {
        validation: true,
        classic_barriers: true,
        ..Default::default()
    })
    .expect("a Vulkan device with validation");
    assert!(
        !device.uses_synchronization2(),
        "the device was asked for the classic path"
    );
    let mut renderer = Renderer::new(&device).expect("renderer");
    let tf = r#""transfer_function": {"points": [
        {"d": 0.0, "rgba": [0, 0, 0, 0]}, {"d": 0.4, "rgba": [0, 0, 0, 0]},
        {"d": 0.6, "rgba": [1.0, 0.6, 0.2, 0.3]}, {"d": 1.0, "rgba": [1, 1, 1, 0.9]}]}"#;
    let scenes = [
        // DVR with skipping: minmax.comp's brick ranges, read back by the host.
        (
            "classic_dvr_skipping",
            format!(r#", {tf}, "render": {{"step": 0.02, "jitter": "blue_noise"}}"#),
        ),
        // Shaded DVR with precomputed gradients: gradients.comp writes, DVR samples.
        (
            "classic_dvr_shaded",
            format!(
                r#", {tf}, "render": {{"step": 0.02,
                    "shading": {{"gradients": "precomputed"}}}}"#
            ),
        ),
        ("classic_mip", r#", "render": {"mode": "mip", "step": 0.02}"#.into()),
        (
            "classic_iso",
            r#", "render": {"mode": "iso", "classification": "gray", "threshold": 0.5, "step": 0.02}"#.into(),
        ),
    ];
    for (name, extra) in &scenes {
        let scene = small_scene(extra, 64, 64);
        let volume = vkvol::load_scene_volume(&scene).expect("volume");
        renderer.upload_volume(&volume).expect("upload");
        let gpu = renderer
            .render(&scene, OutputFormat::Rgba32f)
            .expect("render");
        let cpu = reference::render(&scene, &volume);
        assert!(
            // The background is black: something drew where a channel is lit.
            cpu.pixels.iter().any(|p| p[..3].iter().sum::<f32>() > 0.05),
            "{name}: the reference drew nothing, so agreeing with it would prove nothing"
        );
        assert_close(name, &gpu.frame, &cpu, TEXTURE_FILTER);
        common::assert_validation_silent(&device);
    }
    drop(renderer);
    let messages = device.finish();
    assert!(messages.is_empty(), "{}", messages.join("\n"));
}
