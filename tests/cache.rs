//! The volume cache without a GPU: one load per key, eviction by budget in LRU order, reload
//! after eviction, and the background path (`request` + `poll`).

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use vkvol::Error;
use vkvol::volume::Volume;
use vkvol::volume::cache::{Cache, VolumeKey};
use vkvol::volume::formats::{self, LoadOptions};
use vkvol::volume::synthetic::FieldKind;

/// A synthetic sphere of `n^3` 16-bit voxels (`2 n^3` bytes).
fn sphere(n: u32) -> VolumeKey {
    VolumeKey::Synthetic {
        kind: FieldKind::Sphere,
        n: [n; 3],
        spacing: [1.0; 3],
    }
}

/// A cache over the real loader that counts its invocations.
fn counting_cache(budget: u64) -> (Cache, Arc<AtomicUsize>) {
    let count = Arc::new(AtomicUsize::new(0));
    let c = count.clone();
    let cache = Cache::with_loader(
        budget,
        Box::new(move |key: &VolumeKey| -> vkvol::Result<Volume> {
            c.fetch_add(1, Ordering::SeqCst);
            key.load()
        }),
    );
    (cache, count)
}

#[test]
fn loads_once_and_returns_the_same_arc() {
    let (cache, count) = counting_cache(1 << 30);
    let a = cache.get_or_load(&sphere(8)).unwrap();
    let b = cache.get_or_load(&sphere(8)).unwrap();
    assert!(Arc::ptr_eq(&a, &b));
    assert_eq!(count.load(Ordering::SeqCst), 1);
    assert_eq!(cache.stats().loads, 1);
    // Another size is another volume.
    let c = cache.get_or_load(&sphere(9)).unwrap();
    assert!(!Arc::ptr_eq(&a, &c));
    assert_eq!(count.load(Ordering::SeqCst), 2);
}

#[test]
fn evicts_least_recently_used_by_budget_and_reloads() {
    // Each 16^3 sphere is 8192 bytes; the budget holds two.
    let (cache, count) = counting_cache(2 * 8192);
    let a = sphere(16);
    let b = VolumeKey::Synthetic {
        kind: FieldKind::MarschnerLobb,
        n: [16; 3],
        spacing: [1.0; 3],
    };
    let c = VolumeKey::Synthetic {
        kind: FieldKind::Sphere,
        n: [16; 3],
        spacing: [1.0, 1.0, 2.0],
    };
    let first_a = cache.get_or_load(&a).unwrap();
    cache.get_or_load(&b).unwrap();
    cache.get_or_load(&a).unwrap(); // a is now more recent than b
    cache.get_or_load(&c).unwrap(); // over budget: b goes
    let s = cache.stats();
    assert_eq!((s.resident, s.resident_bytes, s.evictions), (2, 16384, 1));
    assert!(cache.contains(&a) && cache.contains(&c) && !cache.contains(&b));
    assert_eq!(count.load(Ordering::SeqCst), 3);
    // b comes back by loading again; a is evicted now (least recently used).
    cache.get_or_load(&b).unwrap();
    assert_eq!(count.load(Ordering::SeqCst), 4);
    assert!(!cache.contains(&a));
    // The evicted volume lives on for whoever holds it, and a new load is a new Arc.
    let second_a = cache.get_or_load(&a).unwrap();
    assert_eq!(count.load(Ordering::SeqCst), 5);
    assert!(!Arc::ptr_eq(&first_a, &second_a));
    assert_eq!(first_a.voxels, second_a.voxels);
}

#[test]
fn a_volume_over_budget_is_kept_alone() {
    let (cache, _) = counting_cache(100);
    cache.get_or_load(&sphere(8)).unwrap();
    cache.get_or_load(&sphere(9)).unwrap();
    let s = cache.stats();
    assert_eq!((s.resident, s.evictions), (1, 1));
    assert!(cache.contains(&sphere(9)));
}

