//! Volumes load on a background thread so no frame blocks: a thread per request and a channel
//! back; the event loop is woken when a result arrives. The loading itself is the one function
//! [`load_volume`], so it can switch to the shared volume cache (`src/volume/cache.rs`) later.

use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender, channel};

use crate::error::Result;
use crate::scene::Scene;
use crate::volume::Volume;

/// Histogram bins shown behind the transfer-function editor.
pub const HISTOGRAM_BINS: usize = 128;

/// Loads (or generates) the volume a scene names. The one place the viewer loads voxels.
///
/// # Errors
/// As [`crate::load_scene_volume`].
pub fn load_volume(scene: &Scene) -> Result<Volume> {
    crate::load_scene_volume(scene)
}

/// What identifies a scene's volume: two scenes with the same key share the loaded voxels.
pub fn volume_key(scene: &Scene) -> String {
    match (&scene.volume.synthetic, scene.volume_path()) {
        (Some(s), _) => format!(
            "synthetic {:?} {:?} {:?}",
            s.kind,
            s.n.get(),
            s.spacing.get()
        ),
        (None, Some(p)) => format!("file {}", p.display()),
        (None, None) => "none".into(),
    }
}

/// A finished load.
pub struct Loaded {
    /// The request's number (only the newest request's result is used).
    pub id: u64,
    /// The key of the volume that was asked for.
    pub key: String,
    /// The volume and the histogram of its normalized values, or why it failed.
    pub result: Result<(Volume, Vec<u32>)>,
}

/// Background loads.
pub struct Loader {
    tx: Sender<Loaded>,
    rx: Receiver<Loaded>,
    wake: Arc<dyn Fn() + Send + Sync>,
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
        let (tx, scene, wake) = (self.tx.clone(), scene.clone(), self.wake.clone());
        std::thread::spawn(move || {
            let result = load_volume(&scene).map(|v| {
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

/// Counts of the normalized voxel values in [`HISTOGRAM_BINS`] bins over [0, 1].
pub fn histogram(volume: &Volume) -> Vec<u32> {
    let mut bins = vec![0u32; HISTOGRAM_BINS];
    let n = volume.voxels.len();
    // A stride keeps this quick on large volumes; a million samples give a smooth histogram.
    let stride = (n / 1_000_000).max(1);
    for i in (0..n).step_by(stride) {
        let v = volume.voxels.normalized(i);
        let b = ((v * HISTOGRAM_BINS as f64) as usize).min(HISTOGRAM_BINS - 1);
        bins[b] = bins[b].saturating_add(1);
    }
    bins
}
