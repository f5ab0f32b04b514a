//! Volume file formats. (Being written: see issue 3.)

use std::path::Path;

use crate::error::{Error, Result};
use crate::volume::Volume;

/// Options that change how a file is read.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoadOptions {}

/// Loads the volume at `path`, choosing the format by its name and content.
///
/// # Errors
/// [`Error::Volume`] when the format is unknown or the file is malformed.
pub fn load(path: &Path, _options: &LoadOptions) -> Result<Volume> {
    Err(Error::volume(path, "no file formats are supported yet"))
}
