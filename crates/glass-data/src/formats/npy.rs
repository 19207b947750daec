//! NumPy `.npy` point clouds: `(N, 3)` float32 or float64, C or Fortran order.

use std::path::Path;

use ndarray::{Array2, ArrayD};
use ndarray_npy::{ReadNpyExt, WriteNpyExt};

use crate::error::{DataError, Result};

/// Reads an `(N, 3)` float32/float64 array as points (m). Errors name the file and say what
/// was found (dtype, shape) when it is not that.
pub fn read_npy_points(path: impl AsRef<Path>) -> Result<Vec<[f32; 3]>> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| DataError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse_npy_points(&bytes).map_err(|reason| DataError::Format {
        path: path.to_owned(),
        reason: format!("NPY: {reason}"),
    })
}

/// The NPY magic string.
const MAGIC: &[u8] = b"\x93NUMPY";

/// Checks the sizes an NPY header declares against the bytes there are, before a reader
/// allocates them: the header length (up to 4 GiB in versions 2 and 3) and the data of the
/// declared shape, at `item_size` bytes per element (the smallest item the caller accepts).
/// Anything else that is wrong is left to the reader, which names it.
pub(crate) fn check_npy_sizes(bytes: &[u8], item_size: usize) -> std::result::Result<(), String> {
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Ok(());
    }
    let (header_len, header_start) = match bytes[6] {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        2 | 3 if bytes.len() >= 12 => {
            let n = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
            (usize::try_from(n).unwrap_or(usize::MAX), 12)
        }
        _ => return Ok(()),
    };
    let left = bytes.len() - header_start;
    if header_len > left {
        return Err(format!(
            "the header declares {header_len} bytes, the file has {left} after the preamble \
             (truncated file)"
        ));
    }
    let mut reader = bytes;
    let Ok(header) = ndarray_npy::npy::header::Header::from_reader(&mut reader) else {
        return Ok(());
    };
    let data = reader.len();
    let needed = header
        .shape
        .iter()
        .try_fold(item_size, |acc, &d| acc.checked_mul(d));
    match needed {
        Some(needed) if needed <= data => Ok(()),
        _ => Err(format!(
            "the header declares shape {:?}, which needs more than the {data} bytes of data \
             the file has (truncated file or wrong header)",
            header.shape
        )),
    }
}

/// Parses `.npy` bytes holding an `(N, 3)` float array.
pub fn parse_npy_points(bytes: &[u8]) -> std::result::Result<Vec<[f32; 3]>, String> {
    // float32 is the smallest item read: a shape that cannot fit is refused before allocating.
    check_npy_sizes(bytes, 4)?;
    let array: ArrayD<f32> = match ArrayD::<f32>::read_npy(bytes) {
        Ok(a) => a,
        Err(f32_err) => match ArrayD::<f64>::read_npy(bytes) {
            Ok(a) => a.mapv(|x| x as f32),
            // Report the f32 attempt: it names the dtype found.
            Err(_) => {
                return Err(format!(
                    "expected an (N, 3) float32/float64 array: {f32_err}"
                ))
            }
        },
    };
    if array.ndim() != 2 || array.shape()[1] != 3 {
        return Err(format!(
            "expected an (N, 3) array of points, found shape {:?}",
            array.shape()
        ));
    }
    if array.shape()[0] == 0 {
        return Err("the cloud has no points (shape (0, 3))".into());
    }
    let points: Vec<[f32; 3]> = array
        .rows()
        .into_iter()
        .map(|r| [r[0], r[1], r[2]])
        .collect();
    if let Some(i) = points.iter().position(|p| p.iter().any(|c| !c.is_finite())) {
        return Err(format!("point {i} is not finite: {:?}", points[i]));
    }
    Ok(points)
}

/// Encodes points as an `(N, 3)` little-endian float32 `.npy` (C order), the layout of the
/// 2D3D-MATR fragment clouds.
pub fn to_npy_bytes(points: &[[f32; 3]]) -> Vec<u8> {
    let flat: Vec<f32> = points.iter().flatten().copied().collect();
    let array = Array2::from_shape_vec((points.len(), 3), flat)
        .expect("a Vec of [f32; 3] always has length N * 3");
    let mut bytes = Vec::new();
    array
        .write_npy(&mut bytes)
        .expect("writing to memory cannot fail");
    bytes
}

