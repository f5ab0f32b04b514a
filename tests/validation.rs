//! What the validation layer reports while the device is destroyed reaches whoever checks the
//! log: [`Device::finish`] (the `--validate` commands) and the shared test renderer. Each test
//! leaves an object alive through the public raw device, never through a product change.

mod common;

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;

use ash::vk;
use vkvol::vk::{Device, DeviceDesc};

/// The layer's report of an object still alive at `vkDestroyDevice`.
const LEFT_AT_DESTROY: &str = "VUID-vkDestroyDevice-device-00378";

fn validated_device() -> Option<Arc<Device>> {
    if std::env::var("VKVOL_SKIP_GPU").is_ok_and(|v| v == "1") {
        eprintln!("skipping GPU test: VKVOL_SKIP_GPU=1");
        return None;
    }
    Some(
        Device::new(&DeviceDesc {
            validation: true,
            ..Default::default()
        })
        .expect("a Vulkan device with validation"),
    )
}

/// Creates a sampler and never destroys it.
fn leave_a_sampler(device: &Device) {
    // SAFETY: a plain sampler on a live device; it is left alive on purpose, for the layer to
    // report when the device is destroyed.
    unsafe {
        device
            .raw
            .create_sampler(&vk::SamplerCreateInfo::default(), None)
    }
    .expect("vkCreateSampler");
}

#[test]
fn finish_returns_what_the_layer_reports_at_destroy() {
    let Some(device) = validated_device() else {
        return;
    };
    leave_a_sampler(&device);
    assert!(
        device.validation_log().is_empty(),
        "nothing is reported while the device lives"
    );
    let messages = device.finish();
    assert!(
        messages.iter().any(|m| m.contains(LEFT_AT_DESTROY)),
        "the sampler left alive was not reported: {messages:?}"
    );
}

#[test]
fn finish_is_silent_on_a_clean_device() {
    let Some(device) = validated_device() else {
        return;
    };
    let messages = device.finish();
    assert!(messages.is_empty(), "{messages:?}");
}

#[test]
fn finish_reports_a_device_still_held() {
    let Some(device) = validated_device() else {
        return;
    };
    let held = device.clone();
    let messages = device.finish();
    assert!(
        messages.len() == 1 && messages[0].contains("still held by 1 other owner"),
        "{messages:?}"
    );
    // The last owner destroys it; nothing was left.
    assert!(held.finish().is_empty());
}

#[test]
fn the_shared_renderer_fails_on_what_the_layer_reports_at_destroy() {
    // The only test here that takes the shared renderer, so its hold is the last one out and
    // destroys the device when it ends.
    let failed = catch_unwind(AssertUnwindSafe(|| {
        let Some(gpu) = common::renderer() else {
            return false;
        };
        leave_a_sampler(gpu.device());
        common::assert_validation_silent(gpu.device());
        true
    }));
    let panic = match failed {
        Err(panic) => panic,
        // Skipped without a GPU.
        Ok(false) => return,
        Ok(true) => panic!("the shared renderer's teardown passed with a sampler left alive"),
    };
    let message = panic.downcast_ref::<String>().cloned().unwrap_or_default();
    assert!(
        message.contains(LEFT_AT_DESTROY),
        "the teardown failed for another reason: {message}"
    );
}
