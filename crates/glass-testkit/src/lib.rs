//! Test helpers shared by the glass crates (a dev-dependency only).
//!
//! The real 7-Scenes frames and the 2D3D-MATR reference fixture live in `shared/` next to the
//! repository (`../shared` from the repository root). Set `GLASS_SHARED_DIR` to point elsewhere.

use std::path::{Path, PathBuf};

use ndarray::{ArrayD, IxDyn};
use ndarray_npy::{ReadNpyExt, ReadableElement};

/// The `shared/` folder: `$GLASS_SHARED_DIR`, or the first ancestor of this crate that has
/// `shared/data` (or is beside one). Panics with a clear message when absent: the tests that
/// call this need the data.
pub fn shared_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("GLASS_SHARED_DIR") {
        return PathBuf::from(dir);
    }
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    for ancestor in here.ancestors() {
        let candidate = ancestor.join("shared");
        if candidate.join("data").is_dir() {
            return candidate;
        }
    }
    panic!(
        "cannot find shared/data above {}; set GLASS_SHARED_DIR to the shared/ folder",
        here.display()
    )
}

/// The 100 real 7-Scenes Red Kitchen frames 0-99 (JPEG colour).
pub fn real_redkitchen_dir() -> PathBuf {
    shared_dir().join("data/real/7scenes-redkitchen")
}

/// The 50 real 7-Scenes Red Kitchen frames 150-199 (PNG colour).
pub fn real_redkitchen_png_dir() -> PathBuf {
    shared_dir().join("data/real/7scenes-redkitchen-png")
}

/// The 2D3D-MATR reduced-width reference fixture.
pub fn matr_small_dir() -> PathBuf {
    shared_dir().join("data/reference/matr-small")
}

/// The 2D3D-MATR training-parity fixture (gradients, an Adam trajectory, one-pair curves of
/// the matr-small model).
pub fn matr_small_train_dir() -> PathBuf {
    shared_dir().join("data/reference/matr-small-train")
}

/// Reads an .npy file of any shape.
pub fn read_npy<T: ReadableElement>(path: impl AsRef<Path>) -> ArrayD<T> {
    let path = path.as_ref();
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    ArrayD::<T>::read_npy(file).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Reads an (N, 3) float .npy (f32 or f64 on disk) as points.
pub fn read_points_npy(path: impl AsRef<Path>) -> Vec<[f32; 3]> {
    let path = path.as_ref();
    let open = || std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let array: ArrayD<f32> = match ArrayD::<f32>::read_npy(open()) {
        Ok(a) => a,
        Err(_) => read_npy::<f64>(path).mapv(|x| x as f32),
    };
    assert!(
        array.ndim() == 2 && array.shape()[1] == 3,
        "{}: expected (N, 3), found {:?}",
        path.display(),
        array.shape()
    );
    let array = array.as_standard_layout().into_owned();
    let flat = {
        let n = array.len();
        array.into_shape_with_order(IxDyn(&[n]))
    };
    flat.expect("contiguous (N, 3) array")
        .into_raw_vec_and_offset()
        .0
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect()
}
