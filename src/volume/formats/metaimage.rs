//! Stub.
#![allow(dead_code, unused_variables, missing_docs)]
use super::Endian;
use crate::error::{Error, Result};
use crate::volume::Volume;
use std::path::Path;
pub fn load(path: &Path) -> Result<Volume> {
    Err(Error::volume(path, "todo"))
}
pub fn save(volume: &Volume, path: &Path, endian: Endian) -> Result<()> {
    Err(Error::volume(path, "todo"))
}
pub fn looks_like(h: &[u8]) -> bool {
    false
}
