//! The volume cache: volumes loaded when first needed, shared as `Arc<Volume>`, kept under a
//! memory budget with least-recently-used eviction.
//!
//! A [`VolumeKey`] names one volume exactly: a file by its canonical path *and* the
//! [`LoadOptions`] it is read with (the same file downsampled is another volume), or a synthetic
//! field by its kind, size and spacing. [`Cache::get_or_load`] blocks until the volume is there;
//! [`Cache::request`] and [`Cache::poll`] are the non-blocking pair a viewer uses: `request`
//! starts a loader thread, `poll` answers at once. A key is never loaded twice at the same time:
//! a second caller waits for the first load to finish.
//!
//! The budget counts voxel bytes ([`Volume::gpu_bytes`]). After each insertion the least recently
//! used volumes are dropped from the cache until the total fits; the volume just inserted is
//! always kept, even alone over budget (the caller asked for it). An evicted volume lives on as
//! long as someone holds its `Arc`; the cache just forgets it. No Vulkan, no scenes: a scene's
//! key is made in [`crate::open`] (`volume_key`, `Cache::load_scene`).

use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};

use crate::error::{Error, Result};
use crate::volume::Volume;
use crate::volume::formats::{self, LoadOptions};
use crate::volume::synthetic::{self, FieldKind};

/// Which volume: a file read with given options, or a synthetic field.
#[derive(Clone, Debug, PartialEq)]
pub enum VolumeKey {
    /// A file. The path is canonical when built with [`VolumeKey::file`].
    File {
        /// The file.
        path: PathBuf,
        /// How it is read.
        options: LoadOptions,
    },
    /// An analytic field (SPEC §1).
    Synthetic {
        /// Which field.
        kind: FieldKind,
        /// Voxel counts.
        n: [u32; 3],
        /// Voxel spacing.
        spacing: [f64; 3],
    },
}

impl VolumeKey {
    /// The key of `path` read with `options`; the path is made canonical so two spellings of one
    /// file share an entry.
    ///
    /// # Errors
    /// [`Error::Io`] when the file does not exist or cannot be resolved.
    pub fn file(path: &Path, options: LoadOptions) -> Result<VolumeKey> {
        let path = std::fs::canonicalize(path).map_err(|e| Error::io(path, e))?;
        Ok(VolumeKey::File { path, options })
    }

    /// Loads or generates the volume: the one loading step there is (the cache calls it on a
    /// miss; [`crate::open::load_scene_volume`] calls it without a cache). A PNG read as one
    /// plain 2D image (no atlas grid in its name or options: a render or a photo passed as a
    /// volume) is refused here, so every way in refuses it.
    ///
    /// # Errors
    /// As [`formats::load`] and [`synthetic::generate`]; [`Error::Volume`] saying how to mark a
    /// real atlas for a plain PNG.
    pub fn load(&self) -> Result<Volume> {
        match self {
            VolumeKey::File { path, options } => {
                let volume = formats::load(path, options)?;
                if volume.info.format.starts_with(formats::PLAIN_PNG) {
                    return Err(Error::volume(
                        path,
                        "is a plain 2D PNG image, not a slice atlas: an atlas's name ends in \
                         _C_R (tile columns and rows, e.g. teapot_16_16.png), or a scene gives \
                         volume.load.atlas_grid",
                    ));
                }
                Ok(volume)
            }
            VolumeKey::Synthetic { kind, n, spacing } => synthetic::generate(*kind, *n, *spacing),
        }
    }
}

/// The function that turns a key into a volume (replaceable for tests).
pub type Loader = dyn Fn(&VolumeKey) -> Result<Volume> + Send + Sync;

/// A shared, thread-safe volume cache. Cloning gives another handle to the same cache.
#[derive(Clone)]
pub struct Cache {
    shared: Arc<Shared>,
}

struct Shared {
    state: Mutex<State>,
    /// Signalled whenever a load finishes (successfully or not).
    loaded: Condvar,
    loader: Box<Loader>,
    budget: u64,
}

#[derive(Default)]
struct State {
    /// Resident volumes.
    entries: Vec<Entry>,
    /// Keys being loaded right now (by some thread).
    loading: Vec<VolumeKey>,
    /// Background loads that failed and have not been polled yet.
    failed: Vec<(VolumeKey, Error)>,
    /// Use counter for the LRU order.
    clock: u64,
    /// How many times the loader ran.
    loads: u64,
    /// How many volumes were evicted.
    evictions: u64,
}

struct Entry {
    key: VolumeKey,
    volume: Arc<Volume>,
    bytes: u64,
    last_used: u64,
}

impl State {
    /// The resident volume for `key`, marked as just used.
    fn touch(&mut self, key: &VolumeKey) -> Option<Arc<Volume>> {
        self.clock += 1;
        let clock = self.clock;
        let entry = self.entries.iter_mut().find(|e| e.key == *key)?;
        entry.last_used = clock;
        Some(entry.volume.clone())
    }