/// Writes points as an `(N, 3)` float32 `.npy`, atomically.
pub fn write_npy_points(path: impl AsRef<Path>, points: &[[f32; 3]]) -> Result<()> {
    crate::io::write_atomic(path, &to_npy_bytes(points))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_f32_and_reads_f64() {
        let points = vec![[1.0f32, 2.0, 3.0], [-0.5, 0.25, 8.0]];
        assert_eq!(parse_npy_points(&to_npy_bytes(&points)).unwrap(), points);
        let a64 = Array2::from_shape_vec((2, 3), vec![1.0f64, 2.0, 3.0, -0.5, 0.25, 8.0]).unwrap();
        let mut bytes = Vec::new();
        a64.write_npy(&mut bytes).unwrap();
        assert_eq!(parse_npy_points(&bytes).unwrap(), points);
    }

    #[test]
    fn rejects_wrong_shape_dtype_and_garbage() {
        let a = Array2::<f32>::zeros((4, 2));
        let mut bytes = Vec::new();
        a.write_npy(&mut bytes).unwrap();
        let msg = parse_npy_points(&bytes).unwrap_err();
        assert!(msg.contains("[4, 2]"), "{msg}");
        let a = Array2::<i32>::zeros((4, 3));
        let mut bytes = Vec::new();
        a.write_npy(&mut bytes).unwrap();
        let msg = parse_npy_points(&bytes).unwrap_err();
        assert!(msg.contains("float32/float64"), "{msg}");
        assert!(parse_npy_points(b"not an npy").is_err());
    }

    /// A version-1 NPY header for `dict`, padded to 64 bytes as numpy does.
    fn npy_v1(dict: &str) -> Vec<u8> {
        let mut text = dict.to_owned();
        while !(10 + text.len() + 1).is_multiple_of(64) {
            text.push(' ');
        }
        text.push('\n');
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(text.len() as u16).to_le_bytes());
        bytes.extend_from_slice(text.as_bytes());
        bytes
    }

    #[test]
    fn declared_shape_larger_than_the_data_is_refused_before_allocating() {
        // (10^11, 3) float32 is 1.2 TB: the reader used to allocate it before reading the data.
        let mut bytes =
            npy_v1("{'descr': '<f4', 'fortran_order': False, 'shape': (100000000000, 3), }");
        bytes.extend_from_slice(&[0; 12]);
        let msg = parse_npy_points(&bytes).unwrap_err();
        assert!(
            msg.contains("(100000000000, 3)") || msg.contains("100000000000"),
            "{msg}"
        );
        let msg = crate::gt::normal_labels::parse_pseudo_depth_npy(&bytes).unwrap_err();
        assert!(msg.contains("100000000000"), "{msg}");
        // A shape whose byte count overflows usize.
        let bytes =
            npy_v1("{'descr': '<f4', 'fortran_order': False, 'shape': (4611686018427387904, 3), }");
        assert!(parse_npy_points(&bytes).is_err());
    }

    #[test]
    fn header_length_beyond_the_file_is_an_error() {
        // Version 2 declares a 4 GiB header: the reader used to allocate it.
        let bytes = b"\x93NUMPY\x02\x00\xff\xff\xff\xff{'descr'";
        let msg = parse_npy_points(bytes).unwrap_err();
        assert!(msg.contains("4294967295"), "{msg}");
        let msg = crate::gt::normal_labels::parse_pseudo_depth_npy(bytes).unwrap_err();
        assert!(msg.contains("4294967295"), "{msg}");
    }

    #[test]
    fn pseudo_depth_reads_an_h_by_w_array() {
        let a = Array2::from_shape_vec((2, 3), vec![1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
        let mut bytes = Vec::new();
        a.write_npy(&mut bytes).unwrap();
        let (w, h, values) = crate::gt::normal_labels::parse_pseudo_depth_npy(&bytes).unwrap();
        assert_eq!((w, h), (3, 2));
        assert_eq!(values, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    }
}
