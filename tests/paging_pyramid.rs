//! The level pyramid (SPEC §8, issue 26): built levels equal `halve` of the whole level, the
//! disk cache is reused and a bad entry rebuilt, per-brick ranges cover their apron, the host
//! budget is held (peak RSS of a child process), and bad budgets or cache folders are clear
//! errors. CPU only.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};

use vkvol::volume::bricks::{BrickSource, MemoryPyramid, MemorySource, Precision, Region};
use vkvol::volume::pyramid::{LevelOrigin, Pyramid, PyramidDesc, PyramidOptions};
use vkvol::volume::sources::FieldSource;
use vkvol::volume::synthetic::{self, FieldKind};
use vkvol::volume::{SourceInfo, Volume, Voxels};

fn temp_dir(tag: &str) -> PathBuf {
    static N: AtomicU32 = AtomicU32::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("vkvol-pyramid-{}-{tag}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A volume with structure everywhere, odd sides (so edge voxels average fewer than 8).
fn volume(dims: [u32; 3], wide: bool) -> Arc<Volume> {
    let v = synthetic::generate(FieldKind::MarschnerLobb, dims, [1.0; 3]).unwrap();
    if wide {
        return Arc::new(v);
    }
    let Voxels::U16(d) = &v.voxels else {
        unreachable!()
    };
    let bytes = d.iter().map(|x| (x >> 8) as u8).collect();
    Arc::new(Volume::new("u8", dims, [1.0; 3], Voxels::U8(bytes), v.info.clone()).unwrap())
}

fn options(dir: &Path, host_budget: u64) -> PyramidOptions {
    PyramidOptions {
        cache_dir: dir.to_path_buf(),
        host_budget,
    }
}

/// Opens a pyramid and counts the bricks it reported building.
fn open(source: Arc<dyn BrickSource>, id: &str, o: &PyramidOptions) -> (Pyramid, usize) {
    let mut building = 0;
    let p = Pyramid::open(source, id, o, &mut |_, _, what| {
        if what.starts_with("building") {
            building += 1;
        }
    })
    .unwrap();
    (p, building)
}

/// A budget small enough that levels are built in 8³ bricks (many brick borders).
const SMALL: u64 = 200_000;

#[test]
fn built_levels_equal_halve_of_the_whole_level() {
    for wide in [false, true] {
        let dir = temp_dir("halve");
        let v = volume([77, 45, 37], wide);
        let whole = MemoryPyramid::new("whole", v.clone());
        let (p, _) = open(
            Arc::new(MemorySource::new("m", v)),
            "halve",
            &options(&dir, SMALL),
        );
        let dims: Vec<[u32; 3]> = p.levels().to_vec();
        assert_eq!(dims, whole.levels(), "levels");
        assert_eq!(dims.len(), 3);
        for l in 0..dims.len() as u32 {
            let built = p.level_volume(l).unwrap();
            let expect = whole.level(l as usize).unwrap();
            assert!(
                built.voxels == expect.voxels,
                "level {l} (wide {wide}) differs from halve"
            );
        }
        // Reads of a built level clamp at its borders as every source does.
        let r = Region {
            level: 2,
            origin: [-2, 5, 7],
            size: [30, 3, 4],
        };
        let (mut a, mut b) = (Voxels::U8(vec![]), Voxels::U8(vec![]));
        p.read_region(&r, &mut a).unwrap();
        whole.read_region(&r, &mut b).unwrap();
        assert!(a == b);
    }
}

#[test]
fn desc_lists_levels_without_building_them() {
    let source = FieldSource::new(FieldKind::Sphere, [4096, 4096, 2048], [1.0; 3]).unwrap();
    let d = PyramidDesc::of(&source);
    assert_eq!(d.levels.len(), 8);
    assert_eq!(d.levels[0].bytes, 4096 * 4096 * 2048 * 2);
    assert_eq!(d.coarsest().dims, [32, 32, 16]);
    assert!(d.levels.iter().all(|l| l.origin == LevelOrigin::Source));
    let file_like = MemorySource::new("m", volume([100, 40, 40], true));
    let d = PyramidDesc::of(&file_like);
    let origins: Vec<_> = d.levels.iter().map(|l| l.origin).collect();
    assert_eq!(
        origins,
        [LevelOrigin::Source, LevelOrigin::Built, LevelOrigin::Built]
    );
    assert_eq!(d.built_bytes(), (50 * 20 * 20 + 25 * 10 * 10) * 2);
}

#[test]
fn the_cache_is_reused_and_a_bad_entry_rebuilt() {
    let dir = temp_dir("reuse");
    let v = volume([70, 66, 40], true);
    let whole = MemoryPyramid::new("whole", v.clone());
    let source: Arc<dyn BrickSource> = Arc::new(MemorySource::new("m", v));
    let o = options(&dir, SMALL);
    let (p, built) = open(source.clone(), "reuse", &o);
    assert!(built > 0 && p.notes().is_empty());
    drop(p);
    let (p, built) = open(source.clone(), "reuse", &o);
    assert_eq!(built, 0, "the second open rebuilt levels");
    assert!(p.notes().is_empty(), "{:?}", p.notes());
    drop(p);
    let files: Vec<PathBuf> = std::fs::read_dir(dir.join("pyramid"))
        .unwrap()
        .flat_map(|e| std::fs::read_dir(e.unwrap().path()).unwrap())
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "vkl"))
        .collect();
    assert_eq!(files.len(), 2, "{files:?}");
    let level1 = files.iter().find(|p| p.ends_with("level-1.vkl")).unwrap();
    // One voxel byte flipped: the hash disagrees, the level is rebuilt and right again.
    let mut bytes = std::fs::read(level1).unwrap();
    bytes[1000] ^= 0x40;
    std::fs::write(level1, &bytes).unwrap();
    let (p, built) = open(source.clone(), "reuse", &o);
    assert!(built > 0, "a corrupt entry was trusted");
    assert!(
        p.notes().iter().any(|n| n.contains("corrupt")),
        "{:?}",
        p.notes()
    );
    assert!(p.level_volume(1).unwrap().voxels == whole.level(1).unwrap().voxels);
    drop(p);
    // Truncated: rebuilt too.
    let f = std::fs::OpenOptions::new()
        .write(true)
        .open(level1)
        .unwrap();
    f.set_len(500).unwrap();
    let (p, built) = open(source.clone(), "reuse", &o);
    assert!(
        built > 0 && p.notes().iter().any(|n| n.contains("500 bytes")),
        "{:?}",
        p.notes()
    );
    assert!(p.level_volume(2).unwrap().voxels == whole.level(2).unwrap().voxels);
    // Another source identity gets its own entry, not this one.
    let (_, built) = open(source, "another", &o);
    assert!(built > 0);
}

