//! `vkvol zarr-bench LOCATION`: OME-Zarr read throughput. Reads every `--brick`³ brick of
//! level 0 through a fresh [`ZarrSource`] (cold chunk cache) with 1 and 2 threads (or
//! `--threads`), and prints MB/s of decoded voxels and bricks/s, from the folder and, with
//! `--serve`, from a loopback HTTP server this command starts on 127.0.0.1 for the run (Range
//! requests, one thread per connection, stopped when the run ends). The figures are printed
//! side by side from one run.

use std::io::{Read, Seek, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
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
    let server = if args.serve {
        Some(Server::start(args.location.clone())?)
    } else {
        None
    };
    println!("store,threads,bricks,seconds,MB/s decoded,bricks/s");
    for &n in &threads {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build()?;
        let disk = Arc::new(FileStore::new(args.location.clone()));
        measure("disk", n, &pool, disk, args.brick)?;
        if let Some(s) = &server {
            let store = HttpStore::new(&s.url, HttpOptions::default());
            measure("http", n, &pool, Arc::new(store), args.brick)?;
        }
    }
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
    println!(
        "{what},{n},{},{s:.3},{:.1},{:.1}",
        regions.len(),
        bytes as f64 / s / 1e6,
        regions.len() as f64 / s
    );
    Ok(())
}

/// A loopback file server for the run: 127.0.0.1, an ephemeral port, stopped on drop.
struct Server {
    url: String,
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
        let thread = std::thread::spawn(move || {
            while !flag.load(Ordering::SeqCst) {
                match listener.accept() {
                    Ok((stream, _)) => {
                        let root = root.clone();
                        std::thread::spawn(move || connection(stream, &root));
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(1)),
                }
            }
        });
        Ok(Server {
            url,
            stop,
            thread: Some(thread),
        })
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
fn connection(mut stream: TcpStream, root: &Path) {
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
    }
}
