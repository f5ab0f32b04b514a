//! The words a volume is described in: the sample type and byte order of raw voxels and the
//! analytic fields. [`crate::scene`] (which describes a volume) and [`crate::volume`] (which
//! loads one) both use them, so they live below both: a scene file can name `int16` or
//! `marschner_lobb` without knowing any file format, and a loader can read them without knowing
//! the scene file. Plain data and names only: no I/O, no Vulkan.

/// The numeric type the voxels had in their file, before any mapping into 8 or 16 bits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SourceType {
    /// Unsigned 8-bit.
    U8,
    /// Signed 8-bit.
    I8,
    /// Unsigned 16-bit.
    U16,
    /// Signed 16-bit.
    I16,
    /// Unsigned 32-bit.
    U32,
    /// Signed 32-bit.
    I32,
    /// 32-bit float.
    F32,
    /// 64-bit float.
    F64,
}

impl SourceType {
    /// Bytes per voxel in the file.
    pub fn size(self) -> usize {
        match self {
            SourceType::U8 | SourceType::I8 => 1,
            SourceType::U16 | SourceType::I16 => 2,
            SourceType::U32 | SourceType::I32 | SourceType::F32 => 4,
            SourceType::F64 => 8,
        }
    }

    /// The conventional lowercase name (`uint8`, `int16`, `float32`, ...).
    pub fn name(self) -> &'static str {
        match self {
            SourceType::U8 => "uint8",
            SourceType::I8 => "int8",
            SourceType::U16 => "uint16",
            SourceType::I16 => "int16",
            SourceType::U32 => "uint32",
            SourceType::I32 => "int32",
            SourceType::F32 => "float32",
            SourceType::F64 => "float64",
        }
    }
}

/// Parses a sample type from the names the formats use (`uint8`, `uchar`, `short`, `float`,
/// `MET_USHORT`, `USHORT`, ...), case-insensitive; `None` when unknown.
pub fn parse_type(name: &str) -> Option<SourceType> {
    let n = name.trim().to_ascii_lowercase();
    let n = n.strip_prefix("met_").unwrap_or(&n);
    Some(match n {
        "uint8" | "uint8_t" | "uchar" | "unsigned char" | "u8" | "ubyte" => SourceType::U8,
        "int8" | "int8_t" | "char" | "signed char" | "i8" | "byte" => SourceType::I8,
        "uint16" | "uint16_t" | "ushort" | "unsigned short" | "unsigned short int" | "u16" => {
            SourceType::U16
        }
        "int16" | "int16_t" | "short" | "short int" | "signed short" | "signed short int"
        | "i16" => SourceType::I16,
        "uint32" | "uint32_t" | "uint" | "unsigned int" | "u32" => SourceType::U32,
        "int32" | "int32_t" | "int" | "signed int" | "i32" => SourceType::I32,
        "float32" | "float" | "f32" => SourceType::F32,
        "float64" | "double" | "f64" => SourceType::F64,
        _ => return None,
    })
}

/// Byte order of multi-byte samples.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Endian {
    /// Least significant byte first (x86, most raw files).
    #[default]
    Little,
    /// Most significant byte first (PVM, some NRRD/NIfTI files).
    Big,
}

/// Which analytic field.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FieldKind {
    /// `clamp(1 - |u|, 0, 1)`: the isosurface at `t` is the sphere of radius `1 - t`.
    Sphere,
    /// The Marschner-Lobb test signal with f_M = 6 and alpha = 0.25.
    MarschnerLobb,
}

impl FieldKind {
    /// The name used in scene files.
    pub fn name(self) -> &'static str {
        match self {
            FieldKind::Sphere => "sphere",
            FieldKind::MarschnerLobb => "marschner_lobb",
        }
    }
}