#[test]
fn ranges_cover_each_brick_and_its_apron() {
    let dir = temp_dir("ranges");
    let v = volume([50, 37, 20], true);
    let (p, _) = open(
        Arc::new(MemorySource::new("m", v)),
        "ranges",
        &options(&dir, SMALL),
    );
    for (level, side) in [(0u32, 16u32), (1, 16), (0, 7)] {
        let lv = p.level_volume(level).unwrap();
        let Voxels::U16(d) = &lv.voxels else {
            unreachable!()
        };
        let n = lv.dims;
        let g = n.map(|x| x.div_ceil(side));
        let ranges = p.ranges(level, side).unwrap();
        assert_eq!(ranges.len(), g.iter().product::<u32>() as usize);
        for bz in 0..g[2] {
            for by in 0..g[1] {
                for bx in 0..g[0] {
                    let b = [bx, by, bz];
                    let span = |a: usize| {
                        (b[a] * side).saturating_sub(1)..=((b[a] + 1) * side + 1).min(n[a] - 1)
                    };
                    let (mut lo, mut hi) = (u16::MAX, 0);
                    for z in span(2) {
                        for y in span(1) {
                            for x in span(0) {
                                let v = d[(x + n[0] * (y + n[1] * z)) as usize];
                                lo = lo.min(v);
                                hi = hi.max(v);
                            }
                        }
                    }
                    let i = (bx + g[0] * (by + g[1] * bz)) as usize;
                    assert_eq!(ranges[i], [lo, hi], "level {level} side {side} brick {b:?}");
                    assert_eq!(p.brick_range(level, side, b).unwrap(), [lo, hi]);
                }
            }
        }
    }
    assert!(p.ranges(9, 16).is_err());
    assert!(
        p.brick_range(0, 16, [4, 0, 0]).is_err(),
        "brick past the level"
    );
}

