//! Where a Zarr hierarchy's keys live: a folder on disk, or (in [`super::http`]) a web server.
//! Keys are `/`-separated paths relative to the root; a missing key is `None` (a chunk the
//! store lacks is the fill value), every other failure an error naming the file or URL.

use std::io::{Read, Seek, SeekFrom};
use std::path::PathBuf;

use crate::error::{Error, Result};

/// The most bytes one key may hold for a whole read (metadata and unsharded chunks): 2 GiB.
pub const MAX_VALUE_BYTES: u64 = 1 << 31;

/// A byte range of a value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Range {
    /// `len` bytes from `offset`.
    At {
        /// The first byte.
        offset: u64,
        /// How many.
        len: u64,
    },
    /// The last `len` bytes (a shard index at the end).
    Suffix(u64),
}

/// A read-only key-value store.
pub trait Store: Send + Sync {
    /// What errors call the store's root (a folder, a URL).
    fn root(&self) -> &str;

    /// The whole value at `key`, `None` when the store has no such key.
    ///
    /// # Errors
    /// [`Error::Volume`] naming the key's file or URL when the read fails or the value is
    /// larger than `max` bytes.
    fn get(&self, key: &str, max: u64) -> Result<Option<Vec<u8>>>;

    /// Part of the value at `key`: fewer bytes than asked means the value ended first.
    ///
    /// # Errors
    /// As [`Store::get`].
    fn get_range(&self, key: &str, range: Range) -> Result<Option<Vec<u8>>>;

    /// The name of `key` in errors: the root joined with the key.
    fn name_of(&self, key: &str) -> String {
        let root = self.root().trim_end_matches('/');
        if key.is_empty() {
            root.to_string()
        } else {
            format!("{root}/{key}")
        }
    }

    /// Bytes under the root, when the store can tell cheaply (a folder can; a server cannot).
    fn size_on_disk(&self) -> Option<u64> {
        None
    }
}

/// A folder on disk.
pub struct FileStore {
    root: PathBuf,
    name: String,
}

impl FileStore {
    /// The store rooted at `root`.
    pub fn new(root: PathBuf) -> Self {
        let name = root.display().to_string();
        FileStore { root, name }
    }

    fn path(&self, key: &str) -> PathBuf {
        key.split('/')
            .filter(|p| !p.is_empty())
            .fold(self.root.clone(), |p, part| p.join(part))
    }
}

fn not_found(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::NotFound | std::io::ErrorKind::NotADirectory
    )
}

impl Store for FileStore {
    fn root(&self) -> &str {
        &self.name
    }

    fn get(&self, key: &str, max: u64) -> Result<Option<Vec<u8>>> {
        let path = self.path(key);
        let mut file = match std::fs::File::open(&path) {
            Ok(f) => f,
            Err(e) if not_found(&e) => return Ok(None),
            Err(e) => return Err(Error::io(&path, e)),
        };
        let len = file.metadata().map_err(|e| Error::io(&path, e))?.len();
        if len > max {
            return Err(Error::volume(
                &path,
                format!("{len} bytes, more than the {max} this value may hold"),
            ));
        }
        let mut out = Vec::with_capacity(len as usize);
        file.read_to_end(&mut out)
            .map_err(|e| Error::io(&path, e))?;
        Ok(Some(out))
    }

    fn get_range(&self, key: &str, range: Range) -> Result<Option<Vec<u8>>> {
        let path = self.path(key);
        let mut file = match std::fs::File::open(&path) {
            Ok(f) => f,
            Err(e) if not_found(&e) => return Ok(None),
            Err(e) => return Err(Error::io(&path, e)),
        };
        let size = file.metadata().map_err(|e| Error::io(&path, e))?.len();
        let (offset, len) = match range {
            Range::At { offset, len } => (offset.min(size), len.min(size - offset.min(size))),
            Range::Suffix(len) => (size.saturating_sub(len), len.min(size)),
        };
        if len > MAX_VALUE_BYTES {
            return Err(Error::volume(
                &path,
                format!("a read of {len} bytes is too large"),
            ));
        }
        file.seek(SeekFrom::Start(offset))
            .map_err(|e| Error::io(&path, e))?;
        // Read into spare capacity: zeroing the buffer first would cost as much as the copy.
        let mut out = Vec::with_capacity(len as usize);
        file.take(len)
            .read_to_end(&mut out)
            .map_err(|e| Error::io(&path, e))?;
        if out.len() as u64 != len {
            return Err(Error::volume(
                &path,
                format!("{} of {len} bytes read: the file shrank", out.len()),
            ));
        }
        Ok(Some(out))
    }

    fn size_on_disk(&self) -> Option<u64> {
        fn walk(p: &std::path::Path, depth: u32) -> u64 {
            let Ok(entries) = std::fs::read_dir(p) else {
                return 0;
            };
            entries
                .filter_map(|e| e.ok())
                .map(|e| match e.file_type() {
                    Ok(t) if t.is_dir() && depth < 32 => walk(&e.path(), depth + 1),
                    Ok(t) if t.is_file() => e.metadata().map_or(0, |m| m.len()),
                    _ => 0,
                })
                .sum()
        }
        Some(walk(&self.root, 0))
    }
}