    /// Inserts a freshly loaded volume and evicts down to `budget`.
    fn insert(&mut self, key: VolumeKey, volume: Arc<Volume>, budget: u64) {
        self.clock += 1;
        self.entries.push(Entry {
            key,
            bytes: volume.gpu_bytes(),
            volume,
            last_used: self.clock,
        });
        while self.entries.len() > 1 && self.resident_bytes() > budget {
            // The newest entry has the highest clock, so it is never the one chosen.
            let oldest = self
                .entries
                .iter()
                .enumerate()
                .min_by_key(|(_, e)| e.last_used)
                .map(|(i, _)| i);
            if let Some(i) = oldest {
                self.entries.swap_remove(i);
                self.evictions += 1;
            }
        }
    }

    fn resident_bytes(&self) -> u64 {
        self.entries.iter().map(|e| e.bytes).sum()
    }
}

/// Counters for tests and `vkvol info`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CacheStats {
    /// Volumes resident now.
    pub resident: usize,
    /// Their voxel bytes.
    pub resident_bytes: u64,
    /// Loader invocations so far.
    pub loads: u64,
    /// Evictions so far.
    pub evictions: u64,
}

impl Cache {
    /// A cache that keeps at most `budget` voxel bytes, loading with [`VolumeKey::load`].
    pub fn new(budget: u64) -> Cache {
        Cache::with_loader(budget, Box::new(VolumeKey::load))
    }

    /// A cache with its own loader (tests count invocations or inject failures this way).
    pub fn with_loader(budget: u64, loader: Box<Loader>) -> Cache {
        Cache {
            shared: Arc::new(Shared {
                state: Mutex::new(State::default()),
                loaded: Condvar::new(),
                loader,
                budget,
            }),
        }
    }

    /// The memory budget in bytes.
    pub fn budget(&self) -> u64 {
        self.shared.budget
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        // A loader that panicked poisons nothing we rely on: the state is updated only after
        // the loader returns.
        self.shared.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The volume for `key`, loaded now (in this thread) if it is not resident. When another
    /// thread is already loading it, waits for that load instead of starting a second one.
    ///
    /// # Errors
    /// Whatever the loader returns. A failure is not cached: the next call tries again.
    pub fn get_or_load(&self, key: &VolumeKey) -> Result<Arc<Volume>> {
        let mut state = self.lock();
        loop {
            if let Some(v) = state.touch(key) {
                return Ok(v);
            }
            if !state.loading.contains(key) {
                break;
            }
            state = self
                .shared
                .loaded
                .wait(state)
                .unwrap_or_else(|e| e.into_inner());
            // A background failure for this key is answered here too (and consumed).
            if let Some(i) = state.failed.iter().position(|(k, _)| k == key) {
                return Err(state.failed.swap_remove(i).1);
            }
        }
        state.loading.push(key.clone());
        drop(state);
        self.load_and_insert(key)
    }

    /// Runs the loader for `key` (which the caller has put in `loading`) and publishes the result.
    fn load_and_insert(&self, key: &VolumeKey) -> Result<Arc<Volume>> {
        let result = (self.shared.loader)(key).map(Arc::new);
        let mut state = self.lock();
        state.loads += 1;
        state.loading.retain(|k| k != key);
        if let Ok(v) = &result {
            state.insert(key.clone(), v.clone(), self.shared.budget);
        }
        drop(state);
        self.shared.loaded.notify_all();
        result
    }

    /// Starts loading `key` on a background thread unless it is resident or already loading.
    /// Returns at once; [`Cache::poll`] tells when it is there.
    pub fn request(&self, key: &VolumeKey) {
        let mut state = self.lock();
        if state.touch(key).is_some() || state.loading.contains(key) {
            return;
        }
        state.failed.retain(|(k, _)| k != key);
        state.loading.push(key.clone());
        drop(state);
        let cache = self.clone();
        let key = key.clone();
        std::thread::spawn(move || {
            if let Err(e) = cache.load_and_insert(&key) {
                cache.lock().failed.push((key, e));
                cache.shared.loaded.notify_all();
            }
        });
    }

    /// Never blocks: `Some(Ok(volume))` when resident (and marks it used), `Some(Err(e))` once
    /// for a background load that failed (the error is handed over; a later `request` retries),
    /// `None` while loading or when never requested.
    pub fn poll(&self, key: &VolumeKey) -> Option<Result<Arc<Volume>>> {
        let mut state = self.lock();
        if let Some(v) = state.touch(key) {
            return Some(Ok(v));
        }
        let i = state.failed.iter().position(|(k, _)| k == key)?;
        Some(Err(state.failed.swap_remove(i).1))
    }

    /// True while some thread loads `key`.
    pub fn is_loading(&self, key: &VolumeKey) -> bool {
        self.lock().loading.contains(key)
    }

    /// Counters: resident volumes and bytes, loads and evictions so far.
    pub fn stats(&self) -> CacheStats {
        let state = self.lock();
        CacheStats {
            resident: state.entries.len(),
            resident_bytes: state.resident_bytes(),
            loads: state.loads,
            evictions: state.evictions,
        }
    }

    /// True when `key` is resident (does not change the LRU order).
    pub fn contains(&self, key: &VolumeKey) -> bool {
        self.lock().entries.iter().any(|e| e.key == *key)
    }

    /// Drops every resident volume.
    pub fn clear(&self) {
        self.lock().entries.clear();
    }
}

impl std::fmt::Debug for Cache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cache")
            .field("budget", &self.shared.budget)
            .field("stats", &self.stats())
            .finish()
    }
}
