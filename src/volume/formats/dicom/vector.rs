//! The vector arithmetic of DICOM's patient frame (LPS, mm): what both the header reader
//! ([`super::file`], which lays out legacy multi-frame files along the slice normal) and the
//! stack geometry ([`super::geometry`]) need, below both so neither imports the other.

/// The dot product.
pub(super) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The cross product `a x b`.
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// `a` scaled to unit length (a zero vector stays zero).
pub(super) fn unit(a: [f64; 3]) -> [f64; 3] {
    let n = dot(a, a).sqrt();
    if n > 0.0 { a.map(|v| v / n) } else { a }
}

/// The slice normal `row x column` (unit length) of an ImageOrientationPatient.
pub(super) fn normal(o: &[f64; 6]) -> [f64; 3] {
    unit(cross([o[0], o[1], o[2]], [o[3], o[4], o[5]]))
}