/// Polls until `key` answers, failing after 30 s.
fn wait_for(cache: &Cache, key: &VolumeKey) -> vkvol::Result<Arc<Volume>> {
    let start = Instant::now();
    loop {
        if let Some(r) = cache.poll(key) {
            return r;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "background load never delivered"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn background_requests_deliver_without_blocking() {
    let gate = Arc::new(std::sync::Barrier::new(2));
    let g = gate.clone();
    let count = Arc::new(AtomicUsize::new(0));
    let c = count.clone();
    // The loader waits at the barrier, so the test can see the pending state.
    let cache = Cache::with_loader(
        1 << 30,
        Box::new(move |key: &VolumeKey| {
            c.fetch_add(1, Ordering::SeqCst);
            g.wait();
            key.load()
        }),
    );
    let key = sphere(12);
    assert!(cache.poll(&key).is_none(), "never requested: nothing");
    cache.request(&key);
    cache.request(&key); // a second request while loading starts nothing
    assert!(
        cache.poll(&key).is_none(),
        "still loading: no answer, no block"
    );
    assert!(cache.is_loading(&key));
    gate.wait();
    let v = wait_for(&cache, &key).unwrap();
    assert_eq!(v.dims, [12; 3]);
    assert_eq!(count.load(Ordering::SeqCst), 1);
    // Resident now: get_or_load returns the same Arc without loading.
    assert!(Arc::ptr_eq(&v, &cache.get_or_load(&key).unwrap()));
    assert_eq!(count.load(Ordering::SeqCst), 1);
}

#[test]
fn background_failures_are_reported_once() {
    let cache = Cache::with_loader(
        1 << 20,
        Box::new(|_: &VolumeKey| Err(Error::volume("nowhere.raw", "injected failure"))),
    );
    let key = sphere(4);
    cache.request(&key);
    let e = wait_for(&cache, &key).unwrap_err().to_string();
    assert!(e.contains("injected failure"), "{e}");
    assert!(cache.poll(&key).is_none(), "the error is handed over once");
}

#[test]
fn concurrent_get_or_load_loads_once() {
    let (cache, count) = counting_cache(1 << 30);
    let key = sphere(40);
    let handles: Vec<_> = (0..4)
        .map(|_| {
            let (cache, key) = (cache.clone(), key.clone());
            std::thread::spawn(move || cache.get_or_load(&key).unwrap())
        })
        .collect();
    let vols: Vec<_> = handles.into_iter().map(|h| h.join().unwrap()).collect();
    assert!(vols.iter().all(|v| Arc::ptr_eq(v, &vols[0])));
    assert_eq!(count.load(Ordering::SeqCst), 1);
}

#[test]
fn file_keys_are_canonical_and_include_the_options() {
    let dir = std::env::temp_dir().join(format!("vkvol-cache-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let volume = key_volume();
    let path = dir.join("v.nrrd");
    formats::save(&volume, &path).unwrap();
    let (cache, count) = counting_cache(1 << 30);
    let plain = VolumeKey::file(&path, LoadOptions::default()).unwrap();
    let dotted = VolumeKey::file(&dir.join(".").join("v.nrrd"), LoadOptions::default()).unwrap();
    assert_eq!(plain, dotted, "two spellings of one file are one key");
    let a = cache.get_or_load(&plain).unwrap();
    assert!(Arc::ptr_eq(&a, &cache.get_or_load(&dotted).unwrap()));
    let halved = VolumeKey::file(
        &path,
        LoadOptions {
            downsample: 2,
            ..Default::default()
        },
    )
    .unwrap();
    let b = cache.get_or_load(&halved).unwrap();
    assert_eq!((a.dims, b.dims), ([4, 4, 4], [2, 2, 2]));
    assert_eq!(count.load(Ordering::SeqCst), 2);
    assert!(VolumeKey::file(&dir.join("missing.nrrd"), LoadOptions::default()).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

fn key_volume() -> Volume {
    vkvol::volume::synthetic::generate(FieldKind::Sphere, [4; 3], [1.0; 3]).unwrap()
}

#[test]
fn scenes_load_through_the_cache() {
    let scene = vkvol::scene::Scene::from_json(
        r#"{"volume": {"synthetic": {"kind": "sphere", "n": 6}}}"#,
        ".".into(),
    )
    .unwrap();
    let (cache, count) = counting_cache(1 << 30);
    let a = cache.load_scene(&scene).unwrap();
    let b = cache.load_scene(&scene).unwrap();
    assert!(Arc::ptr_eq(&a, &b));
    assert_eq!(count.load(Ordering::SeqCst), 1);
    assert_eq!(
        a.voxels,
        vkvol::load_scene_volume(&scene).unwrap().voxels,
        "the cache and the direct path give the same volume"
    );
}
