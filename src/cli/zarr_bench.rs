//! `vkvol zarr-bench LOCATION`: OME-Zarr read throughput. Reads every `--brick`³ brick of
//! level 0 through a fresh [`ZarrSource`] (cold chunk cache) with 1 and 2 threads (or
//! `--threads`), and prints MB/s of decoded voxels and bricks/s, from the folder and, with
//! `--serve`, from a loopback HTTP server this command starts on 127.0.0.1 for the run (Range
//! requests, one thread per connection, stopped when the run ends). The figures are printed
//! side by side from one run.
//!
//! Beside wall-clock MB/s it prints the process's CPU seconds for each read (user + system,
//! the loopback server's threads included) and MB decoded per CPU-second, which does not
//! depend on what else the machine runs. A last row, `zstd alone`, times only the codec: every
//! level-0 chunk's stored bytes are read first (untimed), then decoded on one thread into one
//! reused buffer with one reused context, timed by that thread's CPU clock.

use std::io::{Read, Seek, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use rayon::prelude::*;

use vkvol::volume::Voxels;
use vkvol::volume::bricks::{BrickSource, Region};
use vkvol::volume::zarr::http::{HttpOptions, HttpStore};
use vkvol::volume::zarr::store::FileStore;
use vkvol::volume::zarr::{Pick, ZarrSource};

/// Arguments of `vkvol zarr-bench`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// An OME-Zarr folder (e.g. written by `vkvol convert`).
    location: PathBuf,
    /// Brick side in voxels.
    #[arg(long, default_value_t = 64)]
    brick: u32,
    /// Thread counts to measure, comma-separated.
    #[arg(long, default_value = "1,2")]
    threads: String,
    /// Also read through a loopback HTTP server serving the folder.
    #[arg(long)]
    serve: bool,
    /// Instead of the read rows: render this scene's camera, transfer function and render
    /// settings over the image (its volume replaced by LOCATION), paged, from the folder and
    /// (with `--serve`) from the loopback server; prints the time to the first image (one
    /// streaming pass over what the upload made resident) and to the exact image, and writes
    /// the exact images as `render-disk.png` and `render-http.png` in `--out-dir`.
    #[arg(long, value_name = "SCENE")]
    render: Option<PathBuf>,
    /// Where `--render` writes its images.
    #[arg(long, value_name = "DIR", default_value = ".")]
    out_dir: PathBuf,
    /// Only serve the folder on 127.0.0.1 for this many seconds (at most 3600), printing its
    /// URL: for `vkvol render URL` or a scene naming it.
    #[arg(long, value_name = "SECONDS")]
    serve_for: Option<u64>,
    /// `--render`: MiB of GPU memory for the brick pool and the rays.
    #[arg(long, value_name = "MiB", default_value_t = 512)]
    gpu_budget: u64,
}

/// Runs `vkvol zarr-bench`.
pub fn run(args: Args) -> Result<()> {
    if !args.location.is_dir() {
        bail!("{}: not an OME-Zarr folder", args.location.display());
    }
    if !(8..=512).contains(&args.brick) {
        bail!("--brick {}: use 8 to 512", args.brick);
    }
    let threads: Vec<usize> = args
        .threads
        .split(',')
        .map(|t| {
            t.trim()
                .parse::<usize>()
                .ok()
                .filter(|&n| (1..=64).contains(&n))
        })
        .collect::<Option<_>>()
        .context("--threads: comma-separated counts in [1, 64]")?;
    if let Some(seconds) = args.serve_for {
        if !(1..=3600).contains(&seconds) {
            bail!("--serve-for {seconds}: use 1 to 3600 seconds");
        }
        let server = Server::start(args.location.clone())?;
        println!(
            "serving {} at {} for {seconds} s",
            args.location.display(),
            server.url
        );
        std::thread::sleep(Duration::from_secs(seconds));
        let (requests, bytes) = server.served();
        println!("served {requests} requests, {:.1} MB", bytes as f64 / 1e6);
        return Ok(());
    }
    let server = if args.serve {
        Some(Server::start(args.location.clone())?)
    } else {
        None
    };
    if let Some(scene) = &args.render {
        return render(&args, scene, server.as_ref());
    }
    println!("store,threads,bricks,seconds,MB/s decoded,bricks/s,CPU s,MB per CPU-s");
    for &n in &threads {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build()?;
        let disk = Arc::new(FileStore::new(args.location.clone()));
        measure("disk", n, &pool, disk, args.brick)?;
        if let Some(s) = &server {
            let store = HttpStore::new(&s.url, HttpOptions::default());
            measure("http", n, &pool, Arc::new(store), args.brick)?;
        }
    }
    codec_alone(&args.location)
}

