//! Volumes load on a background thread so no frame blocks: a thread per request and a channel
//! back; the event loop is woken when a result arrives. Loading goes through the shared volume
//! cache ([`crate::volume::cache`], keyed by [`crate::open::volume_key`], so the load options
//! are part of the key): switching back to a volume seen before takes it from memory, and the
//! histogram behind the transfer-function editor is [`crate::volume::stats::Histogram`].

use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender, channel};

use crate::error::Result;
use crate::open;
use crate::scene::Scene;
use crate::volume::Volume;
use crate::volume::cache::{Cache, VolumeKey};
use crate::volume::stats::Histogram;

/// Histogram bins shown behind the transfer-function editor.
pub const HISTOGRAM_BINS: usize = 128;

/// Voxel bytes the viewer's cache keeps: a few volumes to switch between, not the whole folder.
/// The volume just loaded is kept even when it alone is larger.
pub const CACHE_BYTES: u64 = 1 << 30;

/// What identifies a scene's volume: two scenes with the same key share the loaded voxels.
/// The text of [`open::volume_key`]: `synthetic KIND N SPACING`, or `file PATH` with the load
/// options before the path when they are not the defaults (the path stays last, so its file
/// name ends the key); `none` for a scene without a volume or with bad load options.
pub fn volume_key(scene: &Scene) -> String {
    match open::volume_key(scene) {
        Ok(VolumeKey::Synthetic { kind, n, spacing }) => {
            format!("synthetic {kind:?} {n:?} {spacing:?}")
        }
        Ok(VolumeKey::File { path, options }) if options == Default::default() => {
            format!("file {}", path.display())
        }
        Ok(VolumeKey::File { path, options }) => format!("file {options:?} {}", path.display()),
        Err(_) => "none".into(),
    }
}

/// A finished load.
pub struct Loaded {
    /// The request's number (only the newest request's result is used).
    pub id: u64,
    /// The key of the volume that was asked for.
    pub key: String,
    /// The volume and the histogram of its normalized values, or why it failed.
    pub result: Result<(Arc<Volume>, Vec<u32>)>,
}

/// Background loads.
pub struct Loader {
    tx: Sender<Loaded>,
    rx: Receiver<Loaded>,
    wake: Arc<dyn Fn() + Send + Sync>,
    cache: Cache,
    next_id: u64,
    /// The newest request still running.
    pub pending: Option<(u64, String)>,
}

impl Loader {
    /// A loader that calls `wake` (from the loading thread) when a result is ready.
    pub fn new(wake: impl Fn() + Send + Sync + 'static) -> Loader {
        let (tx, rx) = channel();
        Loader {
            tx,
            rx,
            wake: Arc::new(wake),
            cache: Cache::new(CACHE_BYTES),
            next_id: 0,
            pending: None,
        }
    }

    /// Starts loading the volume `scene` names; an older pending request is superseded.
    pub fn request(&mut self, scene: &Scene, label: String) {
        self.next_id += 1;
        let id = self.next_id;
        let key = volume_key(scene);
        self.pending = Some((id, label));
        let (tx, cache, scene, wake) = (
            self.tx.clone(),
            self.cache.clone(),
            scene.clone(),
            self.wake.clone(),
        );
        std::thread::spawn(move || {
            let result = cache.load_scene(&scene).map(|v| {
                let h = histogram(&v);
                (v, h)
            });
            // The receiver is gone only when the viewer closed: nothing to tell then.
            let _ = tx.send(Loaded { id, key, result });
            wake();
        });
    }

    /// The newest request's result, once it is there (older ones are dropped).
    pub fn poll(&mut self) -> Option<Loaded> {
        let mut newest = None;
        while let Ok(done) = self.rx.try_recv() {
            if self.pending.as_ref().is_some_and(|(id, _)| *id == done.id) {
                self.pending = None;
                newest = Some(done);
            }
        }
        newest
    }
}

/// Counts of the normalized voxel values in [`HISTOGRAM_BINS`] bins over [0, 1]: the volume
/// module's [`Histogram`], its counts saturated to the `u32` the editor draws.
pub fn histogram(volume: &Volume) -> Vec<u32> {
    Histogram::new(&volume.voxels, HISTOGRAM_BINS, 0.0, 1.0)
        .bins
        .iter()
        .map(|&c| u32::try_from(c).unwrap_or(u32::MAX))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::LoadDesc;

    fn raw_scene(downsample: Option<u32>) -> Scene {
        let mut scene = Scene::default();
        scene.volume.path = Some("/nowhere/v_8x8x8_uint8.raw".into());
        scene.volume.load = downsample.map(|d| LoadDesc {
            downsample: Some(d),
            ..LoadDesc::default()
        });
        scene
    }

    #[test]
    fn the_key_tells_load_options_apart_and_ends_in_the_file_name() {
        let plain = volume_key(&raw_scene(None));
        assert_eq!(plain, "file /nowhere/v_8x8x8_uint8.raw");
        let halved = volume_key(&raw_scene(Some(2)));
        assert_ne!(plain, halved, "the same file downsampled is another volume");
        assert!(halved.ends_with("/v_8x8x8_uint8.raw"), "{halved}");
        assert_eq!(halved, volume_key(&raw_scene(Some(2))));
        assert_eq!(volume_key(&Scene::default()), "none");
    }

    #[test]
    fn the_editor_histogram_is_the_volume_modules() {
        let v =
            crate::volume::synthetic::generate(crate::voxel::FieldKind::Sphere, [12; 3], [1.0; 3])
                .expect("sphere");
        let h = histogram(&v);
        let expected = Histogram::new(&v.voxels, HISTOGRAM_BINS, 0.0, 1.0);
        assert_eq!(h.len(), HISTOGRAM_BINS);
        assert!(
            h.iter()
                .map(|&c| u64::from(c))
                .eq(expected.bins.iter().copied())
        );
        assert_eq!(h.iter().map(|&c| u64::from(c)).sum::<u64>(), 12 * 12 * 12);
    }
}