#[test]
fn bad_budgets_and_cache_folders_are_clear_errors() {
    let dir = temp_dir("bad");
    let source: Arc<dyn BrickSource> = Arc::new(MemorySource::new("m", volume([64, 64, 64], true)));
    let fail = |o: &PyramidOptions| {
        Pyramid::open(source.clone(), "bad", o, &mut |_, _, _| {})
            .err()
            .unwrap()
            .to_string()
    };
    let e = fail(&options(&dir, 1000));
    assert!(
        e.contains("coarsest level") && e.contains("--host-budget"),
        "{e}"
    );
    let e = fail(&options(&dir, 80_000));
    assert!(
        e.contains("one brick") && e.contains("--host-budget"),
        "{e}"
    );
    // A folder below a plain file cannot be made, even by root.
    let file = dir.join("plain");
    std::fs::write(&file, b"x").unwrap();
    let e = fail(&options(&file.join("cache"), SMALL));
    assert!(e.contains("--cache-dir") && e.contains("plain"), "{e}");
    // A source that holds every level never touches the cache folder.
    let field = Arc::new(FieldSource::new(FieldKind::Sphere, [64; 3], [1.0; 3]).unwrap());
    assert!(
        Pyramid::open(
            field,
            "f",
            &options(&file.join("cache"), SMALL),
            &mut |_, _, _| {}
        )
        .is_ok()
    );
}

/// Level 0 of a field only, as a file would be: the pyramid must build the rest.
struct LevelZero(FieldSource, [[u32; 3]; 1]);

impl BrickSource for LevelZero {
    fn name(&self) -> &str {
        "level zero"
    }
    fn spacing(&self) -> [f64; 3] {
        [1.0; 3]
    }
    fn precision(&self) -> Precision {
        Precision::U16
    }
    fn levels(&self) -> &[[u32; 3]] {
        &self.1
    }
    fn info(&self) -> &SourceInfo {
        self.0.info()
    }
    fn read_region(&self, region: &Region, out: &mut Voxels) -> vkvol::Result<()> {
        assert_eq!(region.level, 0);
        self.0.read_region(region, out)
    }
}

/// The host budget of the RSS test, and what the process may hold beyond it (the test
/// binary, its threads and allocator slack).
const RSS_BUDGET: u64 = 16 << 20;
const RSS_OVERHEAD: u64 = 40 << 20;

#[test]
fn building_holds_the_host_budget() {
    if let Some(dir) = std::env::var_os("VKVOL_PYRAMID_RSS_CHILD") {
        // The child: build every level of a 113 MiB source under a 16 MiB budget.
        let n = 384;
        let source = LevelZero(
            FieldSource::new(FieldKind::MarschnerLobb, [n; 3], [1.0; 3]).unwrap(),
            [[n; 3]],
        );
        let p = Pyramid::open(
            Arc::new(source),
            "rss",
            &options(Path::new(&dir), RSS_BUDGET),
            &mut |_, _, _| {},
        )
        .unwrap();
        assert_eq!(p.levels().len(), 5);
        let status = std::fs::read_to_string("/proc/self/status").unwrap();
        let hwm = status.lines().find(|l| l.starts_with("VmHWM:")).unwrap();
        println!("RSS-CHILD {hwm}");
        return;
    }
    let dir = temp_dir("rss");
    let out = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "building_holds_the_host_budget",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("VKVOL_PYRAMID_RSS_CHILD", &dir)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "child failed: {text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let kib: u64 = text
        .lines()
        .find_map(|l| l.split("RSS-CHILD VmHWM:").nth(1))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or_else(|| panic!("no VmHWM in the child's output: {text}"));
    let source_bytes = 384u64.pow(3) * 2;
    println!(
        "peak RSS {} MiB building the levels of a {} MiB source under a {} MiB budget",
        kib >> 10,
        source_bytes >> 20,
        RSS_BUDGET >> 20
    );
    assert!(
        kib * 1024 <= RSS_BUDGET + RSS_OVERHEAD,
        "peak RSS {kib} KiB over budget + overhead"
    );
}