/// `--render`: the scene over the folder and over the server, timed, images written.
fn render(args: &Args, scene_path: &Path, server: Option<&Server>) -> Result<()> {
    use vkvol::render::{OutputFormat, PAGED_BYTES_PER_PIXEL, PagedMode, PoolBudget, Renderer};
    let mut scene = super::load_scene(scene_path)?;
    scene.volume.synthetic = None;
    scene.volume.load = None;
    let frame_bytes =
        u64::from(scene.camera.width) * u64::from(scene.camera.height) * PAGED_BYTES_PER_PIXEL;
    let total = args.gpu_budget << 20;
    if frame_bytes >= total {
        bail!(
            "--gpu-budget {}: too small for the rays of the image",
            args.gpu_budget
        );
    }
    let mut stores: Vec<(&str, Arc<dyn vkvol::volume::zarr::store::Store>)> =
        vec![("disk", Arc::new(FileStore::new(args.location.clone())))];
    if let Some(s) = server {
        stores.push((
            "http",
            Arc::new(HttpStore::new(&s.url, HttpOptions::default())),
        ));
    }
    println!(
        "store,upload s,first image s,complete s,passes,bricks loaded,requests,MB served,CPU s,image"
    );
    let device = vkvol::vk::Device::new(&vkvol::vk::DeviceDesc::default())?;
    for (what, store) in stores {
        let (requests0, bytes0) = server.map_or((0, 0), Server::served);
        let cpu0 = process_cpu();
        let started = Instant::now();
        let source: Arc<dyn BrickSource> = Arc::new(ZarrSource::open(store, &Pick::default())?);
        let mut renderer = Renderer::new(&device)?;
        renderer.upload_paged(
            source,
            PoolBudget {
                gpu_bytes: total - frame_bytes,
            },
        )?;
        let upload = started.elapsed().as_secs_f64();
        let format = OutputFormat::Rgba8;
        renderer.render_paged(&scene, format, PagedMode::Streaming { upload_bricks: 0 })?;
        let first = started.elapsed().as_secs_f64();
        let exact = renderer.render_paged(
            &scene,
            format,
            PagedMode::Exact {
                max_passes: 1_000_000,
            },
        )?;
        let complete = started.elapsed().as_secs_f64();
        let cpu = process_cpu() - cpu0;
        let image = args.out_dir.join(format!("render-{what}.png"));
        vkvol::output::save_frame(&exact.rendered.frame, &image, &Default::default())?;
        let loaded = renderer.paged_stats().map_or(0, |s| s.bricks_loaded);
        let (requests, bytes) = match (what, server) {
            ("http", Some(s)) => {
                let (r, b) = s.served();
                (
                    (r - requests0).to_string(),
                    format!("{:.1}", (b - bytes0) as f64 / 1e6),
                )
            }
            _ => ("-".into(), "-".into()),
        };
        println!(
            "{what},{upload:.3},{first:.3},{complete:.3},{},{loaded},{requests},{bytes},{cpu:.2},{}",
            exact.passes + 1,
            image.display()
        );
    }
    drop(device);
    Ok(())
}

/// CPU seconds (user + system) this process has used so far, all its threads together.
fn process_cpu() -> f64 {
    // SAFETY: getrusage fills the struct it is given; a zeroed rusage is a valid value.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `u` is a valid, writable rusage.
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return f64::NAN;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}

/// CPU seconds the calling thread has used so far.
fn thread_cpu() -> f64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `t` is a valid, writable timespec.
    if unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) } != 0 {
        return f64::NAN;
    }
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

