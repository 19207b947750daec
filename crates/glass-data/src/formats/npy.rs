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

/// Parses `.npy` bytes holding an `(N, 3)` float array.
pub fn parse_npy_points(bytes: &[u8]) -> std::result::Result<Vec<[f32; 3]>, String> {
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
}
