//! OME-Zarr over HTTP against a loopback server this test starts and stops: 127.0.0.1 only,
//! at most `MAX_REQUESTS` requests and `MAX_SECONDS` seconds per server, then it stops by
//! itself. Reads from it equal reads from the folder; a server that answers 500, drops the
//! connection mid-chunk, stalls past the timeout or serves a truncated shard gives a one-line
//! error naming the URL, within a bounded time and a bounded number of requests.

mod common;

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use vkvol::volume::bricks::{BrickSource, MemorySource, Region};
use vkvol::volume::zarr::http::{HttpOptions, HttpStore};
use vkvol::volume::zarr::{self, Pick, ZarrSource, writer};
use vkvol::volume::{SourceInfo, SourceType, Volume, Voxels};

const MAX_REQUESTS: usize = 2000;
const MAX_SECONDS: u64 = 60;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Fault {
    None,
    Status500,
    DropMidBody,
    Stall,
    TruncatedShard,
}

struct Server {
    url: String,
    stop: Arc<AtomicBool>,
    /// Requests for chunk or shard data (not metadata).
    data_requests: Arc<AtomicUsize>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn is_metadata(path: &str) -> bool {
    [".json", ".zattrs", ".zarray", ".zgroup"]
        .iter()
        .any(|m| path.ends_with(m))
}

fn serve(root: PathBuf, fault: Fault) -> Server {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    listener.set_nonblocking(true).unwrap();
    let url = format!("http://{}/x.ome.zarr", listener.local_addr().unwrap());
    let stop = Arc::new(AtomicBool::new(false));
    let data_requests = Arc::new(AtomicUsize::new(0));
    let (s, d) = (stop.clone(), data_requests.clone());
    let thread = std::thread::spawn(move || {
        let started = Instant::now();
        let mut served = 0;
        let workers = Arc::new(Mutex::new(Vec::new()));
        while !s.load(Ordering::SeqCst)
            && served < MAX_REQUESTS
            && started.elapsed().as_secs() < MAX_SECONDS
        {
            match listener.accept() {
                Ok((stream, _)) => {
                    served += 1;
                    let (root, d) = (root.clone(), d.clone());
                    let h = std::thread::spawn(move || answer(stream, &root, fault, &d));
                    workers.lock().unwrap().push(h);
                }
                Err(_) => std::thread::sleep(Duration::from_millis(2)),
            }
        }
        for h in workers.lock().unwrap().drain(..) {
            let _ = h.join();
        }
    });
    Server {
        url,
        stop,
        data_requests,
        thread: Some(thread),
    }
}

fn answer(mut stream: TcpStream, root: &Path, fault: Fault, data: &AtomicUsize) {
    stream.set_nonblocking(false).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let mut head = Vec::new();
    let mut byte = [0u8; 1];
    while !head.ends_with(b"\r\n\r\n") && head.len() < 8192 {
        match stream.read(&mut byte) {
            Ok(1) => head.push(byte[0]),
            _ => return,
        }
    }
    let head = String::from_utf8_lossy(&head).to_string();
    let path = head.split_whitespace().nth(1).unwrap_or("/").to_string();
    let range = head.lines().find_map(|l| {
        l.to_ascii_lowercase()
            .strip_prefix("range: bytes=")
            .map(String::from)
    });
    let rel = path
        .trim_start_matches("/x.ome.zarr")
        .trim_start_matches('/');
    let file = root.join(rel);
    let metadata = is_metadata(&path);
    if !metadata {
        data.fetch_add(1, Ordering::SeqCst);
    }
    let reply = |stream: &mut TcpStream, status: &str, body: &[u8], extra: &str| {
        let _ = write!(
            stream,
            "HTTP/1.1 {status}\r\nContent-Length: {}\r\nConnection: close\r\n{extra}\r\n",
            body.len()
        );
        let _ = stream.write_all(body);
    };
    if !metadata {
        match fault {
            Fault::Status500 => return reply(&mut stream, "500 Internal Server Error", b"no", ""),
            Fault::Stall => {
                std::thread::sleep(Duration::from_millis(2500));
                return;
            }
            _ => {}
        }
    }
    let Ok(mut bytes) = std::fs::read(&file) else {
        return reply(&mut stream, "404 Not Found", b"", "");
    };
    if fault == Fault::TruncatedShard && !metadata {
        bytes.truncate(bytes.len().saturating_sub(40));
    }
    let (status, body, extra) = match range {
        None => ("200 OK", bytes.clone(), String::new()),
        Some(r) => {
            let n = bytes.len();
            let (a, b) = match r.trim().split_once('-') {
                Some(("", k)) => (n.saturating_sub(k.parse().unwrap_or(0)), n),
                Some((a, b)) => {
                    let a: usize = a.parse().unwrap_or(0);
                    (a.min(n), (b.parse::<usize>().unwrap_or(n) + 1).min(n))
                }
                None => (0, n),
            };
            let extra = format!("Content-Range: bytes {a}-{}/{n}\r\n", b.max(a + 1) - 1);
            ("206 Partial Content", bytes[a..b.max(a)].to_vec(), extra)
        }
    };
    if fault == Fault::DropMidBody && !metadata {
        let _ = write!(
            stream,
            "HTTP/1.1 {status}\r\nContent-Length: {}\r\nConnection: close\r\n{extra}\r\n",
            body.len()
        );
        let _ = stream.write_all(&body[..body.len() / 2]);
        return;
    }
    reply(&mut stream, status, &body, &extra);
}

fn test_volume(dims: [u32; 3]) -> Volume {
    let n = dims.iter().product::<u32>();
    let voxels: Vec<u16> = (0..n)
        .map(|i| ((i.wrapping_mul(2654435761)) >> 19) as u16)
        .collect();
    let info = SourceInfo {
        format: "test".into(),
        source_type: SourceType::U16,
        value_range: (0.0, 65535.0),
        credits: vec![],
    };
    Volume::new("test", dims, [1.0; 3], Voxels::U16(voxels), info).unwrap()
}

/// A written fixture folder (sharded or not) named x.ome.zarr in a fresh folder.
fn fixture(sharded: bool) -> PathBuf {
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let n = NEXT.fetch_add(1, Ordering::SeqCst);
    let dir = std::env::temp_dir().join(format!("vkvol-zarr-http-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("x.ome.zarr");
    let source = MemorySource::new("t", Arc::new(test_volume([50, 40, 36])));
    let options = writer::WriteOptions {
        chunk: 8,
        shard: sharded.then_some(16),
        ..Default::default()
    };
    writer::write(&source, &out, &options, &mut |_| {}).unwrap();
    out
}

fn quick() -> HttpOptions {
    HttpOptions {
        timeout: Duration::from_millis(800),
        retries: 2,
        backoff: Duration::from_millis(20),
    }
}

fn over_http(url: &str) -> vkvol::error::Result<ZarrSource> {
    ZarrSource::open(Arc::new(HttpStore::new(url, quick())), &Pick::default())
}

fn read(source: &ZarrSource, region: Region) -> vkvol::error::Result<Voxels> {
    let mut out = Voxels::U8(vec![]);
    source.read_region(&region, &mut out).map(|_| out)
}

#[test]
fn reads_over_http_equal_reads_from_the_folder() {
    for sharded in [true, false] {
        let folder = fixture(sharded);
        let server = serve(folder.clone(), Fault::None);
        let disk = zarr::open(&folder.display().to_string(), &Pick::default()).unwrap();
        let web = over_http(&server.url).unwrap();
        assert_eq!(disk.levels(), web.levels());
        for (l, &dims) in disk.levels().iter().enumerate() {
            let whole = Region {
                level: l as u32,
                origin: [0; 3],
                size: dims,
            };
            assert_eq!(
                read(&disk, whole).unwrap(),
                read(&web, whole).unwrap(),
                "level {l}"
            );
        }
        let corner = Region {
            level: 0,
            origin: [-3, 30, 20],
            size: [20, 20, 20],
        };
        assert_eq!(read(&disk, corner).unwrap(), read(&web, corner).unwrap());
        println!(
            "sharded {sharded}: {} data requests",
            server.data_requests.load(Ordering::SeqCst)
        );
    }
}

#[test]
fn a_failing_server_gives_an_error_naming_the_url_and_never_hangs() {
    for (fault, sharded, expect) in [
        (Fault::Status500, false, "HTTP 500"),
        (Fault::DropMidBody, false, ""),
        (Fault::Stall, true, ""),
        (Fault::TruncatedShard, true, "shard index"),
    ] {
        let folder = fixture(sharded);
        let server = serve(folder, fault);
        let started = Instant::now();
        // Metadata is served intact: opening scans the coarsest level, so it reads data too.
        let result = over_http(&server.url).and_then(|s| {
            let dims = s.levels()[0];
            read(
                &s,
                Region {
                    level: 0,
                    origin: [0; 3],
                    size: dims,
                },
            )
        });
        let took = started.elapsed();
        let e = result
            .err()
            .unwrap_or_else(|| panic!("{fault:?}: no error"))
            .to_string();
        assert!(e.contains(&server.url), "{fault:?}: {e}");
        assert!(e.contains(expect), "{fault:?}: {e}");
        assert!(!e.contains('\n'), "{fault:?}: {e}");
        assert!(took < Duration::from_secs(30), "{fault:?} took {took:?}");
        let requests = server.data_requests.load(Ordering::SeqCst);
        // At most 3 tries per data key the read touched (coarsest level: a few chunks).
        assert!(requests <= 3 * 64, "{fault:?}: {requests} requests");
        if matches!(fault, Fault::Status500 | Fault::DropMidBody | Fault::Stall) {
            assert!(e.contains("gave up after 3 tries"), "{fault:?}: {e}");
        }
        println!("{fault:?}: {e} ({requests} data requests, {took:?})");
    }
}

#[test]
fn a_render_over_http_equals_the_render_from_the_folder() {
    let folder = fixture(true);
    let server = serve(folder.clone(), Fault::None);
    let from_disk = vkvol::volume::formats::load(&folder, &Default::default()).unwrap();
    let from_web =
        vkvol::volume::formats::load(Path::new(&server.url), &Default::default()).unwrap();
    assert_eq!(from_web.voxels, from_disk.voxels);
    let Some(mut r) = common::renderer() else {
        return;
    };
    let scene = common::small_scene("", 64, 64);
    let disk = common::gpu_render(&mut r, &scene, &from_disk).frame;
    let web = common::gpu_render(&mut r, &scene, &from_web).frame;
    assert_eq!(common::changed_pixels(&disk, &web), 0, "renders differ");
    // The GPU drew the volume: an empty volume of the same size renders differently.
    let mut empty = from_disk.clone();
    empty.voxels = Voxels::U16(vec![0; from_disk.voxels.len()]);
    let blank = common::gpu_render(&mut r, &scene, &empty).frame;
    let drawn = common::changed_pixels(&disk, &blank);
    assert!(drawn > 64 * 64 / 10, "only {drawn} pixels show the volume");
}