/// Chunks whose stored bytes are held at once by [`codec_alone`].
const CODEC_BATCH: usize = 64;

/// The `zstd alone` row: level 0's chunks decoded by the codec only, on one thread.
fn codec_alone(location: &Path) -> Result<()> {
    let source = ZarrSource::open(
        Arc::new(FileStore::new(location.to_path_buf())),
        &Pick::default(),
    )?;
    let l = &source.level_arrays()[0];
    let chain = match &l.meta.chain.shard {
        Some(s) => &s.chain,
        None => &l.meta.chain,
    };
    let zstd_only = matches!(
        chain.compressors.as_slice(),
        [vkvol::volume::zarr::metadata::Compressor::Zstd(_)]
    );
    if !zstd_only {
        println!(
            "zstd alone: skipped (level 0's codecs are {:?}, not zstd alone)",
            chain.compressors
        );
        return Ok(());
    }
    let grid = source.grid(0);
    let all: Vec<[u64; 3]> = (0..grid[2])
        .flat_map(|z| (0..grid[1]).flat_map(move |y| (0..grid[0]).map(move |x| [x, y, z])))
        .collect();
    let mut z = zstd::bulk::Decompressor::new()?;
    let mut out = Vec::new();
    let (mut cpu, mut decoded, mut stored, mut count) = (0.0, 0usize, 0usize, 0usize);
    for batch in all.chunks(CODEC_BATCH) {
        let held: Vec<(Vec<u8>, usize)> = batch
            .iter()
            .map(|g| source.encoded_chunk(0, *g))
            .collect::<vkvol::error::Result<Vec<_>>>()?
            .into_iter()
            .flatten()
            .collect();
        let t0 = thread_cpu();
        for (bytes, size) in &held {
            out.resize(*size, 0);
            let n = z
                .decompress_to_buffer(bytes, &mut out[..])
                .context("zstd alone: a chunk does not decode")?;
            decoded += n;
            stored += bytes.len();
        }
        cpu += thread_cpu() - t0;
        count += held.len();
    }
    println!(
        "zstd alone,1,{count} chunks,{cpu:.3} CPU s,{:.1} MB per CPU-s,ratio {:.2}",
        decoded as f64 / cpu / 1e6,
        decoded as f64 / stored.max(1) as f64
    );
    Ok(())
}

fn measure(
    what: &str,
    n: usize,
    pool: &rayon::ThreadPool,
    store: Arc<dyn vkvol::volume::zarr::store::Store>,
    brick: u32,
) -> Result<()> {
    let source = ZarrSource::open(store, &Pick::default())?;
    let dims = source.levels()[0];
    let grid = dims.map(|d| d.div_ceil(brick));
    let regions: Vec<Region> = (0..grid[2])
        .flat_map(|z| (0..grid[1]).flat_map(move |y| (0..grid[0]).map(move |x| [x, y, z])))
        .map(|g| Region {
            level: 0,
            origin: g.map(|v| i64::from(v * brick)),
            size: [brick; 3],
        })
        .collect();
    let started = Instant::now();
    let cpu0 = process_cpu();
    let bytes: usize = pool.install(|| {
        regions
            .par_iter()
            .map(|r| {
                let mut out = Voxels::U8(vec![]);
                source.read_region(r, &mut out)?;
                Ok(out.len() * out.bytes_per_voxel())
            })
            .sum::<vkvol::error::Result<usize>>()
    })?;
    let s = started.elapsed().as_secs_f64();
    let cpu = process_cpu() - cpu0;
    println!(
        "{what},{n},{},{s:.3},{:.1},{:.1},{cpu:.3},{:.1}",
        regions.len(),
        bytes as f64 / s / 1e6,
        regions.len() as f64 / s,
        bytes as f64 / cpu / 1e6
    );
    Ok(())
}

/// A loopback file server for the run: 127.0.0.1, an ephemeral port, stopped on drop.
struct Server {
    url: String,
    /// Requests answered and body bytes sent so far.
    counts: Arc<(AtomicU64, AtomicU64)>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Server {
    fn start(root: PathBuf) -> Result<Server> {
        let listener = TcpListener::bind("127.0.0.1:0")?;
        listener.set_nonblocking(true)?;
        let url = format!("http://{}", listener.local_addr()?);
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let counts = Arc::new((AtomicU64::new(0), AtomicU64::new(0)));
        let counted = counts.clone();
        let thread = std::thread::spawn(move || {
            while !flag.load(Ordering::SeqCst) {
                match listener.accept() {
                    Ok((stream, _)) => {
                        let (root, counts) = (root.clone(), counted.clone());
                        std::thread::spawn(move || connection(stream, &root, &counts));
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(1)),
                }
            }
        });
        Ok(Server {
            url,
            counts,
            stop,
            thread: Some(thread),
        })
    }
}

impl Server {
    /// Requests answered and body bytes sent so far.
    fn served(&self) -> (u64, u64) {
        (
            self.counts.0.load(Ordering::Relaxed),
            self.counts.1.load(Ordering::Relaxed),
        )
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Answers GETs on one keep-alive connection until the client closes it or is idle 5 s.
fn connection(mut stream: TcpStream, root: &Path, counts: &(AtomicU64, AtomicU64)) {
    let _ = stream.set_nonblocking(false);
    let _ = stream.set_read_timeout(Some(Duration::from_secs(5)));
    let _ = stream.set_nodelay(true);
    let mut buf = Vec::new();
    let mut chunk = [0u8; 4096];
    loop {
        let Some(end) = buf.windows(4).position(|w| w == b"\r\n\r\n") else {
            match stream.read(&mut chunk) {
                Ok(0) | Err(_) => return,
                Ok(k) => buf.extend_from_slice(&chunk[..k]),
            }
            if buf.len() > 16384 {
                return;
            }
            continue;
        };
        let head = String::from_utf8_lossy(&buf[..end]).to_string();
        buf.drain(..end + 4);
        let path = head.split_whitespace().nth(1).unwrap_or("/");
        let range = head.lines().find_map(|l| {
            l.to_ascii_lowercase()
                .strip_prefix("range: bytes=")
                .map(String::from)
        });
        let file = path
            .split('/')
            .filter(|p| !p.is_empty() && *p != "..")
            .fold(root.to_path_buf(), |p, s| p.join(s));
        let reply = match std::fs::File::open(&file) {
            Err(_) => (404, Vec::new(), String::new()),
            Ok(f) => match range {
                None => {
                    let mut bytes = Vec::new();
                    let mut f = f;
                    let _ = f.read_to_end(&mut bytes);
                    (200, bytes, String::new())
                }
                Some(r) => {
                    let n = f.metadata().map_or(0, |m| m.len() as usize);
                    let (a, b) = match r.trim().split_once('-') {
                        Some(("", k)) => (n.saturating_sub(k.parse().unwrap_or(0)), n),
                        Some((a, b)) => {
                            let a = a.parse::<usize>().unwrap_or(0).min(n);
                            (a, b.parse::<usize>().map_or(n, |b| (b + 1).min(n)).max(a))
                        }
                        None => (0, n),
                    };
                    let extra = format!("Content-Range: bytes {a}-{}/{n}\r\n", b.max(a + 1) - 1);
                    let mut bytes = vec![0u8; b - a];
                    let mut f = f;
                    let ok = f
                        .seek(std::io::SeekFrom::Start(a as u64))
                        .and_then(|_| f.read_exact(&mut bytes));
                    if ok.is_err() {
                        return;
                    }
                    (206, bytes, extra)
                }
            },
        };
        let (status, body, extra) = reply;
        let head = format!(
            "HTTP/1.1 {status} X\r\nContent-Length: {}\r\n{extra}\r\n",
            body.len()
        );
        if stream.write_all(head.as_bytes()).is_err() || stream.write_all(&body).is_err() {
            return;
        }
        counts.0.fetch_add(1, Ordering::Relaxed);
        counts.1.fetch_add(body.len() as u64, Ordering::Relaxed);
    }
}
